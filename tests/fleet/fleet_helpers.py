"""Small simulated fleets for the audit tests (linear simulator: fast, deterministic).

A fleet here is a few installations with yearly tests and wear that grows
linearly in tolerance units, written as one ``.csv.gz`` per year, as
datasets/fleet/ is.  The records are made with ``faultiso.sim.simulate`` and its
linear engine (faultiso's own model): fine for testing the audit's plumbing,
never for judging the model (the shipped datasets use python-ins).
"""

from __future__ import annotations

from datetime import date, timedelta
from pathlib import Path

import numpy as np
import pandas as pd

from faultiso.conventions import PARAMETER_NAMES
from faultiso.protocol import Protocol
from faultiso.sim.imperfections import WORD16_VELOCITY_LSB_MPS, Imperfections
from faultiso.sim.simulate import simulate
from faultiso.verdict.profiles import load_profile

COLUMNS = ("unit_id", "serial", "test_date", "system", "run_id", "time_s", "heading_deg", "lat_deg", "vn_mps",
           "ve_mps")
TOL = dict(load_profile("totem3000").tolerances)


def plan_fleet(n_units: int = 3, n_tests: int = 4, seed: int = 7, fast_unit: int | None = 0,
               wear: str = "gyro_drift_y") -> list[dict]:
    """Test plans: per unit a start offset, a wear rate [tol/year]; one dict per test."""
    rng = np.random.default_rng(seed)
    tests = []
    for u in range(n_units):
        unit_id = f"EPKS-{400 + u:04d}/INS1"
        offset = {n: float(rng.uniform(-0.3, 0.3)) for n in PARAMETER_NAMES}
        rate = 0.45 if u == fast_unit else float(rng.uniform(0.02, 0.08))
        sign = 1.0 if offset[wear] >= 0 else -1.0
        first = date(2021, 1, 10) + timedelta(days=int(rng.integers(0, 200)))
        for k in range(n_tests):
            d = first + timedelta(days=365 * k + int(rng.integers(-10, 11)))
            years = (d - first).days / 365.25
            vals = {n: offset[n] * TOL[n] for n in PARAMETER_NAMES}
            vals[wear] = (offset[wear] + sign * rate * years + rng.normal(0, 0.03)) * TOL[wear]
            tests.append({"unit_id": unit_id, "serial": f"TK3-{2000 + u:06d}", "test_date": d.isoformat(),
                          "values": vals, "seed": int(rng.integers(0, 2**31)), "lat_deg": 52.33})
    tests.sort(key=lambda t: (t["test_date"], t["unit_id"]))
    return tests


def record_frame(test: dict, step_s: float = 30.0, duration_s: float = 5060.0, noise_mps: float = 0.008) -> pd.DataFrame:
    prot = Protocol.plan(duration_s=duration_s, step_s=step_s, lat_deg=test["lat_deg"])
    sim = simulate(prot, test["values"], engine="linear", seed=test["seed"],
                   imperfections=Imperfections(noise_mps=noise_mps, quantization_mps=WORD16_VELOCITY_LSB_MPS),
                   unit_id=test["unit_id"], serial=test["serial"], test_date=test["test_date"], system="TOTEM-3000",
                   attitude=False)
    rec = sim.record
    return rec[[c for c in COLUMNS if c in rec.columns]]


def write_fleet(folder: Path, tests: list[dict], **frame_kw) -> list[Path]:
    """One ``fleet_<year>.csv.gz`` per year in ``folder``; returns the files."""
    folder.mkdir(parents=True, exist_ok=True)
    by_year: dict[str, list] = {}
    for t in tests:
        by_year.setdefault(t["test_date"][:4], []).append(record_frame(t, **frame_kw))
    paths = []
    for year, frames in sorted(by_year.items()):
        p = folder / f"fleet_{year}.csv.gz"
        pd.concat(frames, ignore_index=True).to_csv(p, index=False, float_format="%.12g")
        paths.append(p)
    return paths


def write_malformed(folder: Path, test: dict) -> dict[str, Path]:
    """Broken records: a missing ve_mps column, an inf velocity, a truncated gzip file."""
    folder.mkdir(parents=True, exist_ok=True)
    df = record_frame(test)
    out = {}
    p = folder / "missing_column.csv"
    df.drop(columns=["ve_mps"]).assign(test_date="2030-01-01").to_csv(p, index=False)
    out["missing_column"] = p
    bad = df.copy()
    bad["test_date"] = "2030-01-02"
    bad.loc[5, "vn_mps"] = np.inf
    p = folder / "non_finite.csv"
    bad.to_csv(p, index=False)
    out["non_finite"] = p
    import gzip

    p = folder / "corrupt_gzip.csv.gz"
    blob = gzip.compress(df.assign(test_date="2030-01-03").to_csv(index=False).encode())
    p.write_bytes(blob[: len(blob) // 2])
    out["corrupt_gzip"] = p
    return out


def write_rich_fleet(root: Path) -> dict:
    """A fleet with every case the final phase treats: 4 installations × 5 yearly tests (one
    wearing fast), a serial change (unit 0401 gets a new unit from 2024), three malformed
    records, an exact copy of a yearly file, a record with another's identity and other
    content, and a recalibration event for unit 0402 (events.csv).

    Returns {"inputs": folder, "events": events.csv path, "tests": the plans}.
    """
    import shutil

    tests = plan_fleet(n_units=4, n_tests=5, seed=21)
    for t in tests:
        if t["unit_id"] == "EPKS-0401/INS1" and t["test_date"] >= "2024-01-01":
            t["serial"] = "TK3-009999"
    inputs = root / "in"
    files = write_fleet(inputs, tests, step_s=60.0)
    write_malformed(inputs / "malformed", tests[0])
    shutil.copy(files[1], inputs / "zz_copy.csv.gz")
    other = dict(tests[2], seed=tests[2]["seed"] + 1)
    record_frame(other, step_s=60.0).to_csv(inputs / "zz_dup_identity.csv", index=False, float_format="%.12g")
    unit2 = [t for t in tests if t["unit_id"] == "EPKS-0402/INS1"]
    events = root / "events.csv"
    pd.DataFrame([{"unit_id": unit2[0]["unit_id"], "date": unit2[2]["test_date"], "event": "recalibration"}]).to_csv(
        events, index=False)
    return {"inputs": inputs, "events": events, "tests": tests}
