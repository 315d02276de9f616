"""The audit process's memory is flat in the number of records (issue 7 §6: "Stream; never load
the fleet first").

The audit keeps an Entry (a record's metadata) in memory only until the record and every
earlier one are finished; then the entry goes to a spill file and the final tables are
written from it.  The number of entries held at once must therefore stay at a few per
worker, however many records the audit sees.  This counts entries, not bytes or seconds:
deterministic, and independent of the machine.
"""

from __future__ import annotations

import shutil

import pandas as pd
import pytest
from fleet_helpers import plan_fleet, write_fleet

from faultiso.fleet import audit as audit_mod
from faultiso.fleet.audit import run_audit

N_UNITS, N_TESTS = 30, 5  # 150 records in 5 yearly files, plus a copied file


@pytest.fixture(scope="module")
def many_records(tmp_path_factory):
    root = tmp_path_factory.mktemp("many") / "in"
    files = write_fleet(root, plan_fleet(n_units=N_UNITS, n_tests=N_TESTS, seed=3), step_s=60.0)
    shutil.copy(files[0], root / "zz_copy.csv.gz")  # exact copies: reported, not diagnosed twice
    return root


@pytest.mark.parametrize(("engine", "workers"), [("serial", 1), ("local", 2)])
def test_entries_held_stay_bounded(many_records, tmp_path, engine, workers):
    audit_mod.LAST_MAX_HELD["entries"] = -1
    res = run_audit([many_records], tmp_path / "out", engine=engine, workers=workers, report=False)
    records = N_UNITS * N_TESTS
    assert res.counts["records"] == records
    assert res.counts["copies"] > 0
    held = audit_mod.LAST_MAX_HELD["entries"]
    # a few per worker (those in flight and the finished ones behind the oldest unfinished),
    # against the 150 + copies an audit that kept every entry would hold
    assert 1 <= held <= 4 * workers + 4, held
    df = pd.read_parquet(tmp_path / "out" / "results.parquet")
    assert len(df) == records and df["record_key"].is_unique
    # the first occurrence of each copied record carries duplicate_record, written after it was spilled
    assert df["duplicate"].str.contains("duplicate_record").sum() == res.counts["copies"]
