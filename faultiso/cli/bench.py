"""``faultiso bench``: speed and accuracy benchmarks, measured side by side in one run."""

from __future__ import annotations

import os

import typer

from faultiso.cli._common import guarded

bench_app = typer.Typer(help="Benchmarks: figures for docs/benchmarks.md, measured on this machine.",
                        no_args_is_help=True)


@bench_app.command("build")
@guarded()
def bench_build(repeat: int = typer.Option(50, "--repeat", min=5, help="Timed repetitions.")):
    """Time building the sensitivity matrix A (4 runs × 170 samples × 9 parameters; target ≤ 5 ms)."""
    from faultiso.bench.build import report, run_build_benchmark

    typer.echo(report(run_build_benchmark(repeat)))


@bench_app.command("accuracy")
@guarded()
def bench_accuracy(
    dataset: str = typer.Option("datasets/benchmark", "--dataset", help="Folder with truth.json and the records."),
    methods: str = typer.Option("faultiso,paper,ols,lasso", "--methods",
                                help="Comma-separated: faultiso, paper, ols, lasso."),
    limit: int = typer.Option(0, "--limit", min=0, help="Only the first N records (0: all)."),
    workers: int = typer.Option(1, "--workers", min=1, max=8, help="Worker processes."),
    calibration: str = typer.Option("global", "--calibration",
                                    help="Matched false-alarm thresholds: 'global' or per 'condition'."),
    json_path: str = typer.Option("", "--json", help="Also write the raw per-record outcomes to this file."),
    markdown: str = typer.Option("", "--markdown", help="Also write the tables as Markdown to this file."),
    from_json: str = typer.Option("", "--from-json", help="Re-render a saved --json result instead of running."),
    profile: str = typer.Option("", "--profile",
                                help="Profile to diagnose with (name or TOML path); default the truth file's."),
):
    """Isolation accuracy of faultiso and the baselines on a labelled set (issue 8; targets of issue 3 §7)."""
    import json
    import sys

    from faultiso.bench.accuracy import METHODS, render, run_accuracy, summarize

    if not from_json:
        # Checked before any work: outside a checkout the default dataset is absent (issue 13 §5).
        if not os.path.isfile(os.path.join(dataset, "truth.json")):
            raise typer.BadParameter(
                f"{dataset!r} holds no truth.json, so there is nothing to measure. The benchmark needs a labelled "
                "set of records with its truth.json: the 400-record datasets/benchmark of a faultiso checkout "
                "(run from the checkout, or give --dataset PATH/datasets/benchmark), or one made there by "
                "'python datasets/generate.py --seed 20260314 --count 400'", param_hint="--dataset")
        unknown = [m.strip() for m in methods.split(",") if m.strip() and m.strip() not in METHODS]
        if unknown:
            raise typer.BadParameter(f"unknown method(s) {', '.join(unknown)}; expected some of "
                                     f"{', '.join(METHODS)}", param_hint="--methods")
    if from_json:
        with _open_json(from_json, "r") as fh:
            raw = json.load(fh)
    else:
        chosen = tuple(m.strip() for m in methods.split(",") if m.strip())

        def progress(done, total):
            if sys.stderr.isatty():
                sys.stderr.write(f"\r{done}/{total} records")
                sys.stderr.flush()

        raw = run_accuracy(dataset, chosen, limit or None, workers, progress, profile=profile or None)
        if sys.stderr.isatty():
            sys.stderr.write("\n")
        raw["command"] = "faultiso bench accuracy " + " ".join(sys.argv[3:]) if len(sys.argv) > 3 else \
            "faultiso bench accuracy"
        if json_path:
            raw["json_path"] = json_path
            with _open_json(json_path, "w") as fh:
                json.dump(raw, fh, allow_nan=False)
    summary = summarize(raw, calibration)
    typer.echo(render(raw, summary))
    if markdown:
        with open(markdown, "w") as fh:
            fh.write(render(raw, summary, markdown=True))


@bench_app.command("speed")
@guarded()
def bench_speed(
    sizes: str = typer.Option("170,680,5000,50000", "--sizes",
                              help="Comma-separated record sizes [rows of the stacked system: vn and ve samples]."),
    repeat: int = typer.Option(30, "--repeat", min=3, help="Most repetitions of each timing."),
    budget: float = typer.Option(4.0, "--budget", min=0.1, help="Seconds to spend on each timing, at least 3 reps."),
    audit_inputs: str = typer.Option("datasets/fleet/fleet_*.csv.gz", "--audit-inputs",
                                     help="Records for the audit-throughput measurement."),
    no_audit: bool = typer.Option(False, "--no-audit", help="Skip the audit-throughput measurement."),
    json_path: str = typer.Option("", "--json", help="Also write the raw result to this file."),
    markdown: str = typer.Option("", "--markdown", help="Also write the tables as Markdown to this file."),
    from_json: str = typer.Option("", "--from-json", help="Re-render a saved --json result instead of running."),
):
    """Latency of a full diagnosis by stage, beside naive cvxpy, DPP, direct Clarabel and the Gram floor."""
    import json
    import sys

    from faultiso.bench.speed import render, run_speed

    if from_json:
        with _open_json(from_json, "r") as fh:
            result = json.load(fh)
    else:
        try:
            size_list = tuple(int(x) for x in sizes.split(",") if x.strip())
        except ValueError:
            raise typer.BadParameter(f"--sizes must be comma-separated integers. Got {sizes!r} instead.") from None

        def progress(what):
            if sys.stderr.isatty():
                sys.stderr.write(f"measuring {what}\n")

        result = run_speed(size_list, repeat=repeat, budget_s=budget,
                           audit_inputs=None if no_audit else audit_inputs, progress=progress)
        result["command"] = "faultiso bench speed" + ("" if len(sys.argv) <= 3 else " " + " ".join(sys.argv[3:]))
        if json_path:
            result["json_path"] = json_path
            with _open_json(json_path, "w") as fh:
                json.dump(result, fh, indent=1, allow_nan=False)
    typer.echo(render(result))
    if markdown:
        with open(markdown, "w") as fh:
            fh.write(render(result, markdown=True))


@bench_app.command("cli")
@guarded()
def bench_cli(
    record: str = typer.Option("datasets/totem3000/demo.csv", "--record",
                               help="The record diagnosed (it must FAIL, as the demo does: exit status 1)."),
    repeat: int = typer.Option(7, "--repeat", min=5, help="Runs of each command, alternating."),
    json_path: str = typer.Option("", "--json", help="Also write the raw result to this file (for 'faultiso "
                                  "bench page --cli')."),
):
    """Start-up cost of the CLI: a diagnosis, an HTML report and --help as CPU ratios to importing numpy
    and pandas, and the first diagnosis after an install (issue 13 §2)."""
    import json
    import shlex
    import sys
    from datetime import UTC, datetime

    from faultiso.bench import machine_description, source_revision
    from faultiso.bench.cli import console_script, render, run_cli_bench

    if not os.path.isfile(record):
        raise typer.BadParameter(f"{record}: no such record. By default it is the demo record of a faultiso "
                                 "checkout (datasets/totem3000/demo.csv): run from the checkout, or give a "
                                 "record that FAILs", param_hint="--record")
    if console_script() is None:
        raise typer.BadParameter("the faultiso console script is not installed in this environment; "
                                 "install faultiso with pip (pip install .)")
    if json_path and not os.path.isdir(os.path.dirname(os.path.abspath(json_path))):
        raise typer.BadParameter(f"the directory of {json_path} does not exist; create it first",
                                 param_hint="--json")

    def progress(what):
        if sys.stderr.isatty():
            sys.stderr.write(f"\r{what[:100]:100s}")
            sys.stderr.flush()

    raw = run_cli_bench(record, repeat=repeat, progress=progress)
    if sys.stderr.isatty():
        sys.stderr.write("\n")
    raw.update({"machine": machine_description(), "date": datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
                "source": source_revision(),
                "command": "faultiso " + " ".join(shlex.quote(a) for a in sys.argv[1:])})
    typer.echo(render(raw))
    if json_path:
        raw["json_path"] = json_path
        with _open_json(json_path, "w") as fh:
            json.dump(raw, fh, indent=1, allow_nan=False)
            fh.write("\n")


@bench_app.command("page")
@guarded()
def bench_page(
    accuracy_json: str = typer.Argument(..., help="A --json result of 'faultiso bench accuracy' ('-' for none)."),
    speed_json: str = typer.Argument(..., help="A --json result of 'faultiso bench speed' ('-' for none)."),
    audit_json: str = typer.Argument(None, help="A --json result of 'faultiso bench audit' (optional)."),
    output: str = typer.Option("docs/benchmarks.md", "-o", "--output", help="The Markdown page to write."),
    calibration: str = typer.Option("global", "--calibration", help="'global' or per 'condition'."),
    cli_json: str = typer.Option(None, "--cli", help="A --json result of 'faultiso bench cli' (optional)."),
    limits_json: str = typer.Option(None, "--limits", help="A --json result of 'faultiso bench limits' (optional)."),
    more_accuracy: list[str] = typer.Option(
        [], "--accuracy", help="A further --json result of 'faultiso bench accuracy' (another dataset or "
        "profile), its own section; repeat for more."),
    realistic_json: str = typer.Option(None, "--realistic",
                                       help="A --json result of 'faultiso bench accuracy --dataset "
                                            "datasets/benchmark/realistic' (optional)."),
    design_json: str = typer.Option(None, "--design", help="A --json result of 'faultiso bench design' (optional)."),
    worst_json: str = typer.Option(None, "--worst", help="A --json result of 'faultiso bench worst' (optional)."),
):
    """Generate docs/benchmarks.md from saved benchmark results."""
    import json

    from faultiso.bench.page import render_page

    def load(path):
        if path == "-":
            return None
        if not os.path.isfile(path):
            raise typer.BadParameter(f"{path}: no such results file; give the --json output of the benchmark, "
                                     "or '-' for none")
        try:
            with _open_json(path, "r") as fh:
                return json.load(fh)
        except (OSError, ValueError, EOFError) as exc:
            raise typer.BadParameter(f"{path}: not a readable JSON result ({exc}); regenerate it with the "
                                     "benchmark's --json option") from None

    text = render_page(load(accuracy_json), load(speed_json), calibration,
                       audit_raw=load(audit_json) if audit_json else None,
                       cli_raw=load(cli_json) if cli_json else None,
                       limits_raw=load(limits_json) if limits_json else None,
                       extra_accuracy=[load(p) for p in more_accuracy],
                       realistic_raw=load(realistic_json) if realistic_json else None,
                       design_raw=load(design_json) if design_json else None,
                       worst_raw=load(worst_json) if worst_json else None)
    with open(output, "w") as fh:
        fh.write(text)
    typer.echo(f"wrote {output} ({len(text.splitlines())} lines)")


@bench_app.command("audit")
@guarded()
def bench_audit(
    input_dir: str = typer.Option("bench-audit-input", "--input", help="Folder of the benchmark input; made "
                                  "(perturbed datasets/benchmark records) when it holds none."),
    count: int = typer.Option(10_000, "--count", min=1, help="Records to make when the input is made."),
    seed: int = typer.Option(20260314, "--seed", help="Seed of the perturbations."),
    engine: str = typer.Option("local", "--engine", help="local, dask or serial."),
    workers: list[int] = typer.Option([2], "--workers", min=1, help="Worker counts to measure (repeatable)."),
    files: int = typer.Option(None, "--files", min=1, help="Audit only the first N input files (500 records each)."),
    out: str = typer.Option("bench-audit-out", "--out", help="Audit directory (overwritten)."),
    make_only: bool = typer.Option(False, "--make-only", help="Make the input and stop."),
    null_diagnosis: bool = typer.Option(False, "--null-diagnosis", help="Measure the audit machinery alone: "
                                        "each worker re-labels its first diagnosis for every later record."),
    json_out: str = typer.Option(None, "--json", help="Also write the rows, machine, date and command to this "
                                 "file (for 'faultiso bench page')."),
    fleet: str = typer.Option("datasets/fleet", "--fleet", help="The fleet whose audit's fixed cost is measured "
                              "against one diagnosis (issue 13 §3); '' to skip."),
    fleet_rounds: int = typer.Option(3, "--fleet-rounds", min=1, help="Rounds of diagnose, audit and resume."),
):
    """Fleet-audit throughput, scaling and peak memory (docs/fleet.md, "Benchmark"), and the audit's fixed
    cost as ratios to one CLI diagnosis."""
    import json
    from pathlib import Path

    from faultiso.fleet import bench

    if json_out and not Path(json_out).resolve().parent.is_dir():
        # Checked before the audits run, so that a long measurement is not lost at the end.
        raise typer.BadParameter(f"the directory of --json {json_out} does not exist; create it first",
                                 param_hint="--json")
    if not make_only:
        # The memory sampler's extra 'bench', checked before a long input is made (exit 2 without it).
        import psutil  # noqa: F401

    demo = None
    if fleet and not make_only:
        # Checked before a long input is made: the fixed-cost ratios need the shipped fleet and demo record.
        demo = os.path.join(os.path.dirname(os.path.normpath(fleet)), "totem3000", "demo.csv")
        if not os.path.isdir(fleet) or not os.path.isfile(demo):
            raise typer.BadParameter(f"{fleet!r} is not the shipped fleet beside totem3000/demo.csv (run from a "
                                     "faultiso checkout), or give --fleet '' to skip the fixed-cost ratios",
                                     param_hint="--fleet")
    if not list(Path(input_dir).glob("bench_audit_*.csv.gz")):
        info = bench.make_input(input_dir, count, seed=seed)
        typer.echo(f"made {info['records']} records in {info['files']} files from {info['origin']} "
                   f"({info['mean_samples']:.0f} samples on average) in {info['elapsed_s']:.0f} s", err=True)
    if make_only:
        return
    typer.echo(json.dumps({"machine": bench.machine()}))
    ratios = None
    if demo is not None:
        ratios = bench.fleet_ratios(fleet, demo, repeat=fleet_rounds)
        typer.echo(bench.render_fleet_ratios(ratios))
    rows = []
    for n in workers:
        r = bench.run(input_dir, out, engine=engine, workers=n, files=files, null_diagnosis=null_diagnosis)
        rows.append(r)
        typer.echo(json.dumps(r))
    typer.echo("| engine | workers | diagnosis | records | diagnosed/s | end-to-end/s | wall [s] | peak RSS [MiB] "
               "| load |")
    typer.echo("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        typer.echo(bench.markdown_row(r))
    if json_out:
        import shlex
        import sys
        from datetime import UTC, datetime

        from faultiso.bench import machine_description, source_revision

        raw = {"schema": "faultiso.bench.audit/1", "machine": machine_description(),
               "date": datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"), "source": source_revision(),
               "command": "faultiso " + " ".join(shlex.quote(a) for a in sys.argv[1:]),
               "input": str(input_dir), "rows": rows, "fleet_ratios": ratios}
        with _open_json(json_out, "w") as fh:
            json.dump(raw, fh, indent=1)
            fh.write("\n")


@bench_app.command("design")
@guarded()
def bench_design(
    profile: str = typer.Option("totem3000", "--profile", help="Profile simulated, designed for and diagnosed with."),
    lat_deg: float = typer.Option(52.0, "--lat-deg", min=-85.0, max=85.0, help="Station latitude [deg]."),
    table: str = typer.Option("two-axis", "--table", help="turn, two-axis or a table TOML file."),
    healthy: int = typer.Option(100, "--healthy", min=1, help="Healthy units per protocol (issue 17: ≥ 100)."),
    faulty: int = typer.Option(100, "--faulty", min=0, help="Single-fault units per protocol (issue 17: ≥ 100)."),
    noise_mps: float = typer.Option(0.005, "--noise-mps", min=0.0, help="White output noise σ of vn, ve [m/s]."),
    first_seed: int = typer.Option(1, "--first-seed", help="Seed of the first unit."),
    protocols: str = typer.Option("designed,seed", "--protocols", help="Comma-separated: designed, seed."),
    json_path: str = typer.Option("", "--json", help="Also write the raw result to this file (for 'faultiso bench "
                                  "page --design')."),
):
    """A designed protocol's predictions against python-ins diagnoses, beside the seed's 4-heading protocol
    (issue 17 §2): interval widths, INCONCLUSIVE rate, isolation, false alarms."""
    import json
    import shlex
    import sys
    import time
    from datetime import UTC, datetime
    from pathlib import Path

    from faultiso.bench import machine_description, source_revision
    from faultiso.bench.design import render, run
    from faultiso.design import design

    chosen = tuple(p.strip() for p in protocols.split(",") if p.strip())
    if not chosen or any(p not in ("designed", "seed") for p in chosen):
        raise typer.BadParameter(f"expected some of designed, seed; got {protocols!r}", param_hint="--protocols")
    if json_path and not Path(json_path).resolve().parent.is_dir():
        raise typer.BadParameter(f"the directory of --json {json_path} does not exist; create it first",
                                 param_hint="--json")
    import pyins  # noqa: F401 - the extra 'sim': exit 2 naming it, before any work

    load_before = list(os.getloadavg())
    t0 = time.perf_counter()
    d = design(profile, table, lat_deg, noise_mps=noise_mps, explain=False)
    design_s = time.perf_counter() - t0

    def progress(name, done, total):
        if sys.stderr.isatty() and (done % 10 == 0 or done == total):
            sys.stderr.write(f"{name}: {done}/{total} units\n")

    result = run(d, profile=profile, healthy=healthy, faulty=faulty, noise_mps=noise_mps, first_seed=first_seed,
                 protocols=chosen, progress=progress)
    raw = result.to_dict()
    raw.update({"machine": machine_description(), "source": source_revision(),
                "date": datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"), "load_before": load_before,
                "load_after": list(os.getloadavg()), "design_s": design_s,
                "command": "faultiso " + " ".join(shlex.quote(a) for a in sys.argv[1:])})
    if json_path:
        with _open_json(json_path, "w") as fh:
            json.dump(raw, fh, indent=1, allow_nan=False)
            fh.write("\n")
    typer.echo(result.summary())
    typer.echo("")
    typer.echo(render(raw))


def _checkout_and_json_dir(json_path: str) -> None:
    """Usage errors a long measurement must meet before it starts: run from a checkout (the
    shipped demo record), and a --json whose directory exists."""
    from pathlib import Path

    from faultiso.bench.limits import _datasets

    try:
        _datasets()
    except FileNotFoundError as exc:
        raise typer.BadParameter(str(exc), param_hint="the working directory") from None
    if json_path and not Path(json_path).resolve().parent.is_dir():
        raise typer.BadParameter(f"the directory of --json {json_path} does not exist; create it first",
                                 param_hint="--json")


def _chosen(spec: str, known, what: str, hint: str) -> list[str] | None:
    """The comma-separated names of ``spec`` (None for empty: all), each one of ``known``."""
    chosen = [c.strip() for c in spec.split(",") if c.strip()] or None
    unknown = [c for c in chosen or () if c not in known]
    if unknown:
        raise typer.BadParameter(f"unknown {what}(s) {', '.join(unknown)}; choose among {', '.join(known)}",
                                 param_hint=hint)
    return chosen


def _progress(what) -> None:
    """The progress line of a long measurement, on a terminal only."""
    import sys

    if sys.stderr.isatty():
        sys.stderr.write(f"measuring {what}\n")


def _save_raw(raw: dict, json_path: str) -> None:
    """The raw result with the command that made it, written to --json (if given)."""
    import json
    import shlex
    import sys

    raw["command"] = "faultiso " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    if json_path:
        raw["json_path"] = json_path
        with _open_json(json_path, "w") as fh:
            json.dump(raw, fh, indent=1, allow_nan=False)
            fh.write("\n")


@bench_app.command("limits")
@guarded()
def bench_limits(
    workdir: str = typer.Option("bench-limits-input", "--workdir", help="Folder for the generated inputs (made "
                                "once, ~250 MB, reused)."),
    cases: str = typer.Option("", "--cases", help="Comma-separated cases to run (default: all; see "
                              "faultiso.bench.limits.CASES)."),
    json_path: str = typer.Option("", "--json", help="Also write the raw result to this file (for 'faultiso bench "
                                  "page --limits')."),
):
    """What the records layer's limits cost: gzip bombs, stray quotes, a 1 M-sample Parquet record, epoch times
    (docs/records.md, "Limits"); each case in a fresh interpreter for its own peak memory."""
    from faultiso.bench.limits import CASES, render, run_limits

    _checkout_and_json_dir(json_path)
    chosen = _chosen(cases, CASES, "case", "--cases")
    raw = run_limits(workdir, chosen, _progress)
    _save_raw(raw, json_path)
    typer.echo(render(raw, markdown=True))


@bench_app.command("worst")
@guarded()
def bench_worst(
    shapes: str = typer.Option("", "--shapes", help="Comma-separated shapes to time (default: all; see "
                               "faultiso.bench.worst.SHAPES)."),
    repeat: int = typer.Option(5, "--repeat", min=1, help="Records (seeds) of each shape."),
    profile: str = typer.Option("totem3000", "--profile", help="The profile diagnosed with."),
    no_fresh: bool = typer.Option(False, "--no-fresh", help="Skip the whole-process 'faultiso diagnose' timing."),
    json_path: str = typer.Option("", "--json", help="Also write the raw result to this file (for 'faultiso bench "
                                  "page --worst')."),
):
    """The costliest record shapes (1-s step at 75° N, jittered time bases with turns, 50,000 samples), timed
    against issue 14 §4: ≤ 1 s for ≤ 5,000 rows, ≤ 5 s for ≤ 50,000."""
    from faultiso.bench.worst import SHAPES, render, run_worst

    _checkout_and_json_dir(json_path)
    chosen = _chosen(shapes, SHAPES, "shape", "--shapes") or list(SHAPES)
    raw = run_worst(tuple(chosen), repeat=repeat, profile=profile, fresh_process=not no_fresh, progress=_progress)
    _save_raw(raw, json_path)
    typer.echo(render(raw))


def _open_json(path: str, mode: str):
    """Open a results file, gzip-compressed when its name ends in .gz (results are committed with the docs)."""
    if path.endswith(".gz"):
        import gzip

        return gzip.open(path, mode + "t", encoding="utf-8")
    return open(path, mode, encoding="utf-8")


def register(app: typer.Typer) -> None:
    app.add_typer(bench_app, name="bench")
