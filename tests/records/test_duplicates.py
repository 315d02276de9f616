"""The duplicate checker keeps digests as bytes: what it reports is what comparing the text gives.

The corpus pairs (tests/data/bad/cases.toml) are read with the real reader and fed to the
checker twice: with the records' own (hex) digests, and with the same digests in upper case,
which the checker cannot pack and keeps as text.  Both must report the same problems, and
packing must never make two different digests equal.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from faultiso.records import DuplicateChecker, read_records
from faultiso.records.readers import _packed

BAD = Path(__file__).resolve().parents[1] / "data" / "bad"
PAIRS = tomllib.loads((BAD / "cases.toml").read_text(encoding="utf-8"))["pair"]


class _Upper:
    """A record's identity, source and digests, with the digests in upper-case hex."""

    def __init__(self, record):
        self.identity = record.identity
        self.source = record.source
        self.sha256 = record.sha256.upper()
        self.run_sha256 = {rid: h.upper() for rid, h in record.run_sha256.items()}


def _problems(records) -> list[tuple]:
    checker = DuplicateChecker()
    return [(e.code, e.message) for r in records for e in checker.add(r)]


@pytest.mark.parametrize("pair", PAIRS, ids=[p["code"] for p in PAIRS])
def test_packed_digests_report_what_text_digests_do(pair):
    records = [r for f in pair["files"] for r in read_records(str(BAD / f))]
    packed = _problems(records)
    assert packed and {code for code, _ in packed} == {pair["code"]}
    assert _problems([_Upper(r) for r in records]) == packed


def test_a_record_twice_and_a_run_repeated_inside_one_record():
    rec = next(iter(read_records(str(BAD / "pair_copy_a.csv"))))
    assert [c for c, _ in _problems([rec, rec])] == ["duplicate_record"]

    class TwoSameRuns(_Upper):
        def __init__(self, record):
            super().__init__(record)
            h = next(iter(record.run_sha256.values()))
            self.run_sha256 = {"r1": h, "r2": h}

    (code, message), = _problems([TwoSameRuns(rec)])
    assert code == "duplicate_run"
    assert "run 'r2' of" in message and "as run 'r1' of" in message


def test_packing_is_exact():
    h = "ab" * 32
    assert _packed(h) == bytes.fromhex(h)
    for text in ("AB" * 32, "abc", "not hex"):
        assert _packed(text) == text
    assert _packed("AB" * 32) != _packed("ab" * 32)
    assert repr(DuplicateChecker()) == "<DuplicateChecker 0 identities, 0 run digests>"
