"""``faultiso bench accuracy``: isolation accuracy of faultiso and the baselines on a labelled set.

Every record of the set's truth file (``faultiso.truth/1``, datasets/README.md) is read
once and given to each method; the outcome (verdict, findings, estimates, flags, time,
and for the baselines every test statistic) is kept per record, so that the tables can
be recomputed at any threshold without refitting.

Definitions (issue 3 §7, issue 8):

* **false alarm**: healthy records that FAIL;
* **missed**: faulty records (any kind but healthy) that PASS;
* **isolation**: single-fault records (kind ``single`` or ``ambiguous``) whose fault is
  *detectable*, that FAIL with the true parameter among the candidates (a group member
  counts when its group is named);
* **detectable**: the fault's excess over tolerance, |x|/tol − 1, is at least
  :data:`DETECTABLE_SE` standard errors for the record's protocol and noise; the
  standard error comes from :func:`faultiso.model.identifiability.identifiability` at the
  record's true noise (white noise and quantization), with an ambiguity group counted
  as one direction (the member's standard error is that of the group's combination
  divided by the member's weight);
* **double**: double-fault records with both faults detectable whose findings name both;
* **ambiguity honesty**: detectable faults that belong to an ambiguity group of the
  record's protocol, whose report has a finding flagged ambiguous naming every member
  of the group — n/a for a method that makes no ambiguity statements;
* **not-observable flag**: faulty parameters the protocol cannot see that the report
  flags ``not_observable`` — n/a for a method without such flags;
* **magnitude error**: median |x̂ − x|/tol over correctly isolated faults of
  ``single`` records (non-ambiguous), where the method gives an estimate;
* **candidates/finding**: the mean number of candidates over every finding;
* **time/record**: the median wall time of the method on one record (the record
  already read).

**Matched false-alarm rate**: each baseline's threshold is recalibrated on the
healthy records so that exactly as many of them FAIL as with faultiso (globally, or
per condition with ``calibration="condition"``); isolation, doubles and misses are
then compared at that threshold.  The defaults are reported too.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

#: How many standard errors a fault's excess over tolerance must span to be detectable
#: (issue 3 §7) [-].
DETECTABLE_SE = 6.0
#: The methods the benchmark knows, in display order.
METHODS = ("faultiso", "paper", "ols", "lasso")
SCHEMA = "faultiso.bench.accuracy/1"


# ----------------------------------------------------------------------------------------
# One record
# ----------------------------------------------------------------------------------------

def condition_of(entry: dict) -> tuple[str, float, bool]:
    """(protocol length "long"/"short", noise σ [m/s], outliers present) of a truth entry."""
    extra = entry.get("extra") or {}
    length = extra.get("protocol_length")
    if length is None:
        length = "short" if "T_s/4" in entry.get("protocol_label", "") else "long"
    return str(length), float(entry.get("noise_mps", 0.0)), bool(entry.get("outlier_rate", 0.0) > 0)


def condition_label(cond) -> str:
    length, noise, outl = cond
    # "long" and "short" are the benchmark's two lengths; another set may name its own ("2 T_s").
    proto = {"long": "1 Schuler period", "short": "T_s/4 + 1 min"}.get(length, length)
    return f"{proto}, σ = {noise:g} m/s, {'2 % spikes' if outl else 'no spikes'}"


def fault_analysis(entry: dict, record, profile) -> dict:
    """Detectability of each true fault of a record, and the record's groups and unobservables.

    The standard errors come from :func:`~faultiso.model.identifiability.identifiability`
    of the record's own protocol at its true output noise (white noise and quantization),
    under the noise model the diagnosis uses: the profile's process noises, when it has a
    noise datasheet, whiten the system as in the diagnosis (issue 14: "detectable under the
    coloured noise"), and the physical bounds enter as in the diagnosis.  A
    parameter outside any group is detectable when (|x|/tol − 1) ≥ :data:`DETECTABLE_SE` · se.
    An ambiguity group counts as one direction: its identifiable combination
    g = Σ wᵢ xᵢ/tolᵢ (true values of all members), whose in-tolerance range is ±Σ|wᵢ|, so a
    member's fault is detectable when (|g| − Σ|wᵢ|) ≥ :data:`DETECTABLE_SE` · se_g.  A fault
    its group partner masks (|g| within ±Σ|wᵢ|) is then not detectable: no data can tell
    it from two in-tolerance members.

    The model is the diagnosis's own (``Profile.fit_parameters``): a profile's nuisance
    families are in it, each within its bound, and a group may hold nuisances (one judged
    parameter with the nuisances it cannot be told from is a group too).  A nuisance member
    adds its |wᵢ| to the span, since a nuisance at its bound never makes a FAIL
    (docs/method.md §10), and nothing to g: its drawn value is not mapped onto the fit's
    convention (the accelerometer misalignments of a truth with six map onto three and a
    rotation), so g is that of the judged members.  A fault that a nuisance within its bound
    can imitate is therefore not detectable, as it is not for the verdict.

    Returns a dict with ``groups`` (lists of names), ``group_weights``, ``unobservable``,
    and per fault ``value``, ``tol``, ``tol_units``, ``excess_tol``, ``se_tol`` (None when
    unobservable), ``detectable`` and, for a group member, ``group``, ``combination_tol``
    and ``span_tol``.
    """
    from faultiso.model.sensitivity import sensitivity_matrix

    channels = tuple(c for c in ("vn", "ve") if c in record.channels)
    params = profile.fit_parameters(record.protocol)
    sens = sensitivity_matrix(record.protocol, params, channels)
    q = float(entry.get("quantization_mps") or 0.0)
    sigma = math.sqrt(float(entry.get("noise_mps", 0.0)) ** 2 + q * q / 12.0) or 1e-3
    an = _identifiability_under(profile, sens, sigma)
    tol = dict(profile.tolerances)
    nuisance = {p for p in params if profile.role_of(p) == "nuisance"}
    true_tol = {p: float(v["value"]) / tol[p] for p, v in entry.get("values", {}).items() if p in tol}
    faults = {}
    for p in entry.get("faults", []):
        value = float(entry["values"][p]["value"])
        info = {"value": value, "tol": tol[p], "tol_units": value / tol[p]}
        g = an.group_of(p)
        if p in an.unobservable:
            excess, se = abs(value) / tol[p] - 1.0, math.inf
        elif g is not None:
            combo = sum(w * true_tol.get(m, 0.0) for m, w in zip(g.members, g.weights, strict=True)
                        if m not in nuisance)
            span = sum(abs(w) for w in g.weights)
            excess, se = abs(combo) - span, g.combination_se_tol
            info.update(group=g.name, combination_tol=combo, span_tol=span)
        else:
            excess, se = abs(value) / tol[p] - 1.0, an.standard_error[p] / tol[p]
        info.update(excess_tol=excess, se_tol=se if math.isfinite(se) else None,
                    detectable=bool(math.isfinite(se) and excess >= DETECTABLE_SE * se))
        faults[p] = info
    return {"groups": [list(g.members) for g in an.groups],
            "group_weights": [list(g.weights) for g in an.groups],
            "unobservable": list(an.unobservable), "faults": faults, "sigma_mps": sigma}


def _identifiability_under(profile, sens, sigma_mps: float):
    """The identifiability of ``sens`` at white output noise ``sigma_mps`` under the profile's
    noise model (its process noises whiten the runs, as in the diagnosis) and bounds."""
    import numpy as np

    from faultiso.model.identifiability import identifiability, tolerance_vector
    from faultiso.model.stochastic import whiten
    from faultiso.verdict.diagnosis import engine_settings

    # The diagnosis's scales: tolerances, and each nuisance's bound (it spans ±1).
    settings = engine_settings(profile, sens.parameters)
    tol, bounds, noise = dict(settings.tolerances), dict(settings.bounds), settings.process_noise
    if noise.is_zero:
        return identifiability(sens, tol, {c: sigma_mps for c in sens.channels}, bounds=bounds,
                               nuisances=settings.nuisances)
    scaled = sens.matrix * tolerance_vector(sens.parameters, tol)[None, :]
    w = whiten(sens, scaled, np.full(len(sens.row_run), sigma_mps**2), noise).columns
    return identifiability(sens, tol, 1.0, gram=w.T @ w, bounds=bounds, nuisances=settings.nuisances)


def _faultiso_outcome(diagnoser, record) -> dict:
    t0 = time.perf_counter()
    d = diagnoser.diagnose(record)
    elapsed = time.perf_counter() - t0
    data = d.data
    groups = {g["name"]: g["members"] for g in data["groups"]}
    findings = []
    for f in data["findings"]:
        cands = list(f["candidates"])
        for gname in f.get("groups", []):
            cands += [m for m in groups.get(gname, []) if m not in cands]
        findings.append({"candidates": cands, "ambiguous": bool(f["ambiguous"])})
    fit = data.get("fit", {})
    return {"verdict": d.verdict, "findings": findings,
            "estimates": {p: v["estimate"] for p, v in data["parameters"].items()},
            "not_observable": [p for p, v in data["parameters"].items() if v["status"] == "not_observable"],
            "elapsed_s": elapsed, "tests": None, "threshold": None,
            "solver_ok": data.get("provenance", {}).get("solver_status") == "optimal",
            "misfit": bool(fit.get("misfit")), "test_statistic": fit.get("test_statistic"),
            "test_threshold": fit.get("test_threshold"),
            "groups": [{"name": g["name"], "members": g["members"], "certified": g["certified"]}
                       for g in data["groups"]],
            "undetermined": [p for p, v in data["parameters"].items()
                             if v["status"] == "undetermined" and v["group"] is None]}


def _baseline_outcome(name: str, record, profile) -> dict:
    from faultiso.baselines import run_baseline

    res = run_baseline(name, record, profile)
    return {"verdict": res.verdict,
            "findings": [{"candidates": list(f.candidates), "ambiguous": f.ambiguous} for f in res.findings],
            "estimates": dict(res.estimates), "not_observable": None, "elapsed_s": res.elapsed_s,
            "tests": [[float(np.clip(t.statistic, -1e300, 1e300)), list(t.candidates), t.ambiguous]
                      for t in res.tests],
            "threshold": res.threshold}


def evaluate_record(entry: dict, dataset: str, methods, profile, diagnoser=None) -> dict:
    """Run every method on one record of the truth file; never raises (errors are recorded)."""
    from faultiso.records import read_record

    out = {"file": entry["file"], "kind": entry["kind"], "faults": list(entry.get("faults", [])),
           "condition": list(condition_of(entry)), "methods": {}}
    if (entry.get("extra") or {}).get("protocol") is not None:
        # The realistic set's protocol key and latitude (faultiso.bench.realistic).
        out["protocol"] = entry["extra"]["protocol"]
        out["lat_deg"] = float(entry.get("protocol", {}).get("lat_deg", math.nan))
    try:
        record = read_record(os.path.join(dataset, entry["file"]))
        out["analysis"] = fault_analysis(entry, record, profile)
    except Exception as exc:  # noqa: BLE001 - a broken record is reported, not fatal
        out["error"] = f"{type(exc).__name__}: {exc}"
        return out
    for m in methods:
        try:
            if m == "faultiso":
                out["methods"][m] = _faultiso_outcome(diagnoser, record)
            else:
                out["methods"][m] = _baseline_outcome(m, record, profile)
        except Exception as exc:  # noqa: BLE001 - a method that fails on a record is counted as such
            out["methods"][m] = {"verdict": "ERROR", "error": f"{type(exc).__name__}: {exc}", "findings": [],
                                 "estimates": {}, "not_observable": None, "elapsed_s": None,
                                 "tests": None, "threshold": None}
    return out


_WORKER: dict = {}


def _worker_init(profile_name, methods, dataset):
    from faultiso.verdict.diagnosis import Diagnoser

    d = Diagnoser(profile_name)
    _WORKER.update(diagnoser=d, profile=d.profile, methods=methods, dataset=dataset)


def _worker_run(entry):
    return evaluate_record(entry, _WORKER["dataset"], _WORKER["methods"], _WORKER["profile"], _WORKER["diagnoser"])


def run_accuracy(dataset: str = "datasets/benchmark", methods=METHODS, limit: int | None = None,
                 workers: int = 1, progress=None, profile: str | None = None) -> dict:
    """Evaluate ``methods`` on the records of ``dataset``; returns the raw outcomes (JSON-ready).

    Parameters
    ----------
    dataset : str — a folder holding ``truth.json`` (``faultiso.truth/1``)
    methods : sequence of str — among :data:`METHODS`
    limit : int or None — evaluate only the first ``limit`` records
    workers : int — processes (each with its own Diagnoser)
    progress : callable or None — called with (done, total) after each record
    profile : str or None — the profile to diagnose with (a built-in name or a TOML path);
        default the truth file's
    """
    from faultiso.bench import machine_description, source_revision

    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise ValueError(f"The 'methods' of run_accuracy must be among {', '.join(METHODS)}. Got {unknown} instead.")
    truth_path = Path(dataset) / "truth.json"
    if not truth_path.is_file():
        raise FileNotFoundError(f"{truth_path}: no truth file. Point --dataset at a folder with truth.json "
                                "(python datasets/generate.py builds datasets/benchmark).")
    truth = json.loads(truth_path.read_text())
    entries = truth["records"][: limit if limit else None]
    profile_name = profile or truth.get("profile", "totem3000")
    t0 = time.perf_counter()
    load_before = list(os.getloadavg())  # a shared machine: the times belong with the load
    outcomes = []
    if workers <= 1:
        _worker_init(profile_name, tuple(methods), str(dataset))
        for i, e in enumerate(entries):
            outcomes.append(_worker_run(e))
            if progress:
                progress(i + 1, len(entries))
    else:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=workers, initializer=_worker_init,
                                 initargs=(profile_name, tuple(methods), str(dataset))) as pool:
            for i, o in enumerate(pool.map(_worker_run, entries, chunksize=2)):
                outcomes.append(o)
                if progress:
                    progress(i + 1, len(entries))
    return {"schema": SCHEMA, "dataset": str(dataset), "profile": profile_name, "methods": list(methods),
            "records": len(entries), "workers": workers, "elapsed_s": time.perf_counter() - t0,
            "load_before": load_before, "load_after": list(os.getloadavg()),
            "machine": machine_description(), "date": time.strftime("%Y-%m-%d %H:%M %Z"),
            "source": source_revision(),
            "generator": truth.get("generator", {}).get("command"), "outcomes": outcomes}


# ----------------------------------------------------------------------------------------
# Deciding and scoring
# ----------------------------------------------------------------------------------------

def decide(outcome: dict, threshold: float | None) -> dict:
    """A method's outcome, re-decided at ``threshold`` (baselines only; None keeps it)."""
    if threshold is None or outcome.get("tests") is None:
        return outcome
    fired = sorted((t for t in outcome["tests"] if t[0] > threshold), key=lambda t: -t[0])
    return {**outcome, "verdict": "FAIL" if fired else "PASS", "threshold": threshold,
            "findings": [{"candidates": list(t[1]), "ambiguous": t[2]} for t in fired]}


def score(outcome: dict) -> float:
    """The largest test statistic of a baseline's outcome (FAIL exactly when above the threshold)."""
    return max((t[0] for t in outcome.get("tests") or ()), default=-math.inf)


def matched_threshold(scores: list[float], fails: int) -> float:
    """The threshold at which exactly ``fails`` of ``scores`` exceed it (ties aside)."""
    s = sorted(scores, reverse=True)
    if fails >= len(s):
        return -math.inf
    # Exceeding means strictly greater: the (fails + 1)-th largest score itself passes.
    return float(s[fails])


def _rate(num: int, den: int):
    return None if den == 0 else num / den


def metrics(outcomes: list[dict], method: str, threshold: float | None = None) -> dict:
    """The benchmark's metrics of one method over ``outcomes`` (see the module docstring).

    A value is None where it does not apply (no records of that kind) and "n/a" where
    the method cannot produce the output.  Each rate comes with its counts.
    """
    ok = [o for o in outcomes if method in o.get("methods", {}) and "analysis" in o]
    res = {m: decide(o["methods"][method], threshold) for m, o in enumerate(ok)}
    n_err = sum(1 for r in res.values() if r["verdict"] == "ERROR")
    states_ambiguity = any(f.get("ambiguous") is not None for r in res.values() for f in r["findings"]) or \
        any(t[2] is not None for r in res.values() for t in (r.get("tests") or ()))
    if method == "faultiso":
        states_ambiguity = True
    flags_unobservable = any(r.get("not_observable") is not None for r in res.values())

    def named(r) -> set:
        return {c for f in r["findings"] for c in f["candidates"]}

    healthy = [i for i, o in enumerate(ok) if o["kind"] == "healthy"]
    faulty = [i for i, o in enumerate(ok) if o["kind"] != "healthy"]
    fa = sum(res[i]["verdict"] == "FAIL" for i in healthy)
    hp = sum(res[i]["verdict"] == "PASS" for i in healthy)
    miss = sum(res[i]["verdict"] == "PASS" for i in faulty)
    inconclusive = sum(res[i]["verdict"] == "INCONCLUSIVE" for i in range(len(ok)))

    iso_n = iso_ok = dbl_n = dbl_ok = amb_n = amb_ok = uno_n = uno_ok = 0
    mag_err = []
    for i, o in enumerate(ok):
        r = res[i]
        an = o["analysis"]
        faults = an["faults"]
        cands = named(r)
        if o["kind"] in ("single", "ambiguous") and len(faults) == 1:
            (p, fa_info), = faults.items()
            if fa_info["detectable"]:
                iso_n += 1
                hit = r["verdict"] == "FAIL" and p in cands
                iso_ok += hit
                if hit and o["kind"] == "single":
                    est = r["estimates"].get(p)
                    if est is not None:
                        err_tol = abs(est - fa_info["value"]) / fa_info["tol"]
                        mag_err.append((err_tol, err_tol / fa_info["se_tol"] if fa_info["se_tol"] else math.inf))
        if o["kind"] == "double" and len(faults) == 2 and all(f["detectable"] for f in faults.values()):
            dbl_n += 1
            dbl_ok += r["verdict"] == "FAIL" and all(p in cands for p in faults)
        for p, f in faults.items():
            grp = next((g for g in an["groups"] if p in g), None)
            if grp is not None and f["detectable"]:
                amb_n += 1
                amb_ok += any(fd.get("ambiguous") and set(grp) <= set(fd["candidates"]) for fd in r["findings"])
            if p in an["unobservable"]:
                uno_n += 1
                uno_ok += p in (r.get("not_observable") or ())
    n_findings = sum(len(r["findings"]) for r in res.values())
    n_cands = sum(len(f["candidates"]) for r in res.values() for f in r["findings"])
    times = [r["elapsed_s"] for r in res.values() if r["elapsed_s"] is not None]
    return {
        "records": len(ok), "errors": n_err,
        "false_alarm": (_rate(fa, len(healthy)), fa, len(healthy)),
        "healthy_pass": (_rate(hp, len(healthy)), hp, len(healthy)),
        "missed": (_rate(miss, len(faulty)), miss, len(faulty)),
        "inconclusive": ((_rate(inconclusive, len(ok)), inconclusive, len(ok)) if method == "faultiso" else "n/a"),
        "isolation": (_rate(iso_ok, iso_n), iso_ok, iso_n),
        "double": (_rate(dbl_ok, dbl_n), dbl_ok, dbl_n),
        "ambiguity_honesty": (_rate(amb_ok, amb_n), amb_ok, amb_n) if states_ambiguity else "n/a",
        "not_observable_flag": (_rate(uno_ok, uno_n), uno_ok, uno_n) if flags_unobservable else "n/a",
        "magnitude_error_tol": (float(np.median([e[0] for e in mag_err])) if mag_err else None, len(mag_err)),
        "magnitude_error_se": (float(np.median([e[1] for e in mag_err])) if mag_err else None, len(mag_err)),
        "candidates_per_finding": (n_cands / n_findings if n_findings else None, n_findings),
        "time_per_record_s": statistics.median(times) if times else None,
    }


def _magnitude_errors(o: dict, r: dict) -> float | None:
    """|x̂ − x|/tol of a correctly isolated non-ambiguous single fault, or None."""
    faults = o["analysis"]["faults"]
    if o["kind"] != "single" or len(faults) != 1:
        return None
    (p, info), = faults.items()
    named = {c for f in r["findings"] for c in f["candidates"]}
    if not (info["detectable"] and r["verdict"] == "FAIL" and p in named):
        return None
    est = r["estimates"].get(p)
    return None if est is None else abs(est - info["value"]) / info["tol"]


def paired_magnitude_error(outcomes: list[dict], other: str, threshold: float | None):
    """Median |x̂ − x|/tol of faultiso and of ``other`` over the faults both isolated (and estimated).

    Returns (faultiso median, other median, n), medians None when n = 0.
    """
    fe, be = [], []
    for o in outcomes:
        if "analysis" not in o or "faultiso" not in o["methods"] or other not in o["methods"]:
            continue
        a = _magnitude_errors(o, o["methods"]["faultiso"])
        b = _magnitude_errors(o, decide(o["methods"][other], threshold))
        if a is not None and b is not None:
            fe.append(a)
            be.append(b)
    if not fe:
        return None, None, 0
    return float(np.median(fe)), float(np.median(be)), len(fe)


def calibrate(outcomes: list[dict], method: str, reference: str = "faultiso") -> float | None:
    """The threshold of baseline ``method`` giving as many healthy FAILs as ``reference`` on ``outcomes``."""
    healthy = [o for o in outcomes if o["kind"] == "healthy" and "analysis" in o
               and method in o["methods"] and reference in o["methods"]]
    if not healthy or healthy[0]["methods"][method].get("tests") is None:
        return None
    fails = sum(o["methods"][reference]["verdict"] == "FAIL" for o in healthy)
    return matched_threshold([score(o["methods"][method]) for o in healthy], fails)


def summarize(raw: dict, calibration: str = "global") -> dict:
    """Metrics per condition and overall, per method, at default and matched thresholds.

    Returns ``{"conditions": [(label, {variant: metrics})...], "overall": {...},
    "thresholds": {...}, "targets": [...], "shortfalls": [...]}``.
    """
    if calibration not in ("global", "condition"):
        raise ValueError(f"The 'calibration' parameter must be 'global' or 'condition'. Got {calibration!r} instead.")
    outs = raw["outcomes"]
    methods = [m for m in raw["methods"]]
    baselines = [m for m in methods if m != "faultiso"]
    by_cond = defaultdict(list)
    for o in outs:
        by_cond[tuple(o["condition"])].append(o)
    conds = sorted(by_cond, key=lambda c: (c[0] != "long", c[1], c[2]))
    global_thr = {m: (calibrate(outs, m) if "faultiso" in methods else None) for m in baselines}

    def variants(group, thr):
        v = {}
        for m in methods:
            v[m] = metrics(group, m)
            if m != "faultiso" and thr.get(m) is not None:
                v[f"{m}@matched"] = metrics(group, m, thr[m])
        return v

    cond_tables, thresholds = [], {"global": global_thr}
    for c in conds:
        thr = global_thr if calibration == "global" else {m: calibrate(by_cond[c], m) for m in baselines}
        if calibration == "condition":
            thresholds[condition_label(c)] = thr
        cond_tables.append((condition_label(c), variants(by_cond[c], thr)))
    overall = variants(outs, global_thr)
    summary = {"conditions": cond_tables, "overall": overall, "thresholds": thresholds,
               "calibration": calibration}
    if "faultiso" in methods:
        summary["targets"] = targets(outs)
        groups = [by_cond[c] for c in conds]
        tables = [(label, v, g) for (label, v), g in zip(cond_tables, groups, strict=True)]
        thr_of = {condition_label(c): (global_thr if calibration == "global"
                                       else thresholds.get(condition_label(c), {})) for c in conds}
        out = []
        for label, v, g in tables:
            out += shortfalls([(label, v, g)], baselines, thr_of[label])
        summary["shortfalls"] = out + shortfalls([("all records", overall, outs)], baselines, global_thr)
    return summary


#: Metrics compared in the list of shortfalls: (key, which way is better, compared per condition).
COMPARED = (("isolation", "higher", True), ("double", "higher", True), ("missed", "lower", True),
            ("ambiguity_honesty", "higher", True), ("magnitude_error_tol", "lower", True),
            ("time_per_record_s", "lower", False))


def _num(v):
    """The comparable number of a metric value, or None."""
    if v is None or v == "n/a":
        return None
    if isinstance(v, (tuple, list)):
        return v[0]
    return v


def _describe(metric: str, v) -> str:
    if metric == "time_per_record_s":
        return f"{1e3 * v:.1f} ms"
    if metric == "magnitude_error_tol":
        return f"{v[0]:.3f} tol (n = {v[1]})"
    return f"{_pct(v[0])} ({v[1]}/{v[2]})"


def shortfalls(tables, baselines, thresholds=None) -> list[str]:
    """Where faultiso does not beat a baseline at matched false-alarm rate.

    ``tables`` holds (label, variants, outcomes) triples.  Isolation, double faults, missed
    faults and ambiguity honesty per condition (a tie counts unless both are perfect); the
    magnitude error per condition, paired (over the faults both methods isolated); time
    per record over all records.
    """
    thresholds = thresholds or {}
    out = []
    for label, v, group in tables:
        f = v.get("faultiso")
        if f is None:
            continue
        for metric, better, per_condition in COMPARED:
            if not per_condition and label != "all records":
                continue
            for b in baselines:
                key = f"{b}@matched" if f"{b}@matched" in v else b
                if metric == "time_per_record_s":
                    key = b
                m = v[key]
                if metric == "magnitude_error_tol":
                    fv, bv, n = paired_magnitude_error(group, b, thresholds.get(b) if key != b else None)
                    if n and fv > bv * (1 + 1e-12):
                        out.append(f"{label}: magnitude error faultiso {fv:.3f} tol vs {key} {bv:.3f} tol "
                                   f"(median over the {n} faults both isolated)")
                    continue
                fv, bv = _num(f[metric]), _num(m[metric])
                if fv is None or bv is None:
                    continue
                tie = abs(fv - bv) <= 1e-12 * max(1.0, abs(fv))
                worse = (fv < bv) if better == "higher" else (fv > bv)
                perfect = (fv == 1.0) if better == "higher" else (fv == 0.0)
                if (worse and not tie) or (tie and metric in ("isolation", "double", "missed") and not perfect):
                    out.append(f"{label}: {metric.replace('_', ' ')} faultiso {_describe(metric, f[metric])} vs "
                               f"{key} {_describe(metric, m[metric])}" + (" — tie" if tie else ""))
    return out


def visible(o: dict, p: str) -> bool:
    """Whether the protocol of outcome ``o`` can see the true fault ``p`` at all: ``p`` is
    observable and, for a group member, the group's identifiable combination lies outside
    the range ±Σ|wᵢ| that in-tolerance members produce."""
    an = o["analysis"]
    f = an["faults"][p]
    if p in an["unobservable"]:
        return False
    if f.get("group"):
        return abs(f["combination_tol"]) > f["span_tol"]
    return True


def targets(outs: list[dict]) -> list[dict]:
    """The accuracy targets of issue 3 §7 for faultiso, each with its measured value and PASS/MISS."""
    ok = [o for o in outs if "faultiso" in o.get("methods", {}) and "analysis" in o]
    fr = {id(o): o["methods"]["faultiso"] for o in ok}
    rows = []

    def add(case, target, value, num, den, met):
        rows.append({"case": case, "target": target, "measured": value, "count": f"{num}/{den}",
                     "status": "n/a" if den == 0 else ("PASS" if met else "MISS")})

    healthy = [o for o in ok if o["kind"] == "healthy"]
    n = sum(fr[id(o)]["verdict"] == "FAIL" for o in healthy)
    r = _rate(n, len(healthy))
    add("healthy units (every parameter within ±0.7 tol)", "FAIL ≤ 1 %", r, n, len(healthy),
        r is not None and r <= 0.01)
    hs = [o for o in healthy if o["condition"][0] == "long" and o["condition"][1] <= 0.01 + 1e-12]
    n = sum(fr[id(o)]["verdict"] == "PASS" for o in hs)
    r = _rate(n, len(hs))
    add("healthy, one-Schuler-period tests, σ ≤ 0.01 m/s", "PASS ≥ 90 %", r, n, len(hs), r is not None and r >= 0.9)
    m = metrics(ok, "faultiso")
    r, a, b = m["isolation"]
    add("detectable single faults (2–5× tol)", "FAIL with the true parameter among the candidates ≥ 98 %",
        r, a, b, r is not None and r >= 0.98)
    r, a, b = m["missed"]
    add("faulty units of any kind", "PASS ≤ 1 %", r, a, b, r is not None and r <= 0.01)
    # The same, for the faults a protocol can see at all: not unobservable, and not a group
    # member whose partner holds the certified combination within ±Σ|w| (docs/method.md §9:
    # no data from this protocol can tell those from a healthy unit).
    seen = [o for o in ok if o["kind"] != "healthy" and any(visible(o, p) for p in o["analysis"]["faults"])]
    n = sum(fr[id(o)]["verdict"] == "PASS" for o in seen)
    r = _rate(n, len(seen))
    add("  of which the protocol can see a fault", "PASS ≤ 1 %", r, n, len(seen), r is not None and r <= 0.01)
    marg = [o for o in ok if o["kind"] != "healthy"
            and not all(f["detectable"] for f in o["analysis"]["faults"].values())]
    n = sum(fr[id(o)]["verdict"] in ("FAIL", "INCONCLUSIVE") for o in marg)
    r = _rate(n, len(marg))
    add("  of which marginal (some fault not detectable)", "FAIL or INCONCLUSIVE", r, n, len(marg),
        r is not None and r >= 0.99)
    marg_seen = [o for o in marg if o in seen]
    n = sum(fr[id(o)]["verdict"] in ("FAIL", "INCONCLUSIVE") for o in marg_seen)
    r = _rate(n, len(marg_seen))
    add("    marginal, and the protocol can see a fault", "FAIL or INCONCLUSIVE", r, n, len(marg_seen),
        r is not None and r >= 0.99)
    r, a, b = m["not_observable_flag"]
    add("an unobservable faulty parameter", "reported not_observable 100 %", r, a, b, r is not None and r >= 1.0)
    long_ok = [o for o in ok if o["condition"][0] == "long"]
    short_ok = [o for o in ok if o["condition"][0] != "long"]
    ml = metrics(long_ok, "faultiso")["magnitude_error_tol"]
    add("isolated non-ambiguous fault, one-Schuler-period tests", "median |error| ≤ 10 % of tolerance",
        ml[0], ml[1], ml[1], ml[0] is not None and ml[0] <= 0.10)
    ms = metrics(short_ok, "faultiso")["magnitude_error_se"]
    add("isolated non-ambiguous fault, elsewhere (T_s/4 + 1 min)", "median |error| ≤ 2 standard errors",
        ms[0], ms[1], ms[1], ms[0] is not None and ms[0] <= 2.0)
    r, a, b = m["double"]
    add("double faults (both detectable)", "both found among the findings ≥ 90 %", r, a, b,
        r is not None and r >= 0.9)
    c, nf = m["candidates_per_finding"]
    add("any finding", "≤ 2.2 candidates on average", c, nf, nf, c is not None and c <= 2.2)
    return rows


# ----------------------------------------------------------------------------------------
# Rendering
# ----------------------------------------------------------------------------------------

METRIC_ROWS = (
    ("false_alarm", "false alarm (healthy FAIL)", "rate"),
    ("missed", "missed (faulty PASS)", "rate"),
    ("isolation", "correct isolation (detectable singles)", "rate"),
    ("double", "double faults, both found", "rate"),
    ("ambiguity_honesty", "ambiguity honesty", "rate"),
    ("not_observable_flag", "not-observable flag", "rate"),
    ("magnitude_error_tol", "median |error| [tol]", "value"),
    ("candidates_per_finding", "candidates per finding", "value"),
    ("inconclusive", "INCONCLUSIVE (all records)", "rate"),
    ("time_per_record_s", "time per record [ms]", "ms"),
)


def _pct(x) -> str:
    return "–" if x is None else f"{100 * x:.1f} %"


def _cell(value, kind: str) -> str:
    if value == "n/a":
        return "n/a"
    if kind == "rate":
        r, a, b = value
        return "–" if b == 0 else f"{_pct(r)} ({a}/{b})"
    if kind == "ms":
        return "–" if value is None else f"{1e3 * value:.1f}"
    v = value[0]
    return "–" if v is None else f"{v:.3f}"


def _md_table(header, rows) -> list[str]:
    def esc(x):
        return str(x).replace("|", "\\|")

    out = ["| " + " | ".join(esc(h) for h in header) + " |", "|" + "---|" * len(header)]
    return out + ["| " + " | ".join(esc(c) for c in r) + " |" for r in rows]


def _table(variants: dict, markdown: bool) -> list[str]:
    names = list(variants)
    rows = [[label] + [_cell(variants[n][key], kind) for n in names] for key, label, kind in METRIC_ROWS]
    header = ["metric"] + names
    if markdown:
        return _md_table(header, rows)
    widths = [max(len(r[i]) for r in rows + [header]) for i in range(len(header))]
    fmt = "  ".join(f"{{:{'<' if i == 0 else '>'}{w}}}" for i, w in enumerate(widths))
    return [fmt.format(*header)] + [fmt.format(*r) for r in rows]


def render(raw: dict, summary: dict, markdown: bool = False) -> str:
    """The text (or Markdown) report: one table per condition, overall, thresholds, targets."""
    h = "### " if markdown else ""
    lines = []
    if not markdown:
        lines += [f"dataset: {raw['dataset']} ({raw['records']} records, profile {raw['profile']})",
                  f"machine: {raw['machine']}", f"date: {raw['date']}; workers {raw['workers']}; "
                  f"elapsed {raw['elapsed_s']:.0f} s", ""]
    thr = summary["thresholds"]["global"]
    if thr:
        lines.append(("Matched thresholds (" + summary["calibration"] + "): " if not markdown else
                      f"Matched false-alarm thresholds ({summary['calibration']} calibration on the healthy "
                      "records): ")
                     + "; ".join(f"{m} {'k' if m != 'lasso' else '|x̂|/tol'} = "
                                 f"{'–' if v is None else f'{v:.3g}'}" for m, v in thr.items())
                     + "  (defaults: paper and ols k = 2.58, lasso |x̂|/tol > 1)")
        lines.append("")
    for label, variants in summary["conditions"]:
        lines += [f"{h}{label}", ""] if markdown else [f"== {label}"]
        lines += _table(variants, markdown)
        lines.append("")
    lines += [f"{h}All records", ""] if markdown else ["== all records"]
    lines += _table(summary["overall"], markdown)
    lines.append("")
    if "targets" in summary:
        lines += [f"{h}Issue 3 §7 accuracy targets (faultiso)", ""] if markdown else ["== issue 3 §7 targets (faultiso)"]
        rows = []
        for t in summary["targets"]:
            v = t["measured"]
            val = "–" if v is None else (f"{v:.3f}" if ("error" in t["target"] or "candidates" in t["target"])
                                         else _pct(v))
            rows.append([t["case"], t["target"], f"{val} ({t['count']})", t["status"]])
        header = ["case", "target", "measured", "status"]
        if markdown:
            lines += _md_table(header, rows)
        else:
            widths = [max(len(r[i]) for r in rows + [header]) for i in range(4)]
            fmt = "  ".join(f"{{:<{w}}}" for w in widths)
            lines += [fmt.format(*header)] + [fmt.format(*r) for r in rows]
        lines.append("")
    if summary.get("shortfalls") is not None:
        lines += [f"{h}Where faultiso does not beat a baseline (matched false-alarm rate)", ""] if markdown else \
            ["== where faultiso does not beat a baseline (matched false-alarm rate)"]
        lines += [("- " if markdown else "  ") + s for s in summary["shortfalls"]] or ["(nowhere)"]
        lines.append("")
    return "\n".join(lines)


# ----------------------------------------------------------------------------------------
# Evidence for the "why" of a shortfall
# ----------------------------------------------------------------------------------------

def miss_breakdown(outcomes: list[dict], method: str, threshold: float | None = None) -> dict:
    """Faulty records that ``method`` PASSes, by cause: a fault the protocol cannot see; a
    group member whose partner masks it (the group's combination within the range
    in-tolerance members produce); no fault detectable otherwise; or a detectable fault."""
    out = {"unobservable": 0, "unobservable_flagged": 0, "masked_in_group": 0, "not_detectable": 0,
           "detectable": 0, "files": []}
    for o in outcomes:
        if o["kind"] == "healthy" or "analysis" not in o or method not in o["methods"]:
            continue
        r = decide(o["methods"][method], threshold)
        if r["verdict"] != "PASS":
            continue
        faults = o["analysis"]["faults"]
        if any(p in o["analysis"]["unobservable"] for p in faults):
            cause = "unobservable"
            flagged = r.get("not_observable") or ()
            out["unobservable_flagged"] += all(p in flagged for p in faults if p in o["analysis"]["unobservable"])
        elif any(f.get("group") and abs(f["combination_tol"]) <= f["span_tol"] for f in faults.values()) \
                and not any(f["detectable"] for f in faults.values()):
            cause = "masked_in_group"
        elif not any(f["detectable"] for f in faults.values()):
            cause = "not_detectable"
        else:
            cause = "detectable"
        out[cause] += 1
        out["files"].append((o["file"], cause, sorted(faults)))
    return out


def faultiso_cause(o: dict) -> str:
    """Why faultiso's report on a faulty record is not a FAIL naming every fault, in words."""
    f = o["methods"]["faultiso"]
    faults = list(o["analysis"]["faults"])
    if f["verdict"] == "INCONCLUSIVE":
        if f.get("solver_ok") is False:
            return "INCONCLUSIVE: no solver reached an accepted solution"
        if f.get("misfit"):
            return "INCONCLUSIVE: model misfit"
        what = list(f.get("undetermined") or []) + [g["name"] for g in f.get("groups") or () if not g["certified"]]
        return "INCONCLUSIVE: not certified (" + (", ".join(what) or "?") + ")"
    if f["verdict"] == "PASS":
        return "PASS"
    if f["verdict"] != "FAIL":
        return f["verdict"]
    unobs = [p for p in faults if p in (f.get("not_observable") or ())]
    if unobs:
        return f"FAIL; faultiso's own analysis calls {', '.join(unobs)} not observable"
    named = {c for fd in f["findings"] for c in fd["candidates"]}
    missing = [p for p in faults if p not in named]
    return f"FAIL without {', '.join(missing)} among the candidates" if missing else "FAIL"


def disagreements(outcomes: list[dict], other: str, threshold: float | None, metric: str) -> list[dict]:
    """Records where ``other`` (at ``threshold``) succeeds on ``metric`` and faultiso does not.

    ``metric`` is "isolation", "double" or "missed"; each item names the record, its
    condition, its faults and both methods' verdicts and candidates.
    """
    items = []
    for o in outcomes:
        if "analysis" not in o or "faultiso" not in o["methods"] or other not in o["methods"]:
            continue
        f = o["methods"]["faultiso"]
        b = decide(o["methods"][other], threshold)
        faults = o["analysis"]["faults"]

        def named(r):
            return {c for fd in r["findings"] for c in fd["candidates"]}

        if metric == "isolation":
            if o["kind"] not in ("single", "ambiguous") or len(faults) != 1:
                continue
            (p, info), = faults.items()
            if not info["detectable"]:
                continue
            ok_f = f["verdict"] == "FAIL" and p in named(f)
            ok_b = b["verdict"] == "FAIL" and p in named(b)
        elif metric == "double":
            if o["kind"] != "double" or len(faults) != 2 or not all(x["detectable"] for x in faults.values()):
                continue
            ok_f = f["verdict"] == "FAIL" and set(faults) <= named(f)
            ok_b = b["verdict"] == "FAIL" and set(faults) <= named(b)
        elif metric == "missed":
            if o["kind"] == "healthy":
                continue
            ok_f, ok_b = f["verdict"] != "PASS", b["verdict"] != "PASS"
        else:
            raise ValueError(f"The 'metric' parameter of disagreements must be isolation, double or missed. "
                             f"Got {metric!r} instead.")
        if ok_b and not ok_f:
            items.append({"file": o["file"], "condition": condition_label(tuple(o["condition"])),
                          "cause": faultiso_cause(o),
                          "kind": o["kind"],
                          "faults": {p: round(x["tol_units"], 2) for p, x in faults.items()},
                          "faultiso": (f["verdict"], [fd["candidates"] for fd in f["findings"]]),
                          other: (b["verdict"], [fd["candidates"] for fd in b["findings"]])})
    return items
