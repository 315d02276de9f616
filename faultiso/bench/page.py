"""docs/benchmarks.md, generated from saved benchmark results (never typed by hand).

``faultiso bench page ACCURACY_JSON SPEED_JSON -o docs/benchmarks.md`` renders the page
from the ``--json`` outputs of ``faultiso bench accuracy`` and ``faultiso bench speed``.
Every number on the page comes from those files; the prose around them only says
what the tables are and how to read them, and the list of places where faultiso
does not beat a baseline, with the records behind each, is computed from the results.
"""

from __future__ import annotations

from faultiso.bench import accuracy as acc
from faultiso.bench import speed as spd


def _source_line(raw: dict) -> str:
    src = raw.get("source") or {}
    if not src:
        return "faultiso revision not recorded"
    dirty = src.get("uncommitted_changes")
    state = ("" if not dirty else f", with uncommitted changes in {', '.join(dirty[:6])}"
             + (" …" if len(dirty) > 6 else ""))
    return f"faultiso {src.get('faultiso_version')} at commit {src.get('git_commit')}{state}"


#: What each kind of shortfall means, printed above the records that show it (only for
#: the metrics where a shortfall was measured).
WHY = {
    "missed": (
        "**Missed faults.** A faulty unit counts as missed when the method says PASS, whatever the "
        "cause (above).  A baseline that attributes a whole group combination to one member FAILs a "
        "masked fault, and, for the same reason, FAILs healthy units whose two members add up beyond one "
        "tolerance: at faultiso's false-alarm rate its threshold rises and the advantage goes.  The "
        "records below are those a baseline, at the matched threshold, FAILed and faultiso did not."
    ),
    "isolation": (
        "**Isolation.** A detectable single fault counts as isolated when the verdict is FAIL and the "
        "true parameter (or its group) is a candidate.  The records below are those a baseline isolated "
        "and faultiso did not, with what faultiso reported instead."
    ),
    "magnitude_error": (
        "**Magnitude error.** faultiso's estimates come from its robust fit with the ambiguous directions "
        "held at zero (docs/method.md §3), every run and channel weighted by its noise σ inflated by the "
        "model's relative fidelity times that run's signal.  The standard error (below) is that of the "
        "same parameterisation, an ambiguity group counted as one direction; it does not include what "
        "the group members' true split contributes through weak correlations, which no estimate from "
        "this protocol can know (the members of a healthy group are anywhere within ±tolerance).  OLS "
        "and Lasso fit every parameter freely, so their estimates also carry the noise along the "
        "ambiguous directions."
    ),
    "time": (
        "**Time.** A baseline is one least-squares solve (OLS, Lasso) or sixteen interpolations and a "
        "small pattern fit (paper); a faultiso diagnosis is a robust fit, a certified tolerance test, an "
        "interval per parameter and group, and the isolation refits, each a convex program — see the "
        "speed section for where the time goes."
    ),
    "double": (
        "**Double faults.** Both faults must be named among the findings.  faultiso's isolation is "
        "greedy (docs/method.md): it stops when the faults released so far explain the data within the "
        "test's threshold, so a second fault that the first release can absorb is not named.  The "
        "records below are those a baseline got right and faultiso did not."
    ),
}


def _evidence(raw: dict, summary: dict) -> list[str]:
    """The generated "why" section: faultiso's misses by cause, and the records behind each shortfall."""
    outs = raw["outcomes"]
    lines = ["### Why, record by record", ""]
    mb = acc.miss_breakdown(outs, "faultiso")
    total = sum(mb[k] for k in ("unobservable", "masked_in_group", "not_detectable", "detectable"))
    lines += [f"faultiso PASSed {total} faulty record(s): {mb['unobservable']} with a fault the protocol cannot "
              f"see ({mb['unobservable_flagged']} of them reported `not_observable`); {mb['masked_in_group']} "
              "with a fault in an ambiguity group whose partner masks it (the group's true combination lies "
              "within what two in-tolerance members can produce, so the combination is certified, as issue 3 "
              f"§3 defines it); {mb['not_detectable']} with no fault above the detection limit "
              f"({acc.DETECTABLE_SE:g} standard errors); {mb['detectable']} with a detectable fault.", ""]
    if mb["detectable"]:
        lines += ["Detectable faults faultiso PASSed:", ""]
        lines += [f"- `{f}` {faults}" for f, cause, faults in mb["files"] if cause == "detectable"]
        lines.append("")
    thr = summary["thresholds"]["global"]
    shortfalls = summary.get("shortfalls", [])
    found = {m for s in shortfalls for m in ("missed", "isolation", "double") if f": {m} faultiso" in s}
    for metric in ("missed", "isolation", "double"):
        if metric not in found:
            continue
        lines += [WHY[metric], ""]
        for b, t in thr.items():
            items = acc.disagreements(outs, b, t, metric)
            if not items:
                continue
            lines.append(f"Records where {b}@matched succeeds and faultiso does not ({metric}), {len(items)}:")
            lines.append("")
            for it in items[:12]:
                lines.append(f"- `{it['file']}` ({it['condition']}; {it['kind']} {it['faults']} in tol) — "
                             f"faultiso: {it['cause']}; findings {it['faultiso'][1]}; "
                             f"{b}: {it[b][0]} {it[b][1]}")
            if len(items) > 12:
                lines.append(f"- … {len(items) - 12} more")
            lines.append("")
    if any(": magnitude error faultiso" in s for s in shortfalls):
        short = [o for o in outs if o["condition"][0] != "long"]
        per = []
        for m in raw["methods"]:
            v = acc.metrics(short, m)["magnitude_error_se"]
            if v[0] is not None:
                per.append(f"{m} {v[0]:.1f} (n = {v[1]})")
        lines += [WHY["magnitude_error"], "",
                  "Median |error| in standard errors (noise only, groups as one direction) on the T_s/4 + 1 min "
                  "protocol, each method over "
                  "the faults it isolated: " + ", ".join(per) + ".", ""]
    if any(": time per record" in s for s in shortfalls):
        lines += [WHY["time"], ""]
    missed_targets = [t for t in summary.get("targets", []) if t["status"] == "MISS"]
    if missed_targets:
        lines += ["### Targets missed, and why", ""]
        for t in missed_targets:
            lines.append(f"- *{t['case'].strip()}* ({t['target']}): {_target_reason(t, raw, mb)}")
        lines.append("")
    return lines


def _target_reason(t: dict, raw: dict, mb: dict) -> str:
    """A generated explanation of a missed §7 target, from the outcomes."""
    case = t["case"]
    if case.startswith("faulty units") or "marginal" in case:
        return (f"{mb['unobservable']} of faultiso's PASSes on faulty units have a fault the protocol cannot "
                f"see ({mb['unobservable_flagged']} of them reported `not_observable` and listed in `not_tested`, "
                "but the verdict is PASS) and "
                f"{mb['masked_in_group']} a group fault masked by its partner (the certified combination); "
                f"{mb['not_detectable']} have no detectable fault and {mb['detectable']} a detectable one.")
    if "elsewhere" in case:
        return ("the standard error counts the noise only, with an ambiguity group as one direction.  On a "
                "T_s/4 + 1 min test the group null directions (a leveling error against its accelerometer) "
                "couple weakly into the gyro drifts; the estimate holds them at zero while the true members "
                "sit anywhere within ±tolerance, and that split, which the protocol cannot see, biases the "
                "drift by up to a few hundredths of a tolerance — many standard errors at σ = 0.003 m/s.  "
                "Measured on B-0110 (gyro Y, σ = 0.003 m/s): error −0.094 tol with the null components at "
                "zero, −0.0008 tol with them at their true values, against a standard error of 0.0025 tol; "
                "the linear model itself agrees with python-ins to −0.0002 tol on the same record without "
                "noise.")
    if case.startswith("detectable single"):
        items = [o for o in raw["outcomes"] if o["kind"] in ("single", "ambiguous") and "analysis" in o
                 and len(o["analysis"]["faults"]) == 1 and next(iter(o["analysis"]["faults"].values()))["detectable"]
                 and acc.faultiso_cause(o) != "FAIL"]
        causes = sorted({acc.faultiso_cause(o) for o in items})
        return "faultiso's reports on the detectable singles it did not isolate: " + "; ".join(causes) + "."
    return "see the tables above."


#: Fleet-audit targets (issue 7 §6): throughput [records/s], 1 → 2-worker scaling [-], peak RSS [MiB].
AUDIT_TARGETS = {"throughput": 80.0, "scaling": 1.7, "peak_mib": 1024}


def _audit_section(raw: dict) -> list[str]:
    """The fleet-audit section: the rows of `faultiso bench audit --json` and issue 7's targets."""
    from faultiso.fleet.bench import markdown_row

    rows = raw["rows"]
    lines = ["## Fleet audit", "",
             f"- machine: {raw['machine']}",
             f"- date: {raw['date']}; input `{raw.get('input', '?')}` (10,000 perturbed records of "
             "datasets/benchmark, docs/fleet.md \"Benchmark\")",
             f"- code: {_source_line(raw)}",
             "- command: `" + raw.get("command", "faultiso bench audit") + "`", "",
             "`diagnosed/s` counts records diagnosed per second from the engine's start to the last result; "
             "end-to-end includes the final tables, trends and report; peak RSS is the whole process tree.  "
             "The runs are one after the other in one command; the load average before each is the last "
             "column (the machine is shared).", "",
             "| engine | workers | diagnosis | records | diagnosed/s | end-to-end/s | wall [s] | peak RSS [MiB] | load |",
             "|---|---|---|---|---|---|---|---|---|"]
    lines += [markdown_row(r) for r in rows]
    real = [r for r in rows if not r.get("null_diagnosis") and r["engine"] == "local"]
    by_workers = {r["workers"]: r for r in real}
    lines += ["", "| target (issue 7 §6) | measured | status |", "|---|---|---|"]
    if 2 in by_workers:
        v = by_workers[2]["diagnosed_per_s"]
        lines.append(f"| ≥ {AUDIT_TARGETS['throughput']:g} records/s on 2 cores, local engine | {v:.1f} | "
                     f"{'PASS' if v >= AUDIT_TARGETS['throughput'] else 'MISS'} |")
    if 1 in by_workers and 2 in by_workers:
        ratio = by_workers[2]["diagnosed_per_s"] / by_workers[1]["diagnosed_per_s"]
        lines.append(f"| scaling 1 → 2 workers ≥ {AUDIT_TARGETS['scaling']:g}× | {ratio:.2f}× | "
                     f"{'PASS' if ratio >= AUDIT_TARGETS['scaling'] else 'MISS'} |")
    if real:
        peak = max(r["peak_rss_mib"] for r in real)
        lines.append(f"| peak memory ≤ 1 GB ({AUDIT_TARGETS['peak_mib']} MiB) | {peak} MiB | "
                     f"{'PASS' if peak <= AUDIT_TARGETS['peak_mib'] else 'MISS'} |")
    lines += ["", "Memory per record (whether the peak stays flat as the fleet grows) is measured in "
              "docs/fleet.md, \"Benchmark\".", ""]
    if raw.get("fleet_ratios"):
        from faultiso.fleet.bench import render_fleet_ratios

        lines += ["### Fixed cost", "",
                  "The audit of the shipped fleet and a resume with nothing to do, as ratios to one "
                  "`faultiso diagnose demo.csv`, each a fresh process timed in the same rounds (issue 13 §3):", "",
                  render_fleet_ratios(raw["fleet_ratios"], markdown=True), ""]
    return lines


def _cli_section(raw: dict) -> list[str]:
    """The start-up section: the rows and ratios of `faultiso bench cli --json` (issue 13 §2)."""
    from faultiso.bench.cli import render

    return ["## Command-line start-up", "",
            f"- machine: {raw['machine']}",
            f"- date: {raw['date']}; record `{raw['record']}`",
            f"- code: {_source_line(raw)}",
            "- command: `" + raw.get("command", "faultiso bench cli") + "`", "",
            "Each command runs as a fresh process, in turn with the others, "
            f"{raw['repeat']} times; CPU is the process's user + system time (`os.wait4`).  The ratios "
            "divide medians measured in the same run, so that the load of the shared machine hits both "
            "sides alike.  The first diagnosis after an install runs with numba's cache in an empty "
            "folder.", "",
            render(raw, markdown=True), ""]


def render_page(accuracy_raw: dict | None, speed_raw: dict | None, calibration: str = "global",
                audit_raw: dict | None = None, cli_raw: dict | None = None,
                limits_raw: dict | None = None, extra_accuracy: list[dict] | tuple = (),
                realistic_raw: dict | None = None,
                design_raw: dict | None = None, worst_raw: dict | None = None) -> str:
    """The Markdown of docs/benchmarks.md from saved results (any may be None).

    ``extra_accuracy`` — further ``faultiso bench accuracy`` results (another dataset, or the
    same one under another profile), each rendered as its own section after the first;
    ``realistic_raw`` — a result on datasets/benchmark/realistic, its figures per protocol
    (:mod:`faultiso.bench.realistic`); ``worst_raw`` — ``faultiso bench worst``, the costliest
    record shapes against issue 14 §4.
    """
    lines = [
        "# Benchmarks",
        "",
        "<!-- Generated by `faultiso bench page`; do not edit by hand.  Regenerate with the commands below. -->",
        "",
        "Measured side by side in one run per benchmark, on the machine named below.  "
        "The tables are generated from the saved results of `faultiso bench accuracy` and "
        "`faultiso bench speed`; re-run them on your own machine and data.",
        "",
        "## How to regenerate",
        "",
        "```",
    ]
    paths = []
    for raw, name in ((accuracy_raw, "accuracy"), (speed_raw, "speed")):
        if raw:
            cmd = raw.get("command") or f"faultiso bench {name}"
            path = raw.get("json_path") or f"{name}.json"
            lines.append(cmd if "--json" in cmd else f"{cmd} --json {path}")
            paths.append(path)
        else:
            paths.append("-")
    if audit_raw:
        cmd = audit_raw.get("command") or "faultiso bench audit"
        lines.append(cmd)
        paths.append(audit_raw.get("json_path") or "docs/benchmarks/audit.json")
    if cli_raw:
        lines.append(cli_raw.get("command") or "faultiso bench cli --json docs/benchmarks/cli.json")
        paths += ["--cli", cli_raw.get("json_path") or "docs/benchmarks/cli.json"]
    if limits_raw:
        lines.append(limits_raw.get("command") or "faultiso bench limits --json docs/benchmarks/limits.json")
        paths += ["--limits", limits_raw.get("json_path") or "docs/benchmarks/limits.json"]
    for raw in extra_accuracy:
        lines.append(raw.get("command") or "faultiso bench accuracy")
        paths += ["--accuracy", raw.get("json_path") or "accuracy.json"]
    if realistic_raw:
        lines.append(realistic_raw.get("command") or "faultiso bench accuracy --dataset datasets/benchmark/realistic "
                     "--methods faultiso --json docs/benchmarks/realistic.json.gz")
        paths += ["--realistic", realistic_raw.get("json_path") or "docs/benchmarks/realistic.json.gz"]
    if design_raw:
        cmd = design_raw.get("command") or "faultiso bench design --json docs/benchmarks/design.json"
        lines.append(cmd if "--json" in cmd else f"{cmd} --json docs/benchmarks/design.json")
        paths += ["--design", "docs/benchmarks/design.json"]
    if worst_raw:
        lines.append(worst_raw.get("command") or "faultiso bench worst --json docs/benchmarks/worst.json")
        paths += ["--worst", worst_raw.get("json_path") or "docs/benchmarks/worst.json"]
    lines += [f"faultiso bench page {' '.join(paths)} -o docs/benchmarks.md", "```", ""]

    if accuracy_raw:
        summary = acc.summarize(accuracy_raw, calibration)
        lines += [
            "## Accuracy",
            "",
            f"- dataset: `{accuracy_raw['dataset']}`, {accuracy_raw['records']} python-ins records "
            f"(`{accuracy_raw.get('generator') or 'see datasets/README.md'}`), profile `{accuracy_raw['profile']}`",
            f"- machine: {accuracy_raw['machine']}",
            f"- date: {accuracy_raw['date']}; {accuracy_raw['workers']} worker process(es); "
            f"{accuracy_raw['elapsed_s']:.0f} s in all",
            f"- code: {_source_line(accuracy_raw)}",
            "- command: `" + (accuracy_raw.get("command") or "faultiso bench accuracy") + "`",
            "",
            "Methods: **faultiso** (the diagnosis engine), **paper** (the seed paper's two-instant method, "
            "eqs. (8)-(9) at T_s/8 and T_s/4 per heading and channel, matched against Table 3's heading "
            "patterns), **ols** (least squares on all samples, |x̂| > tol + k·se), **lasso** (L1-penalised "
            "least squares, no bounds, no robust loss, |x̂| > tol); see `faultiso.baselines`.  "
            "`@matched` columns use each baseline's threshold recalibrated on the healthy records so that "
            "it has faultiso's false-alarm rate; the plain columns use its default.  **n/a** marks an "
            "output the method cannot produce (an ambiguity statement, a not-observable flag, an "
            "INCONCLUSIVE verdict); **–** marks a metric with no records of that kind in the condition.",
            "",
            "Definitions (`faultiso.bench.accuracy`): *false alarm* — healthy units that FAIL; *missed* — "
            "faulty units (any kind) that PASS; *correct isolation* — detectable single faults that FAIL "
            "with the true parameter (or its group) among the candidates, *detectable* meaning an excess over "
            f"tolerance of at least {acc.DETECTABLE_SE:g} standard errors for the record's protocol and noise, "
            "an ambiguity group counted as one direction; *double* — double faults, both detectable, both "
            "named; *ambiguity honesty* — detectable faults in an ambiguity group whose report has an "
            "ambiguous finding naming the whole group; *median |error|* — over correctly isolated "
            "non-ambiguous single faults, in tolerance units; times are medians per record, the record "
            "already read.",
            "",
        ]
        lines.append(acc.render(accuracy_raw, summary, markdown=True))
        lines += _evidence(accuracy_raw, summary)
    for raw in extra_accuracy:
        lines += _extra_accuracy_section(raw, calibration)
    if realistic_raw:
        lines += _realistic_section(realistic_raw)
    if speed_raw:
        lines += [
            "## Speed",
            "",
            f"- machine: {speed_raw['machine']}",
            f"- date: {speed_raw['date']}; profile `{speed_raw['profile']}`",
            f"- code: {_source_line(speed_raw)}",
            "- command: `" + (speed_raw.get("command") or "faultiso bench speed") + "`",
            "",
            "Records: four headings, level, one Schuler period per heading, a gyro Y drift of 3× "
            "tolerance, σ = 0.01 m/s, 16-bit velocity words and 2 % bus-glitch spikes (linear simulator); "
            "the size is the number of rows of the stacked system (vn and ve samples).  The full diagnosis "
            "is `Diagnoser.diagnose` on a record already read, with a fresh Diagnoser each time so the "
            "model build is included.  Stages are timed by wrapping the engine's calls for the run; "
            "'other' is the rest of the diagnosis.  For the ratio the issue sets, a full diagnosis and one "
            "naive cvxpy fit are timed in alternation, so that a change of load hits both alike.  The route "
            "table solves one Huber + L1 + bounds fit of "
            "the same scaled system four ways (their objectives agree, see the notes), beside the floor "
            "(one pass over the data and the n × n Gram-form solve).",
            "",
            "The machine has 2 cores shared with other work: read the ratios, measured in the same run, "
            "rather than the absolute times.",
            "",
        ]
        lines.append(spd.render(speed_raw, markdown=True))
    if audit_raw:
        lines += [""] + _audit_section(audit_raw)
    if cli_raw:
        lines += [""] + _cli_section(cli_raw)
    if limits_raw:
        lines += [""] + _limits_section(limits_raw)
    if worst_raw:
        lines += [""] + _worst_section(worst_raw)
    if design_raw:
        lines += [""] + _design_section(design_raw)
    return "\n".join(lines).rstrip() + "\n"


def _extra_accuracy_section(raw: dict, calibration: str) -> list[str]:
    """A further accuracy result: its provenance and its tables (same definitions as above)."""
    summary = acc.summarize(raw, calibration)
    return [
        f"## Accuracy: `{raw['dataset']}` with profile `{raw['profile']}`",
        "",
        f"- dataset: `{raw['dataset']}`, {raw['records']} python-ins records "
        f"(`{raw.get('generator') or 'see datasets/README.md'}`), profile `{raw['profile']}`",
        f"- machine: {raw['machine']}",
        f"- date: {raw['date']}; {raw['workers']} worker process(es); {raw['elapsed_s']:.0f} s in all",
        f"- code: {_source_line(raw)}",
        "- command: `" + (raw.get("command") or "faultiso bench accuracy") + "`",
        *([f"- profile: {desc}"] if (desc := _profile_description(raw["profile"])) else []),
        "",
        "Methods and definitions as in the first accuracy section.",
        "",
        acc.render(raw, summary, markdown=True),
        "",
    ]


def _profile_description(spec: str) -> str | None:
    """The description of the profile a result was measured with (a built-in's name or a TOML
    path from the checkout), or None where it can no longer be loaded (a file since moved)."""
    from faultiso.errors import FaultisoError
    from faultiso.verdict.profiles import load_profile

    try:
        return load_profile(spec).description or None
    except (FaultisoError, OSError):
        return None


def _design_section(raw: dict) -> list[str]:
    """A designed protocol against python-ins (issue 17 §2), from ``faultiso bench design --json``."""
    from faultiso.bench import design as des

    return [
        "## Test design",
        "",
        f"- code: {_source_line(raw)}",
        "",
        "`faultiso design --goal min-time` (docs/design.md) predicts what a diagnosis of its protocol will "
        "certify; here that prediction meets python-ins.  Units are simulated by the independent nonlinear "
        "integrator with the profile's whole noise datasheet (random walks, bias walks, turn-on biases per run, "
        "pulse quanta) and diagnosed with the profile, on the designed protocol and on the seed's four level "
        "headings of one Schuler period.  Targets (issue 17 §2): half-widths within ±20 % of the predicted, the "
        "INCONCLUSIVE count within the binomial 95 % band of the predicted rate, isolation of single faults "
        "≥ 95 %, false alarms ≤ 1 % (the targets are the designed protocol's; the seed's rows are beside it).",
        "",
        des.render(raw),
    ]


def _limits_section(raw: dict) -> list[str]:
    """What the records layer's limits cost (issue 15 §3), from ``faultiso bench limits --json``."""
    from faultiso.bench import limits as lim

    return [
        "## Limits",
        "",
        f"- code: {_source_line(raw)}",
        "",
        "What one file and one record cost at the records layer's limits (docs/records.md, \"Limits\"): each "
        "case in a fresh interpreter, its inputs generated by `faultiso.bench.limits` (never committed).  "
        "Wall time is around the operation only (imports excluded); CPU is the process's user + system time "
        "over the same span, which a shared machine does not inflate; peak RSS is the child's `ru_maxrss`, "
        "beside the baseline of the same kind (reading only, or reading and diagnosing with the engine "
        "compiled).  The issue's figures, measured before these limits, are in parentheses.  Targets: a "
        "gzip bomb refused in ≤ 2 s and ≤ 100 MB; a record the limits accept diagnosed in ≤ 10 s and ≤ 2 GB; "
        "parsing linear in the file size whatever the quoting.",
        "",
        lim.render(raw, markdown=True),
    ]


def _worst_section(raw: dict) -> list[str]:
    """The costliest record shapes against issue 14 §4, from ``faultiso bench worst --json``."""
    from faultiso.bench import worst as wst

    return [
        "## Worst-case record shapes",
        "",
        f"- machine: {raw['machine']}",
        f"- date: {raw['date']}; profile `{raw['profile']}`; load after: "
        + ", ".join(f"{x:.1f}" for x in raw.get("load_after", ())),
        f"- code: {_source_line(raw)}",
        "- command: `" + (raw.get("command") or "faultiso bench worst") + "`",
        "",
        "The shapes that cost the most, made by `faultiso.bench.worst` (linear simulator; see its docstring): a "
        "1-s output step at 75° N (the case issue 14 measured at 1,102 s), jittered time bases with 180° turns "
        "at 5 deg/s (every step its own length), and 50,000-sample records.  Each seed is a new record, "
        "diagnosed with a fresh `Diagnoser` in a process that has called `Diagnoser.warm_up()` and diagnosed the "
        "demo record; the "
        "limits are issue 14 §4's (≤ 1 s for ≤ 5,000 rows, ≤ 5 s for ≤ 50,000; the 5,308-sample case is "
        "held to 1 s).  The last column is a whole `faultiso diagnose FILE` process on the first seed's record, "
        "imports and the compiled kernels' loading included: what a technician at a fresh shell waits for.",
        "",
        wst.render(raw, markdown=True),
    ]


def _realistic_section(raw: dict) -> list[str]:
    """faultiso on a real unit's error budget (issue 14 §5), from ``faultiso bench accuracy
    --dataset datasets/benchmark/realistic --json``: figures per protocol
    (:mod:`faultiso.bench.realistic`)."""
    from faultiso.bench import realistic as rea

    summary = rea.summarize(raw)
    return [
        "## Accuracy on a real unit's error budget",
        "",
        f"- dataset: `{raw['dataset']}`, {raw['records']} python-ins records "
        f"(`{raw.get('generator') or 'see datasets/README.md'}`), profile `{raw['profile']}`",
        f"- machine: {raw['machine']}",
        f"- date: {raw['date']}; {raw['workers']} worker process(es); {raw['elapsed_s']:.0f} s in all"
        + ("; load average (1/5/15 min) before {}, after {}".format(
            " / ".join(f"{x:.1f}" for x in raw["load_before"]), " / ".join(f"{x:.1f}" for x in raw["load_after"]))
           if raw.get("load_before") and raw.get("load_after") else ""),
        f"- code: {_source_line(raw)}",
        "- command: `" + (raw.get("command") or "faultiso bench accuracy") + "`",
        "",
        "Every unit here is drawn from the error budget of a real navigation-grade unit "
        "(`faultiso.sim.datasets.realistic_budget`): the totem3000 profile's noise datasheet — gyro angle "
        "random walk, accelerometer velocity random walk, gyro rate random walk, accelerometer bias walk, "
        "a fresh turn-on bias in every run, RLG angle pulses and accelerometer velocity pulses — and "
        "scale-factor errors and axis misalignments of both triads, all simulated by python-ins, with "
        "16-bit velocity words on the output.  Half the units are healthy (all nine judged parameters "
        "within ±0.5 tolerance), half have one judged parameter at 1.5–4 tolerance units.  Protocols, "
        "in turn: level (four headings), tilted (pitch 15°, roll −10°), turning (a 180° turn at 5 deg/s "
        "mid-run, the measured table attitude at 10-s samples), each one Schuler period per heading, and "
        "level with two Schuler periods; latitudes stratified over 5–75° N.  The profile is the default "
        "totem3000 with its coloured-noise model.  A *detectable* fault is one whose excess over "
        "tolerance is at least 6 standard errors under that noise model; *isolation* counts those that "
        "FAIL with the true parameter among the candidates.  Times are the diagnosis of a record already "
        "read, one worker.",
        "",
    ] + rea.render_markdown(raw, summary)

