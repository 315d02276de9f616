"""Serial, local-parallel and Dask audits of the same inputs give identical results.

"Identical" is byte for byte: the hash of results.parquet, trends.parquet,
errors.csv and every diagnosis file.  The Dask run uses a real, process-based
LocalCluster of two workers.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from faultiso.fleet.audit import run_audit

OUTPUTS = ("results.parquet", "trends.parquet", "errors.csv", "duplicates.csv", "summary.json")


def _digest(out: Path) -> dict:
    d = {name: hashlib.sha256((out / name).read_bytes()).hexdigest() for name in OUTPUTS}
    d["diagnoses"] = sorted((p.name, hashlib.sha256(p.read_bytes()).hexdigest())
                            for p in (out / "diagnoses").glob("*.json"))
    return d


@pytest.fixture(scope="module")
def serial_digest(small_fleet, tmp_path_factory):
    out = tmp_path_factory.mktemp("serial") / "out"
    run_audit([small_fleet], out, engine="serial", report=False)
    return _digest(out)


def test_local_pool_matches_serial(small_fleet, serial_digest, tmp_path):
    result = run_audit([small_fleet], tmp_path / "out", engine="local", workers=2, report=False)
    assert result.workers == 2 and result.counts["diagnosed"] == 9
    assert _digest(tmp_path / "out") == serial_digest


@pytest.mark.slow
def test_dask_local_cluster_matches_serial(small_fleet, serial_digest, tmp_path):
    result = run_audit([small_fleet], tmp_path / "out", engine="dask", workers=2, report=False)
    assert result.engine == "dask" and result.workers == 2 and result.counts["diagnosed"] == 9
    assert _digest(tmp_path / "out") == serial_digest


def test_local_pool_with_fewer_files_than_workers_matches_serial(small_fleet, tmp_path):
    """One file, two workers: the audit process reads and both workers diagnose (LocalRecordEngine)."""
    one = sorted(small_fleet.glob("fleet_*.csv.gz"))[0]
    serial = run_audit([one], tmp_path / "serial", engine="serial", report=False)
    local = run_audit([one], tmp_path / "local", engine="local", workers=2, report=False)
    assert local.workers == 2 and local.counts == serial.counts
    assert _digest(tmp_path / "local") == _digest(tmp_path / "serial")


def test_local_file_workers_keep_the_first_duplicate_in_input_order(valid_fleet, tmp_path):
    """Copies across files read by different workers: the same rows, copies and duplicates.csv as serial."""
    import shutil

    src = tmp_path / "in"
    shutil.copytree(valid_fleet, src)
    files = sorted(src.glob("fleet_*.csv.gz"))
    shutil.copy(files[0], src / "zz_copy.csv.gz")
    shutil.copy(files[-1], src / "aa_copy.csv.gz")  # read first: the later original is the copy
    serial = run_audit([src], tmp_path / "serial", engine="serial", report=False)
    local = run_audit([src], tmp_path / "local", engine="local", workers=2, report=False)
    assert local.counts == serial.counts and serial.counts["copies"] > 0
    assert _digest(tmp_path / "local") == _digest(tmp_path / "serial")
