"""The audit's on-disk state (faultiso.fleet.scratch, faultiso.fleet.by_unit) gives what memory gives.

Each container is compared with its in-memory counterpart on the same input, for exact
equality: the duplicate checker's problems (the corpus pairs of tests/data/bad), set
membership, medians (numpy's), unit blocks (a DataFrame sorted in memory) and the
trends computed from them (the whole-table reference of reference_final_phase.py).
"""

from __future__ import annotations

import pickle
import tomllib
from datetime import date, timedelta
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from reference_final_phase import reference_trends

from faultiso.fleet import by_unit
from faultiso.fleet.by_unit import FrameUnits, UnitIndex
from faultiso.fleet.scratch import KeyFile, KeySet, ResidualTable, Scratch, SqliteDigests
from faultiso.fleet.trends import MemoryResiduals, TrendOptions, iter_trends, write_trends
from faultiso.records import DuplicateChecker, read_records

BAD = Path(__file__).resolve().parents[1] / "data" / "bad"
PAIRS = tomllib.loads((BAD / "cases.toml").read_text(encoding="utf-8"))["pair"]


@pytest.fixture
def scratch(tmp_path):
    s = Scratch(tmp_path)
    yield s
    s.close()
    assert not s.path.exists()


class _Upper:
    """A record's identity, source and digests, the digests in upper-case hex (kept as text, not packed)."""

    def __init__(self, record, runs=None):
        self.identity = record.identity
        self.source = record.source
        self.sha256 = record.sha256.upper()
        self.run_sha256 = runs or {rid: h.upper() for rid, h in record.run_sha256.items()}


def _problems(checker, records) -> list[tuple]:
    return [(e.code, e.message) for r in records for e in checker.add(r)]


@pytest.mark.parametrize("pair", PAIRS, ids=[p["code"] for p in PAIRS])
def test_digests_on_disk_report_what_digests_in_memory_do(pair, scratch):
    records = [r for f in pair["files"] for r in read_records(str(BAD / f))]
    records += [_Upper(r) for r in records]  # text digests never meet their packed twins
    in_memory = _problems(DuplicateChecker(), records)
    assert pair["code"] in {code for code, _ in in_memory}
    on_disk = DuplicateChecker(SqliteDigests(scratch))
    assert _problems(on_disk, records) == in_memory
    assert repr(on_disk) == repr(_checked(records))


def _checked(records):
    checker = DuplicateChecker()
    for r in records:
        checker.add(r)
    return checker


def test_digests_on_disk_a_record_twice_and_a_run_repeated_inside_one_record(scratch):
    rec = next(iter(read_records(str(BAD / "pair_copy_a.csv"))))
    h = next(iter(rec.run_sha256.values()))
    records = [rec, rec, _Upper(rec, runs={"r1": h, "r2": h})]
    got = _problems(DuplicateChecker(SqliteDigests(scratch)), records)
    assert got == _problems(DuplicateChecker(), records)
    codes = [c for c, _ in got]
    assert codes[0] == "duplicate_record" and "duplicate_run" in codes
    (message,) = [m for c, m in got if c == "duplicate_run" and "run 'r2' of" in m]
    assert "as run 'r1' of" in message


def test_key_set(scratch):
    keys = KeySet(scratch, "k")
    a, b = bytes(32), bytes([1] * 32)
    keys.add(a)
    keys.add(a)
    assert a in keys and b not in keys and len(keys) == 1
    assert a.hex() not in keys  # bytes, as the audit keeps its keys; a str never matches


def test_key_file_is_read_only_and_pickles_as_its_path(tmp_path):
    keys = [f"{i:064x}" for i in range(2500)]  # more than one insert batch
    kf = KeyFile.write(tmp_path, iter(keys))
    assert kf.path.name.startswith(".audit-done.sqlite.tmp-")  # removed by AuditStore.prepare if left
    assert len(kf) == 2500 and keys[0] in kf and keys[-1] in kf
    assert f"{9999:064x}" not in kf and "not hex" not in kf
    again = pickle.loads(pickle.dumps(kf))  # what a local worker receives
    assert again.path == kf.path and keys[1234] in again
    kf.remove()
    again.close()
    assert not kf.path.exists()


@pytest.mark.parametrize("n", [1, 2, 7, 10])
def test_residual_medians_are_numpys(scratch, n):
    rng = np.random.default_rng(n)
    disk, memory = ResidualTable(scratch), MemoryResiduals()
    for qty in ("gyro_drift_y", "heading_alignment"):
        for part in range(3):  # the residuals of several series
            r, s = rng.normal(0, 0.1, n + part), rng.uniform(0.01, 0.2, n + part)
            disk.add(qty, r, s)
            memory.add(qty, r, s)
    assert sorted(disk.quantities()) == sorted(memory.quantities())
    for qty in memory.quantities():
        assert disk.median_abs_deviation(qty) == memory.median_abs_deviation(qty)
        assert disk.median_sigma2(qty) == memory.median_sigma2(qty)


def _results_table(rng) -> pd.DataFrame:
    """A results table by hand: 7 installations, some with two serials or none, a test without a
    date, invalid rows, a parameter not tested in some records, one ambiguity group."""
    rows = []
    first = date(2020, 3, 1)
    k = 0
    for u in range(7):
        serials = ["S-A", "S-B"] if u == 2 else [None] if u == 3 else ["S-A"]
        for serial in serials:
            for t in range(2 + int(rng.integers(0, 4))):
                k += 1
                y = 0.1 * u + 0.3 * t + rng.normal(0, 0.05)
                est = y * 0.01
                row = {"record_key": f"{rng.integers(0, 2**62):064x}", "unit_id": f"U-{u}", "serial": serial,
                       "test_date": first + timedelta(days=365 * t + int(rng.integers(0, 20))),
                       "verdict": "FAIL" if abs(y) > 1 else "PASS",
                       "gyro_drift_y_estimate": est, "gyro_drift_y_lo": est - 0.0004, "gyro_drift_y_hi": est + 0.0004,
                       "gyro_drift_y_status": "within_tolerance",
                       "gyro_drift_x_estimate": np.nan if t == 1 else -est, "gyro_drift_x_lo": -est - 0.0005,
                       "gyro_drift_x_hi": -est + 0.0005, "gyro_drift_x_status": "within_tolerance",
                       "a+b_estimate": y / 2, "a+b_lo": y / 2 - 0.1, "a+b_hi": y / 2 + 0.1, "a+b_limit": 2.0,
                       "a+b_certified": True}
                if u == 4 and t == 0:
                    row["test_date"] = None  # valid, without a date: last in its unit, in no trend
                elif k % 6 == 0:
                    row.update({c: None for c in row if c.endswith(("_estimate", "_lo", "_hi"))}, verdict="INVALID")
                rows.append(row)
    return pd.DataFrame(rows).sample(frac=1.0, random_state=3).reset_index(drop=True)  # not in unit order


def _index(scratch, df, chunk_rows=3) -> UnitIndex:
    index = UnitIndex(scratch, list(df.columns))
    for start in range(0, len(df), chunk_rows):
        index.add(df.iloc[start:start + chunk_rows])
    index.finish()
    return index


def _concat(blocks) -> dict:
    blocks = list(blocks)
    return {k: np.concatenate([b[k] for b in blocks]) for k in blocks[0]}


def test_unit_blocks_from_disk_equal_the_table_sorted_in_memory(scratch, monkeypatch):
    df = _results_table(np.random.default_rng(1))
    monkeypatch.setattr(by_unit, "BLOCK_ROWS", 4)
    index = _index(scratch, df)
    blocks = list(index.blocks())
    assert len(blocks) > 3
    for b in blocks:  # whole units only
        assert len(set(zip(b["unit_id"], b["serial"], strict=True)) & _units(blocks, other_than=b)) == 0
    disk, memory = _concat(blocks), _concat(FrameUnits(df).blocks())
    assert disk.keys() == memory.keys()
    for key in disk:
        if disk[key].dtype == object:
            assert disk[key].tolist() == memory[key].tolist(), key
        else:
            np.testing.assert_array_equal(disk[key], memory[key])
    assert index.units == FrameUnits(df).units == 8  # U-2 has two serials; invalid rows count too
    assert None in disk["test_date"].tolist()  # the test without a date is kept (last in its unit)


def _units(blocks, other_than):
    return {u for b in blocks if b is not other_than for u in zip(b["unit_id"], b["serial"], strict=True)}


@pytest.mark.parametrize("model", ["linear", "piecewise"])
def test_trends_from_disk_equal_the_whole_table_reference(scratch, monkeypatch, tmp_path, model):
    df = _results_table(np.random.default_rng(2))
    monkeypatch.setattr(by_unit, "BLOCK_ROWS", 5)
    tol, units = {"gyro_drift_y": 0.01, "gyro_drift_x": 0.01}, {"gyro_drift_y": "deg/h", "gyro_drift_x": "deg/h"}
    events = (("U-1", None, date(2021, 6, 1), "recalibration"),)
    opts = TrendOptions(model=model, events=events, horizon_days=600)
    rows = list(iter_trends(_index(scratch, df), opts, tolerances=tol, units=units, residuals=ResidualTable(scratch)))
    ref = reference_trends(df, opts, tolerances=tol, units=units)
    assert len(rows) == len(ref) > 15 and max(r["n_segments"] for r in rows) == 2
    if model == "linear":  # a piecewise series has as many parameters as tests: nothing to pool
        assert len({r["repeatability"] for r in rows}) > 2
    write_trends(tmp_path / "disk.parquet", rows)
    write_trends(tmp_path / "reference.parquet", ref)
    assert (tmp_path / "disk.parquet").read_bytes() == (tmp_path / "reference.parquet").read_bytes()
