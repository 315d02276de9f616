"""``faultiso bench worst``: the record shapes that cost the most, timed against issue 14 §4.

Issue 14 §4 sets the limits: no record of ≤ 5,000 rows may take more than 1 s to diagnose,
and none of ≤ 50,000 rows more than 5 s, on any input.  The accuracy benchmarks time
records of one kind (a few hundred samples at a 10-s step); the costly inputs are other
shapes, each made here (linear simulator and :mod:`faultiso.sim.imperfections`: the time
does not depend on who made the data):

* ``level_75N_1s`` — the case the issue measured at 1,102 s: a level four-heading test at
  75° N, 1-s output step, runs of T_s/4 + 1 min, 5,308 samples, healthy, no glitches;
* ``turns_jitter_5k`` — four runs, each with a 180° turn at 5 deg/s in its middle recorded
  as a measured attitude track, on a jittered time base (each step 1 ± 0.4 × the nominal:
  a bus timestamped on arrival), so that almost every step has its own length; 5,000
  samples;
* ``turns_jitter_50k`` — the same with 50,000 samples (a record above the model's
  sample limit is diagnosed as block means, as every record is);
* ``level_1s_50k`` — four level runs of 12,500 s at a 1-s step, 50,000 samples.

Each shape is diagnosed for ``repeat`` seeds, each seed a new record (new noise, new
jitter: no cache of a step length or a run carries over), in one process that has already
called ``Diagnoser.warm_up()`` and diagnosed the shipped demo record (imports and compiled
kernels loaded, as at a station that keeps faultiso running).  Both wall and CPU time are reported, median and maximum.
One more figure per shape is what a technician at a fresh shell waits for: the whole
``faultiso diagnose FILE`` process, imports included, on the first seed's record written as
CSV.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections import Counter

import numpy as np

from faultiso.bench import machine_description, source_revision

SCHEMA = "faultiso.bench.worst/1"

#: The shapes: name → (what it is, samples, limit of issue 14 §4 [s]).
SHAPES = {
    "level_75N_1s": ("level, 4 headings, 75° N, 1-s step, runs of T_s/4 + 1 min, healthy", 5308, 1.0),
    "turns_jitter_5k": ("4 runs with a 180° turn at 5 deg/s (measured track), jittered time base", 5000, 1.0),
    "turns_jitter_50k": ("the same, 50,000 samples (diagnosed as block means)", 50000, 5.0),
    "level_1s_50k": ("level, 4 headings, 1-s step, 12,500-s runs", 50000, 5.0),
}
#: The fault of the faulty seeds [reporting units] (even seeds; odd seeds are healthy).
FAULT = {"gyro_drift_y": 0.03}
#: Turn rate of the turning shapes [deg/s] and the relative jitter of their time base [-].
TURN_RATE_DEG_S = 5.0
JITTER = 0.4


def _turning_run(run_id: str, heading0_deg: float, duration_s: float, samples: int, rng):
    """A run with a 180° turn at :data:`TURN_RATE_DEG_S` in its middle, on a jittered time base."""
    from faultiso.protocol import AttitudeTrack, Position, Run

    step = duration_s / samples
    t = np.cumsum(step * (1.0 + JITTER * rng.uniform(-1.0, 1.0, samples)))
    t = t * (duration_s / t[-1])
    t_turn = 0.5 * duration_s
    heading = heading0_deg + np.clip((t - t_turn) * TURN_RATE_DEG_S, 0.0, 180.0)
    zeros = np.zeros(samples)
    track = AttitudeTrack(t, zeros, zeros, heading)
    t_end = t_turn + 180.0 / TURN_RATE_DEG_S
    positions = (Position(0.0, heading0_deg), Position(t_end, heading0_deg + 180.0))
    return Run(run_id, t, positions, track), heading


def make_shape(shape: str, seed: int = 0):
    """The record of ``shape`` for ``seed``: (Record, DataFrame)."""
    from faultiso.constants import schuler_period_s
    from faultiso.protocol import Position, Protocol, Run
    from faultiso.records import read_record
    from faultiso.sim.imperfections import Imperfections, apply_imperfections
    from faultiso.sim.linear import simulate_linear
    from faultiso.units import DEG

    if shape not in SHAPES:
        raise ValueError(f"The 'shape' parameter of make_shape must be one of {', '.join(SHAPES)}. "
                         f"Got {shape!r} instead.")
    _, samples, _ = SHAPES[shape]
    rng = np.random.default_rng([seed, samples])
    per_run = [samples // 4 + (1 if k < samples % 4 else 0) for k in range(4)]
    values = dict(FAULT) if seed % 2 == 0 and shape != "level_75N_1s" else {}
    headings = None
    if shape == "level_75N_1s":
        # T_s/4 + 1 min per run (1,327 s at 1 s: the accuracy set's short condition).
        lat = 75.0
        runs = tuple(Run(f"r{k + 1}", np.arange(float(n)), (Position(0.0, 90.0 * k),))
                     for k, n in enumerate(per_run))
        imp = Imperfections(noise_mps=0.002, quantization_mps=2.0**-9)
    elif shape == "level_1s_50k":
        lat = 52.0
        runs = tuple(Run(f"r{k + 1}", np.arange(1.0, n + 1.0), (Position(0.0, 90.0 * k),))
                     for k, n in enumerate(per_run))
        imp = Imperfections(noise_mps=0.005, quantization_mps=2.0**-9, outlier_rate=0.01)
    else:
        lat = 45.0
        duration = float(schuler_period_s(lat * DEG))
        built = [_turning_run(f"r{k + 1}", 90.0 * k, duration, n, rng) for k, n in enumerate(per_run)]
        runs = tuple(r for r, _ in built)
        headings = [h for _, h in built]
        imp = Imperfections(noise_mps=0.005, quantization_mps=2.0**-9, outlier_rate=0.01)
    df = simulate_linear(Protocol(lat_deg=lat, runs=runs), values, unit_id=f"WORST-{shape}-{seed}",
                         attitude=False)
    df = df.drop(columns=[c for c in ("north_m", "east_m") if c in df])
    if headings is not None:
        # The record carries the table's measured heading at every sample (the track), not the
        # positions' instantaneous headings the simulator writes.
        df["heading_deg"] = np.concatenate(headings) % 360.0
    df = apply_imperfections(df, imp, np.random.default_rng([seed, samples, 1]))
    return read_record(df), df


def _fresh_process_s(df, profile: str) -> tuple[float, str]:
    """Wall time of a whole ``faultiso diagnose FILE`` process on ``df`` written as CSV [s]."""
    with tempfile.TemporaryDirectory(prefix="faultiso-bench-worst-") as tmp:
        path = os.path.join(tmp, "record.csv")
        df.to_csv(path, index=False)
        cmd = [sys.executable, "-c", "import sys; from faultiso.cli import main; sys.exit(main())",
               "diagnose", path, "--profile", profile, "--format", "json", "-o", os.path.join(tmp, "out.json")]
        # The child imports the faultiso this process runs (not one its working directory
        # or an inherited PYTHONPATH would put first), from a neutral working directory.
        import faultiso

        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join([os.path.dirname(os.path.dirname(os.path.abspath(faultiso.__file__))),
                                             *filter(None, [env.get("PYTHONPATH")])])
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False, cwd=tmp, env=env)
        wall = time.perf_counter() - t0
    return wall, f"exit {proc.returncode}"


def run_worst(shapes=tuple(SHAPES), repeat: int = 5, profile: str = "totem3000", fresh_process: bool = True,
              progress=None) -> dict:
    """Time every shape; returns a JSON-ready dict."""
    from faultiso.verdict.diagnosis import Diagnoser
    from faultiso.verdict.profiles import load_profile

    prof = load_profile(profile)
    # The process a station keeps running: imports done, kernels compiled (Diagnoser.warm_up),
    # one record (the demo) diagnosed.
    Diagnoser(prof).warm_up().diagnose(_demo_record())
    rows = []
    for shape in shapes:
        what, samples, limit = SHAPES[shape]
        wall, cpu, verdicts, first_df = [], [], Counter(), None
        for seed in range(repeat):
            if progress:
                progress(f"{shape} seed {seed}")
            record, df = make_shape(shape, seed)
            if first_df is None:
                first_df = df
            w0, c0 = time.perf_counter(), time.process_time()
            diag = Diagnoser(prof).diagnose(record)
            wall.append(time.perf_counter() - w0)
            cpu.append(time.process_time() - c0)
            verdicts[diag.verdict] += 1
        row = {"shape": shape, "what": what, "samples": samples, "limit_s": limit, "seeds": repeat,
               "wall_median_s": statistics.median(wall), "wall_max_s": max(wall),
               "cpu_median_s": statistics.median(cpu), "cpu_max_s": max(cpu),
               "verdicts": dict(verdicts), "met": max(wall) <= limit}
        if fresh_process:
            if progress:
                progress(f"{shape}: faultiso diagnose in a fresh process")
            row["fresh_process_wall_s"], row["fresh_process_exit"] = _fresh_process_s(first_df, profile)
        rows.append(row)
    return {"schema": SCHEMA, "machine": machine_description(), "date": time.strftime("%Y-%m-%d %H:%M %Z"),
            "source": source_revision(), "profile": prof.name, "load_after": list(os.getloadavg()),
            "rows": rows}


def _demo_record():
    from faultiso.bench.limits import _datasets
    from faultiso.records import read_record

    return read_record(str(_datasets() / "demo.csv"))


def render(result: dict, markdown: bool = False) -> str:
    """A text or Markdown table of a :func:`run_worst` result."""
    header = ["shape", "samples", "limit", "wall median", "wall max", "CPU max", "verdicts", "§4",
              "fresh `faultiso diagnose`" if markdown else "fresh process"]
    rows = []
    for r in result["rows"]:
        fresh = r.get("fresh_process_wall_s")
        rows.append([f"{r['shape']}: {r['what']}", f"{r['samples']:,}", f"{r['limit_s']:g} s",
                     f"{r['wall_median_s']:.2f} s", f"{r['wall_max_s']:.2f} s", f"{r['cpu_max_s']:.2f} s",
                     ", ".join(f"{k} {v}" for k, v in sorted(r["verdicts"].items())),
                     "met" if r["met"] else "MISSED", "–" if fresh is None else f"{fresh:.2f} s"])
    if markdown:
        def esc(x):
            return str(x).replace("|", "\\|")
        out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        out += ["| " + " | ".join(esc(c) for c in row) + " |" for row in rows]
        return "\n".join(out) + "\n"
    widths = [max(len(str(x)) for x in col) for col in zip(header, *rows, strict=True)]
    lines = [f"machine: {result['machine']}", f"date: {result['date']}; profile {result['profile']}", ""]
    lines.append("  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True)))
    lines += ["  ".join(str(c).ljust(w) for c, w in zip(row, widths, strict=True)) for row in rows]
    return "\n".join(lines) + "\n"


__all__ = ["SHAPES", "make_shape", "render", "run_worst"]
