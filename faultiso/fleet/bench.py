"""The fleet-audit benchmark: a perturbed 10,000-record input, throughput, scaling, memory.

``faultiso bench audit --input DIR`` makes the input when DIR holds none, then
audits it and prints the figures (docs/fleet.md, "Benchmark").

The input.  Each record is a long-protocol record of ``datasets/benchmark``
(python-ins, four headings, one Schuler period at 30 s: 676 samples), given a
new identity and perturbed with its own seed ``default_rng([seed, i])``: extra
white noise σ ∈ {0.002, 0.004, 0.008} m/s on both velocity channels, the 16-bit
velocity quantization applied again, and in a quarter of the records 2 % of the
samples hit by 1–10 m/s spikes.  500 records per ``bench_audit_NNN.csv.gz``, so
every file holds many records, as a station's export does.  Without
``datasets/benchmark`` the bases are simulated with the linear model instead
(said in the output).

The figures.  ``diagnosed_per_s`` is records diagnosed per second of wall time
from the engine's start to the last result (worker start-up and the reading are
included, the final tables are not); ``wall_s`` is the whole audit.  Peak memory
is the largest sum of the resident set sizes (RSS) of the audit process and all its
children (workers, a Dask cluster), sampled every 0.25 s: an upper bound, since
shared library pages are counted once per process.
"""

from __future__ import annotations

import json
import os
import platform
import threading
import time
from pathlib import Path

import numpy as np

#: Records per generated file.
RECORDS_PER_FILE = 500
#: Extra white noise of the perturbed records [m/s].
EXTRA_NOISE_MPS = (0.002, 0.004, 0.008)
#: Share of perturbed records with spikes, share of their samples hit, spike size range [m/s].
SPIKED_RECORDS = 0.25
SPIKED_SAMPLES = 0.02
SPIKE_RANGE_MPS = (1.0, 10.0)
DEFAULT_SEED = 20260314
COLUMNS = ("unit_id", "serial", "test_date", "system", "run_id", "time_s", "heading_deg", "lat_deg", "vn_mps",
           "ve_mps")


def _base_frames(source: Path | None, limit: int | None = None):
    """The base records: long-protocol records of datasets/benchmark, or linear simulations."""
    import pandas as pd

    frames = []
    if source is not None and (source / "truth.json").is_file():
        truth = json.loads((source / "truth.json").read_text())
        for entry in truth["records"]:
            if entry.get("extra", {}).get("protocol_length") != "long":
                continue
            path = source / entry["file"]
            if path.is_file():
                frames.append(pd.read_csv(path))
            if limit and len(frames) >= limit:
                break
        if frames:
            return frames, f"{len(frames)} long-protocol python-ins records of {source}"
    from faultiso.sim.datasets import build_specs
    from faultiso.sim.simulate import simulate

    for spec in build_specs("benchmark", count=40)[::2][:limit]:
        sim = simulate(spec.protocol, spec.values, engine="linear", seed=spec.record_seed,
                       imperfections=spec.imperfections, length_jitter_s=spec.length_jitter_s,
                       misalign_samples=spec.misalign_samples, unit_id=spec.unit_id, serial=spec.serial,
                       test_date=spec.test_date, system=spec.system, attitude=False)
        frames.append(sim.record[[c for c in COLUMNS if c in sim.record.columns]])
    return frames, f"{len(frames)} linear-model records (datasets/benchmark not found)"


def perturb(base, index: int, seed: int = DEFAULT_SEED):
    """Record ``index`` of the benchmark input from its base frame (a new DataFrame)."""
    from faultiso.sim.imperfections import WORD16_VELOCITY_LSB_MPS, quantize

    rng = np.random.default_rng([seed, index])
    df = base.copy()
    sigma = float(rng.choice(EXTRA_NOISE_MPS))
    for col in ("vn_mps", "ve_mps"):
        v = df[col].to_numpy(dtype=float) + rng.normal(0.0, sigma, len(df))
        df[col] = quantize(v, WORD16_VELOCITY_LSB_MPS)
    if rng.random() < SPIKED_RECORDS:
        hit = np.flatnonzero(rng.random(len(df)) < SPIKED_SAMPLES)
        cols = rng.integers(0, 2, len(hit))
        size = rng.uniform(*SPIKE_RANGE_MPS, len(hit)) * rng.choice([-1.0, 1.0], len(hit))
        for c, name in enumerate(("vn_mps", "ve_mps")):
            rows = hit[cols == c]
            df.loc[df.index[rows], name] = df[name].to_numpy()[rows] + size[cols == c]
    df["unit_id"] = f"P-{index:05d}"
    df["serial"] = f"PSN-{index:05d}"
    return df


def make_input(out_dir: str | os.PathLike, count: int = 10_000, *, seed: int = DEFAULT_SEED,
               source: str | os.PathLike | None = "datasets/benchmark", bases: int | None = None) -> dict:
    """Write ``count`` perturbed records into ``out_dir``; returns what was made.

    ``bases`` limits the number of base records (all by default).
    """
    import pandas as pd

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    bases, origin = _base_frames(Path(source) if source else None, bases)
    samples = []
    for f0 in range(0, count, RECORDS_PER_FILE):
        frames = [perturb(bases[i % len(bases)], i, seed) for i in range(f0, min(count, f0 + RECORDS_PER_FILE))]
        samples += [len(f) for f in frames]
        pd.concat(frames, ignore_index=True).to_csv(out / f"bench_audit_{f0 // RECORDS_PER_FILE:03d}.csv.gz",
                                                    index=False, float_format="%.10g")
    info = {"records": count, "files": (count + RECORDS_PER_FILE - 1) // RECORDS_PER_FILE, "origin": origin,
            "seed": seed, "mean_samples": float(np.mean(samples)), "elapsed_s": time.perf_counter() - t0}
    (out / "bench_input.json").write_text(json.dumps(info, indent=2) + "\n")
    return info


#: The fixed-cost targets of issue 13 §3: figure → (case, most allowed multiple of one diagnosis).
FLEET_TARGETS = {"audit of the shipped fleet ÷ one diagnose": ("audit", 4.0),
                 "resume with nothing to do ÷ one diagnose": ("resume", 1.2)}


def check_resume_did_nothing(stderr: str) -> None:
    """Raise unless ``stderr`` of ``faultiso audit … --resume`` says it diagnosed nothing: a resume
    that did work is not the no-op case the ratio is about, and is never timed as one."""
    if "diagnosed now 0," not in stderr or "up to date" not in stderr:
        raise RuntimeError("the resume of a finished audit diagnosed records (it should find the audit up to "
                           f"date and return at once): {stderr[-800:]}")


def fleet_ratios(fleet: str | Path, record: str | Path, repeat: int = 3, progress=None) -> dict:
    """The audit's fixed cost as ratios to one CLI diagnosis timed in the same run (issue 13 §3).

    Each round runs, as fresh processes of the console script: ``faultiso diagnose RECORD``,
    ``faultiso audit FLEET --out NEW`` and ``faultiso audit FLEET --out NEW --resume`` (which must
    diagnose nothing).  Wall and CPU [s] per case (median, max); ratios of wall-time medians.
    """
    import shutil
    import statistics
    import subprocess
    import tempfile

    from faultiso.bench.cli import console_script, run_process

    script = console_script()
    if script is None:
        raise ValueError("the faultiso console script is not installed in this environment; install faultiso "
                         "with pip (pip install .)")
    fleet, record = Path(fleet), Path(record)
    times: dict = {"diagnose": [], "audit": [], "resume": []}
    status = None
    with tempfile.TemporaryDirectory(prefix="faultiso-bench-fleet-") as tmp:
        for rep in range(repeat):
            if progress:
                progress(f"fleet ratios, round {rep + 1}/{repeat}")
            times["diagnose"].append(run_process([script, "diagnose", str(record), "-q"], 1))
            out = Path(tmp) / f"audit{rep}"
            args = [script, "audit", str(fleet), "--out", str(out), "--no-progress"]
            if status is None:   # the shipped fleet has invalid records: its status is 3; learnt once, untimed
                status = subprocess.run(args, capture_output=True).returncode
                shutil.rmtree(out, ignore_errors=True)
            times["audit"].append(run_process(args, status))
            err: list = []
            times["resume"].append(run_process([*args, "--resume"], status, stderr_out=err))
            check_resume_did_nothing(err[0])
    cases = {k: {"cpu_s": {"median": statistics.median(c for c, _ in v), "max": max(c for c, _ in v)},
                 "wall_s": {"median": statistics.median(w for _, w in v), "max": max(w for _, w in v)},
                 "values": [list(x) for x in v]} for k, v in times.items()}
    diag = cases["diagnose"]["wall_s"]["median"]
    ratios = [{"figure": f, "wall_ratio": cases[c]["wall_s"]["median"] / diag, "target": t,
               "met": cases[c]["wall_s"]["median"] / diag <= t} for f, (c, t) in FLEET_TARGETS.items()]
    return {"fleet": str(fleet), "record": str(record), "repeat": repeat, "cases": cases, "ratios": ratios,
            "load": list(os.getloadavg())}


def render_fleet_ratios(r: dict, markdown: bool = False) -> str:
    """The fixed-cost figures as a table (text or Markdown)."""
    rows = [(f"`faultiso {k}`" if markdown else k, f"{c['wall_s']['median']:.2f}", f"{c['wall_s']['max']:.2f}",
             f"{c['cpu_s']['median']:.2f}") for k, c in r["cases"].items()]
    lines = ["| case | wall median [s] | wall max [s] | CPU median [s] |", "|---|---|---|---|"]
    lines += [f"| {a} | {b} | {c} | {d} |" for a, b, c, d in rows]
    lines += ["", "| figure (issue 13 §3) | wall ratio | target | status |", "|---|---|---|---|"]
    lines += [f"| {x['figure']} | {x['wall_ratio']:.2f} | ≤ {x['target']:g} | {'PASS' if x['met'] else 'MISS'} |"
              for x in r["ratios"]]
    load = r["load"]
    lines += ["", f"{r['repeat']} rounds of diagnose, audit and resume in turn on `{r['fleet']}`; load average "
                  f"after {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f}."]
    return "\n".join(lines)


class _MemorySampler:
    """Peak of the summed RSS of this process and its children, sampled in a thread."""

    def __init__(self, period_s: float = 0.25):
        try:
            import psutil
        except ModuleNotFoundError as exc:  # the optional extra "bench"
            raise ModuleNotFoundError("the audit benchmark's memory sampler needs psutil, from faultiso's optional "
                                      "extra 'bench'; install it with: pip install 'faultiso[bench]'",
                                      name=exc.name) from exc

        self._psutil = psutil
        self.period_s = period_s
        self.peak_bytes = 0
        self.peak_self_bytes = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        me = self._psutil.Process()
        while not self._stop.is_set():
            total = 0
            try:
                own = me.memory_info().rss
                total = own
                for c in me.children(recursive=True):
                    try:
                        total += c.memory_info().rss
                    except self._psutil.Error:
                        pass
                self.peak_self_bytes = max(self.peak_self_bytes, own)
            except self._psutil.Error:
                pass
            self.peak_bytes = max(self.peak_bytes, total)
            self._stop.wait(self.period_s)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(5)


def machine() -> dict:
    """The machine the figures were measured on."""
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    from faultiso.fleet.audit import default_workers

    return {"cpu": cpu, "cpus_available": default_workers(), "python": platform.python_version(),
            "platform": platform.platform()}


def run(input_dir: str | os.PathLike, out_dir: str | os.PathLike, *, engine: str = "local", workers: int = 2,
        files: int | None = None, null_diagnosis: bool = False) -> dict:
    """Audit the benchmark input (its first ``files`` files) and measure.

    ``null_diagnosis`` measures the audit machinery alone (see
    :data:`faultiso.fleet.engines.NULL_DIAGNOSIS_ENV`).
    """
    from faultiso.fleet.audit import run_audit
    from faultiso.fleet.engines import NULL_DIAGNOSIS_ENV

    paths = sorted(str(p) for p in Path(input_dir).glob("bench_audit_*.csv.gz"))
    if files:
        paths = paths[:files]
    load0 = os.getloadavg()
    saved = os.environ.get(NULL_DIAGNOSIS_ENV)
    if null_diagnosis:
        os.environ[NULL_DIAGNOSIS_ENV] = "1"
    else:
        os.environ.pop(NULL_DIAGNOSIS_ENV, None)
    try:
        with _MemorySampler() as mem:
            t0 = time.perf_counter()
            result = run_audit(paths, out_dir, engine=engine, workers=workers, overwrite=True)
            wall = time.perf_counter() - t0
    finally:
        if saved is None:
            os.environ.pop(NULL_DIAGNOSIS_ENV, None)
        else:
            os.environ[NULL_DIAGNOSIS_ENV] = saved
    load1 = os.getloadavg()
    return {"engine": engine, "workers": workers, "null_diagnosis": null_diagnosis,
            "records": result.counts["records"],
            "diagnosed": result.counts["diagnosed"], "diagnosed_per_s": round(result.diagnosed_per_s, 2),
            "wall_s": round(wall, 1), "end_to_end_per_s": round(result.counts["records"] / wall, 2),
            "peak_rss_mib": round(mem.peak_bytes / 2**20), "peak_parent_rss_mib": round(mem.peak_self_bytes / 2**20),
            "load_before": [round(x, 2) for x in load0], "load_after": [round(x, 2) for x in load1],
            "exit_code": result.exit_code}


def markdown_row(r: dict) -> str:
    mode = "null" if r.get("null_diagnosis") else "real"
    return (f"| {r['engine']} | {r['workers']} | {mode} | {r['records']} | {r['diagnosed_per_s']:.1f} | "
            f"{r['end_to_end_per_s']:.1f} | {r['wall_s']:.0f} | {r['peak_rss_mib']} | {r['load_before'][0]:.1f} |")


__all__ = ["make_input", "perturb", "run", "machine", "markdown_row"]
