"""The audit's scratch database: what grows with the fleet, kept on disk.

An audit must remember a few things about every record it has seen: the keys admitted
(a later record with the same key is a copy), the duplicate checker's digests, the
keys diagnosed (what pruning keeps), and, for the final phase, each unit's tests in
date order (:mod:`faultiso.fleet.by_unit`) and the trend residuals (:mod:`faultiso.fleet.trends`).
Held in memory, these cost 1–3 KB per record; here they live in one SQLite file beside
the outputs, and the audit process holds only SQLite's page cache, whose size is fixed
(:data:`CACHE_KIB`), whatever the fleet's size.

Why SQLite: it is in the standard library (``sqlite3``), one of the most carefully
tested pieces of software there is, and gives on-disk B-tree indexes (membership and
ordered scans in O(log n) page reads) and an external sort, with a bounded page
cache.  Nothing here needs to survive the process, so the file is scratch: no
journal, no ``fsync``, one writer, exclusive lock (each of which saves time per
statement), and the writes are committed in batches (:data:`COMMIT_EVERY`), which
keeps a statement at a few microseconds.  The file is named like an atomic write's
temporary file (``.audit-scratch.sqlite.tmp-<pid>-0``), so that one left by a killed
audit is removed when the next audit of the directory starts
(:meth:`~faultiso.fleet.store.AuditStore.prepare`); a finished audit removes its own.

:class:`KeyFile` is different: the keys a resumed audit finds already diagnosed,
written once before the workers start and then only read, by the audit process and
by every local worker (an immutable file needs no locks, so many processes can read
it while the audit writes its scratch database).
"""

from __future__ import annotations

import contextlib
import json
import os
import pickle
import sqlite3
from pathlib import Path
from urllib.parse import quote

#: SQLite page cache per connection [KiB]: the memory the on-disk state may use, whatever
#: the fleet's size (4 MiB: the B-tree's upper levels stay cached for millions of keys).
CACHE_KIB = 4096
#: Writes per transaction: one commit per batch instead of one per statement.
COMMIT_EVERY = 2000
#: Rows inserted per ``executemany`` call when a table is loaded in bulk.
INSERT_BATCH = 1000


def _tmp_style_name(folder: Path, stem: str) -> Path:
    # AuditStore.prepare removes files named like ".<name>.tmp-<pid>-<n>" (left by a killed run)
    return folder / f".{stem}.sqlite.tmp-{os.getpid()}-0"


def _connect(path: Path) -> sqlite3.Connection:
    db = sqlite3.connect(path, isolation_level=None)  # transactions are explicit (Scratch.wrote)
    for pragma in ("journal_mode = OFF", "synchronous = OFF", "locking_mode = EXCLUSIVE", "temp_store = FILE",
                   f"cache_size = -{CACHE_KIB}", "mmap_size = 0"):
        db.execute(f"PRAGMA {pragma}")
    return db


class Scratch:
    """The audit's scratch SQLite file in ``folder`` (created empty, removed by :meth:`close`).

    Parameters
    ----------
    folder : str or Path — where the file goes (the audit directory)

    Attributes
    ----------
    path : Path — the file
    db : sqlite3.Connection — for the tables of other modules (by_unit, trends)
    """

    def __init__(self, folder):
        self.path = _tmp_style_name(Path(folder), "audit-scratch")
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()
        self.db = _connect(self.path)
        self.db.execute("BEGIN")
        self._writes = 0

    def __repr__(self) -> str:
        return f"<Scratch {self.path.name}>"

    def wrote(self, n: int = 1) -> None:
        """Count ``n`` writes; commit the batch every :data:`COMMIT_EVERY` of them."""
        self._writes += n
        if self._writes >= COMMIT_EVERY:
            self.commit()

    def commit(self) -> None:
        self.db.execute("COMMIT")
        self.db.execute("BEGIN")
        self._writes = 0

    def close(self) -> None:
        """Close and delete the file (also when the audit fails: it is scratch)."""
        with contextlib.suppress(sqlite3.Error):
            self.db.close()
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()


class KeySet:
    """A set of 32-byte keys in a table of the scratch database (``in``, :meth:`add`, ``len``)."""

    def __init__(self, scratch: Scratch, table: str):
        self._scratch = scratch
        self._db = scratch.db
        self._db.execute(f"CREATE TABLE {table} (key BLOB PRIMARY KEY) WITHOUT ROWID")
        self._has = f"SELECT 1 FROM {table} WHERE key = ?"
        self._add = f"INSERT OR IGNORE INTO {table} VALUES (?)"
        self._count = f"SELECT COUNT(*) FROM {table}"

    def __contains__(self, key: bytes) -> bool:
        return self._db.execute(self._has, (key,)).fetchone() is not None

    def add(self, key: bytes) -> None:
        self._db.execute(self._add, (key,))
        self._scratch.wrote()

    def __len__(self) -> int:
        return self._db.execute(self._count).fetchone()[0]


class SqliteDigests:
    """The digests of a :class:`~faultiso.records.DuplicateChecker`, in the scratch database.

    The same methods as :class:`faultiso.records.readers.MemoryDigests`.  A record's
    identity is the index key (as JSON text: its parts are text or None); what the
    checker reads back of a record (source, content digest, runs) is one pickled
    value, written and read only by this process.  Digests stay bytes or text as the
    checker gives them: SQLite never finds a BLOB equal to a TEXT, as Python never
    finds bytes equal to a str.
    """

    def __init__(self, scratch: Scratch):
        self._scratch = scratch
        self._db = db = scratch.db
        db.execute("CREATE TABLE dup_records (identity TEXT NOT NULL, data BLOB NOT NULL)")
        db.execute("CREATE INDEX dup_records_identity ON dup_records (identity)")
        db.execute("CREATE TABLE dup_runs (digest PRIMARY KEY, record INTEGER NOT NULL, run_id TEXT NOT NULL)"
                   " WITHOUT ROWID")
        self._last = None

    def sizes(self) -> tuple[int, int]:
        ids = self._db.execute("SELECT COUNT(DISTINCT identity) FROM dup_records").fetchone()[0]
        return ids, self._db.execute("SELECT COUNT(*) FROM dup_runs").fetchone()[0]

    def records_of(self, identity: tuple) -> list[tuple]:
        rows = self._db.execute("SELECT data FROM dup_records WHERE identity = ? ORDER BY rowid",
                                (json.dumps(identity),)).fetchall()
        out = []
        for (data,) in rows:
            _, source, sha, runs = pickle.loads(data)
            out.append((source, sha, runs))
        return out

    def add_record(self, identity: tuple, source, sha256, runs: dict) -> None:
        data = pickle.dumps((identity, source, sha256, runs), protocol=pickle.HIGHEST_PROTOCOL)
        cur = self._db.execute("INSERT INTO dup_records VALUES (?, ?)", (json.dumps(identity), data))
        self._last = cur.lastrowid
        self._scratch.wrote()

    def run_owner(self, digest) -> tuple | None:
        row = self._db.execute("SELECT r.data, o.run_id FROM dup_runs o JOIN dup_records r ON r.rowid = o.record "
                               "WHERE o.digest = ?", (digest,)).fetchone()
        if row is None:
            return None
        identity, source, _, _ = pickle.loads(row[0])
        return tuple(identity), source, row[1]

    def own_run(self, digest, run_id: str) -> None:
        self._db.execute("INSERT INTO dup_runs VALUES (?, ?, ?)", (digest, self._last, run_id))
        self._scratch.wrote()


class ResidualTable:
    """Trend residuals pooled per quantity, in the scratch database, and their medians.

    The same methods as :class:`faultiso.fleet.trends.MemoryResiduals`, and the same
    numbers: a median is the middle value of SQLite's sort, or the mean of the two
    middle ones, as :func:`numpy.median` takes it; SQLite's arithmetic on REAL values
    is IEEE double, as numpy's.
    """

    def __init__(self, scratch: Scratch):
        self._scratch = scratch
        self._db = scratch.db
        self._db.execute("CREATE TABLE residuals (quantity TEXT NOT NULL, r REAL NOT NULL, s2 REAL NOT NULL)")
        self._indexed = False

    def add(self, quantity: str, residuals, sigmas) -> None:
        s2 = (sigmas**2).tolist()
        self._db.executemany("INSERT INTO residuals VALUES (?, ?, ?)",
                             [(quantity, r, v) for r, v in zip(residuals.tolist(), s2, strict=True)])
        self._scratch.wrote(len(s2))

    def _index(self) -> None:
        if not self._indexed:
            self._db.execute("CREATE INDEX residuals_r ON residuals (quantity, r)")
            self._db.execute("CREATE INDEX residuals_s2 ON residuals (quantity, s2)")
            self._indexed = True

    def quantities(self) -> list[str]:
        self._index()
        return [q for (q,) in self._db.execute("SELECT DISTINCT quantity FROM residuals ORDER BY quantity")]

    def _median(self, expr: str, quantity: str, *args) -> float:
        n = self._db.execute("SELECT COUNT(*) FROM residuals WHERE quantity = ?", (quantity,)).fetchone()[0]
        if not n:
            return float("nan")
        mid = [v for (v,) in self._db.execute(
            f"SELECT {expr} AS v FROM residuals WHERE quantity = ? ORDER BY v LIMIT ? OFFSET ?",
            (*args, quantity, 2 - n % 2, (n - 1) // 2))]
        return mid[0] if len(mid) == 1 else (mid[0] + mid[1]) / 2

    def median_abs_deviation(self, quantity: str) -> float:
        self._index()
        return self._median("abs(r - ?)", quantity, self._median("r", quantity))

    def median_sigma2(self, quantity: str) -> float:
        self._index()
        return self._median("s2", quantity)


class KeyFile:
    """Hex record keys in a read-only SQLite file, for ``key in keys`` from any process.

    Made once with :meth:`write`; pickles as its path (a local worker opens its own
    connection), and reopens after a fork.  Removed by :meth:`remove`, or by the
    next audit of the directory if this one is killed.
    """

    def __init__(self, path):
        self.path = Path(path)
        self._db = None
        self._pid = None

    @classmethod
    def write(cls, folder, hex_keys) -> KeyFile:
        """The keys of the iterable ``hex_keys`` (64 hex digits each) in a new file in ``folder``."""
        path = _tmp_style_name(Path(folder), "audit-done")
        with contextlib.suppress(FileNotFoundError):
            path.unlink()
        db = _connect(path)
        try:
            db.execute("BEGIN")
            db.execute("CREATE TABLE done (key BLOB PRIMARY KEY) WITHOUT ROWID")
            batch = []
            for key in hex_keys:
                batch.append((bytes.fromhex(key),))
                if len(batch) >= INSERT_BATCH:
                    db.executemany("INSERT OR IGNORE INTO done VALUES (?)", batch)
                    batch.clear()
            db.executemany("INSERT OR IGNORE INTO done VALUES (?)", batch)
            db.execute("COMMIT")
        finally:
            db.close()
        return cls(path)

    def __repr__(self) -> str:
        return f"<KeyFile {self.path.name}>"

    def __getstate__(self) -> dict:
        return {"path": self.path}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["path"])

    def _conn(self) -> sqlite3.Connection:
        if self._db is None or self._pid != os.getpid():
            # immutable: no locks and no change checks; the file is never written again
            uri = f"file:{quote(os.fspath(self.path.resolve()))}?immutable=1"
            self._db = sqlite3.connect(uri, uri=True, check_same_thread=False)
            self._db.execute(f"PRAGMA cache_size = -{CACHE_KIB}")
            self._pid = os.getpid()
        return self._db

    def __contains__(self, key: str) -> bool:
        try:
            raw = bytes.fromhex(key)
        except (TypeError, ValueError):
            return False
        return self._conn().execute("SELECT 1 FROM done WHERE key = ?", (raw,)).fetchone() is not None

    def __len__(self) -> int:
        return self._conn().execute("SELECT COUNT(*) FROM done").fetchone()[0]

    def close(self) -> None:
        if self._db is not None:
            with contextlib.suppress(sqlite3.Error):
                self._db.close()
            self._db = None

    def remove(self) -> None:
        self.close()
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()


__all__ = ["Scratch", "KeySet", "SqliteDigests", "ResidualTable", "KeyFile", "CACHE_KIB"]
