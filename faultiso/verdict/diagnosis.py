"""The diagnosis: verdict logic, findings in maintenance language, and the result object.

:func:`diagnose` and :class:`Diagnoser` are the Python API for test-station software.
The verdict rules (docs/method.md):

* **FAIL** when the data cannot be explained with every parameter inside its tolerance:
  f_tol − f* > Δ.  FAIL takes precedence over a misfit.
* **PASS** only when there is no finding, every observable parameter outside a group is
  ``within_tolerance``, every group combination is certified, the fit is not a misfit and
  every solve reached an accepted optimal solution.
* **INCONCLUSIVE** otherwise, including any solver failure after the fallback ladder.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import threading
from dataclasses import dataclass, field
from functools import cached_property
from importlib import metadata

import numpy as np

from faultiso._version import __version__
from faultiso.conventions import spec_of, split_name
from faultiso.errors import RecordError
from faultiso.estimate.engine import ATTITUDE, POSITION, VELOCITY, EngineResult, EngineSettings, run_engine
from faultiso.units import unit_text

SCHEMA = "faultiso.diagnosis/1"
VERDICTS = ("PASS", "FAIL", "INCONCLUSIVE")
STATUSES = ("within_tolerance", "out_of_tolerance", "undetermined", "not_observable")
#: Slack on the comparison of an interval endpoint with a tolerance [tolerance units].
STATUS_SLACK = 1e-9
#: A group member whose weight in every combination of its group is below this fraction of
#: the group's largest weight is reported as not tested too [-]: a fault of it would have to be
#: more than twice its tolerance to move the combination as much as a one-tolerance fault of
#: the strongest member, so the combination's certificate says little about it.
WEAK_MEMBER_WEIGHT = 0.5


@functools.cache
def _version_of(dist: str) -> str | None:
    """An installed distribution's version (read once per process: importlib.metadata
    parses the package metadata on every call, ~1 ms)."""
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def _loop_label(name: str) -> str:
    """The component a technician would check for a parameter (its family says which)."""
    return spec_of(name).component


def _label(name: str) -> str:
    base, run_id = split_name(name)
    label = spec_of(base).label
    return f"{label} (run {run_id})" if run_id else label


def _fmt(value: float, unit: str) -> str:
    if unit == "ug":
        return f"{value:+.0f} µg" if abs(value) >= 10 else f"{value:+.1f} µg"
    if unit == "deg/h":
        return f"{value:+.4f} deg/h" if abs(value) < 0.1 else f"{value:+.3f} deg/h"
    if unit == "mrad":
        return f"{value:+.3f} mrad"
    return f"{value:+.4g} {unit_text(unit)}"


def _fmt_tol(tol: float, unit: str) -> str:
    return f"±{tol:g} {unit_text(unit)}"


def _join(items: list[str]) -> str:
    if len(items) <= 1:
        return "".join(items)
    return ", ".join(items[:-1]) + " and " + items[-1]


@dataclass(frozen=True)
class Diagnosis:
    """The result of one diagnosis.

    Attributes
    ----------
    data : dict — the ``faultiso.diagnosis/1`` object (see docs/json.md); every other
        attribute reads from it
    engine : EngineResult — the estimation internals (residuals, noise, identifiability),
        for reports and plots; not part of the JSON contract
    record : object — the :class:`~faultiso.records.Record` diagnosed, for reports
    """

    data: dict
    engine: EngineResult = field(repr=False, compare=False)
    record: object = field(default=None, repr=False, compare=False)

    @property
    def verdict(self) -> str:
        """"PASS", "FAIL" or "INCONCLUSIVE"."""
        return self.data["verdict"]

    @property
    def unit_id(self) -> str:
        return self.data["unit_id"]

    @cached_property
    def parameters(self):
        """A DataFrame: name, estimate, unit, tolerance, interval_low, interval_high, status, group."""
        import pandas as pd

        rows = []
        for name, p in self.data["parameters"].items():
            iv = p["interval"] or [None, None]
            rows.append({"name": name, "estimate": p["estimate"], "unit": p["unit"], "tolerance": p["tolerance"],
                         "interval_low": iv[0], "interval_high": iv[1], "status": p["status"],
                         "group": p["group"], "min_detectable": p.get("min_detectable")})
        return pd.DataFrame(rows)

    @property
    def groups(self) -> list:
        return self.data["groups"]

    @property
    def findings(self) -> list:
        return self.data["findings"]

    @property
    def not_tested(self) -> list:
        return self.data["not_tested"]

    @property
    def coverage(self) -> dict:
        return self.data["coverage"]

    @property
    def fit(self) -> dict:
        return self.data["fit"]

    @property
    def protocol(self) -> dict:
        return self.data["protocol"]

    @property
    def provenance(self) -> dict:
        return self.data["provenance"]

    @property
    def notes(self) -> list:
        return self.data.get("notes", [])

    def to_dict(self) -> dict:
        """The ``faultiso.diagnosis/1`` object (a deep copy)."""
        return json.loads(json.dumps(self.data))

    def to_json(self, indent: int | None = 2) -> str:
        return json.dumps(self.data, indent=indent, ensure_ascii=False)

    def to_junit(self, *, station_id: str | None = None, generated_at=None) -> str:
        """JUnit XML: one test case per parameter, per group and for the verdict
        (:mod:`faultiso.report.junit`, docs/integration.md)."""
        from faultiso.report.junit import to_junit

        return to_junit(self, station_id=station_id, generated_at=generated_at)

    def to_atml(self, *, station_id: str | None = None, operator: str | None = None, generated_at=None) -> str:
        """An IEEE 1636.1 ATML TestResults document (:mod:`faultiso.report.atml`,
        docs/integration.md)."""
        from faultiso.report.atml import to_atml

        return to_atml(self, station_id=station_id, operator=operator, generated_at=generated_at)

    def summary(self) -> str:
        """The text report: verdict, findings, parameter table, what was not tested, fit."""
        from faultiso.report.text import render_text

        return render_text(self)

    def _repr_html_(self) -> str:
        from faultiso.report.text import render_html_fragment

        return render_html_fragment(self)

    def __repr__(self) -> str:
        d = self.data
        worst = ""
        out = [(n, p) for n, p in d["parameters"].items() if p["status"] == "out_of_tolerance"]
        if out:
            n, p = max(out, key=lambda kv: abs(kv[1]["estimate"]) / kv[1]["tolerance"])
            ratio = abs(p["estimate"]) / p["tolerance"]
            unit = {"ug": "ug"}.get(p["unit"], p["unit"])
            worst = f" {n}={p['estimate']:+.3g} {unit} ({ratio:.1f}× tol)"
        elif d["findings"]:
            worst = " " + "|".join(d["findings"][0]["candidates"])
        return f"<Diagnosis {d['unit_id']} {d['verdict']}{worst}>"


# ----------------------------------------------------------------------------------------
# Assembling the result
# ----------------------------------------------------------------------------------------

def _status(iv, tol_units_bound: float = 1.0) -> str:
    return _status_of(iv.low, iv.high, tol_units_bound)


def _status_of(lo: float, hi: float, tol_units_bound: float = 1.0) -> str:
    if lo >= -tol_units_bound - STATUS_SLACK and hi <= tol_units_bound + STATUS_SLACK:
        return "within_tolerance"
    if lo > tol_units_bound + STATUS_SLACK or hi < -tol_units_bound - STATUS_SLACK:
        return "out_of_tolerance"
    return "undetermined"


def _advice_text(changes, *, group: str | None = None, param: str | None = None) -> str:
    hits = [c for c in changes if (group and group in c.separates) or (param and param in c.makes_observable)]
    if not hits:
        return ""
    best = hits[0]
    extra = [c.description for c in hits[1:3]]
    text = best.description
    if extra:
        text += " (or " + " or ".join(extra) + ")"
    return text


def assemble(res: EngineResult, sens, record_meta: dict, profile, advice, input_sha256: str) -> dict:
    """Build the ``faultiso.diagnosis/1`` object from the engine's result."""
    params = res.parameters
    analysis = res.analysis
    tol = res.tolerances
    group_of = {m: g.name for g in analysis.groups for m in g.members}
    nuisance_group = {m: g.name for g in analysis.groups for m in g.nuisances}
    notes: list[str] = []

    nuisance = res.nuisances
    judged = [n for n in params if n not in nuisance]
    # A group of one judged parameter and nuisances: the parameter is bounded on its own, its
    # interval widened by what the nuisances can contribute within their bounds (docs/method.md
    # §10), and the report says what its certification includes.
    solo = {}
    for g in analysis.groups:
        inside = [m for m in g.members if m not in nuisance]
        if len(inside) == 1 and "#" not in g.name:
            solo[inside[0]] = g
    for g in solo.values():
        for m in g.members:
            group_of.pop(m, None)
    parameters = {}
    nuisances = {}
    for i, name in enumerate(params):
        spec = spec_of(name)
        if name in nuisance:
            with_judged = next((j for j, g in solo.items() if name in g.members), None)
            if with_judged is not None:
                nuisances[name] = {"estimate": None, "unit": spec.unit, "bound": float(tol[i]),
                                   "status": "not_separable", "group": None, "not_separable_from": with_judged}
                continue
            # Fitted within its bound, never judged: no interval, no status against a tolerance.
            entry = {"estimate": None, "unit": spec.unit, "bound": float(tol[i]), "status": "fitted",
                     "group": group_of.get(name, nuisance_group.get(name))}
            if name in analysis.unobservable:
                entry["status"] = "not_observable"
                entry["group"] = None
            elif entry["group"] is not None:
                entry["status"] = "in_group"
            elif res.solver_ok and res.z_estimate is not None:
                z = float(res.z_estimate[i])
                entry["estimate"] = z * float(tol[i])
                entry["status"] = "at_bound" if abs(z) >= 1.0 - STATUS_SLACK else "fitted"
            nuisances[name] = entry
            continue
        entry = {"estimate": None, "unit": spec.unit, "tolerance": float(tol[i]), "interval": None,
                 "status": "undetermined", "group": group_of.get(name),
                 "min_detectable": _finite(analysis.min_detectable.get(name))}
        if name in analysis.unobservable:
            entry["status"] = "not_observable"
            entry["group"] = None
        elif name in group_of:
            entry["status"] = "undetermined"
        elif name in solo:
            g = solo[name]
            entry["includes"] = [m for m in g.members if m != name]
            if res.solver_ok and g.name in res.group_intervals:
                iv = res.group_intervals[g.name]
                w = dict(zip(g.members, g.weights, strict=True))
                spread = sum(abs(w[m]) for m in entry["includes"])   # the nuisances span ±1 each
                ends = sorted([(iv.low - spread) / w[name], (iv.high + spread) / w[name]])
                idx = [params.index(m) for m in g.members]
                combo = float(np.dot(g.weights, res.z_estimate[idx]))
                entry["estimate"] = float(combo / w[name] * tol[i])   # the nuisances at zero
                entry["interval"] = [float(ends[0] * tol[i]), float(ends[1] * tol[i])]
                entry["status"] = _status_of(ends[0], ends[1])
        elif res.solver_ok and i in res.intervals:
            iv = res.intervals[i]
            entry["estimate"] = float(res.z_estimate[i] * tol[i])
            entry["interval"] = [float(iv.low * tol[i]), float(iv.high * tol[i])]
            entry["status"] = _status(iv)
            if name in analysis.entangled:
                entry["certified_assuming"] = list(analysis.entangled[name])
            if name in analysis.includes:
                entry["includes"] = list(analysis.includes[name])
        parameters[name] = entry

    groups = []
    for g in analysis.groups:
        if all(m in nuisance for m in g.members) or any(g is x for x in solo.values()):
            continue   # nothing judged depends on it, or one judged parameter bounded on its own
        span = float(sum(abs(w) for w in g.weights))
        entry = {"name": g.name, "members": list(g.members), "weights": [float(w) for w in g.weights],
                 **({"nuisances": list(g.nuisances)} if g.nuisances else {}),
                 "interval": None, "certified": False, "range_if_in_tolerance": [-span, span],
                 "estimate": None, "unit": "tol",
                 "column_normalized_sv": g.column_normalized_sv}
        if res.solver_ok and g.name in res.group_intervals:
            iv = res.group_intervals[g.name]
            idx = [params.index(m) for m in g.members]
            entry["estimate"] = float(np.dot(g.weights, res.z_estimate[idx]))
            entry["interval"] = [float(iv.low), float(iv.high)]
            entry["certified"] = bool(iv.low >= -span - STATUS_SLACK and iv.high <= span + STATUS_SLACK)
        groups.append(entry)

    # Findings.  A group certified as its combination contradicts a finding only when the
    # group exists because the model cannot be trusted to separate its members (column-
    # normalised singular value below the fidelity floor): then a deviation along the group's
    # ambiguous direction is below the model's own fidelity.  A group that is only weak at this
    # noise (a one-tolerance change undetectable) can still show a large fault along it.
    by_base: dict[str, list] = {}
    for g in groups:
        by_base.setdefault(g["name"].split("#")[0], []).append(g)
    certified_group = {b for b, gs in by_base.items() if all(g["certified"] for g in gs)
                       and all(g["column_normalized_sv"] < analysis.fidelity_floor for g in gs)}
    findings = []
    for f in res.findings:
        names = [params[j] for j in f.candidates]
        grouped = {group_of[n] for n in names if n in group_of}
        ambiguous = len(names) > 1
        if_alone = {params[j]: float(v * tol[j]) for j, v in f.estimates.items() if params[j] in names}
        # A finding is contradicted when every candidate is shown within tolerance: on its own,
        # or as a member of a group whose combination is certified.
        contradicted = bool(names) and all(
            parameters[n]["status"] == "within_tolerance" or (group_of.get(n) or "").split("#")[0] in certified_group
            for n in names)
        findings.append({"candidates": names, "ambiguous": ambiguous,
                         "message": _finding_message(names, f, res, groups, advice, parameters),
                         "explained": bool(f.explained),
                         "groups": sorted(grouped),
                         "estimates_if_alone": if_alone,
                         "substantiated": not contradicted})
    if res.solver_ok and res.fail and not findings:
        findings.append({"candidates": [], "ambiguous": False, "explained": False, "groups": [],
                         "message": "The data cannot be explained with every parameter within tolerance, "
                                    "but no single parameter explains the deviation."})

    not_tested = []
    for name in [n for n in analysis.unobservable if n not in nuisance]:
        how = _advice_text(advice, param=name)
        reason = ("this protocol does not excite it: its signature is absent from the recorded channels"
                  if analysis.column_norms is not None and
                  analysis.column_norms[params.index(name)] <= 1e-9 * max(analysis.column_norms.max(), 1e-300)
                  else "its signature is below the noise of this protocol")
        not_tested.append({"name": name, "reason": reason,
                           "how_to_test": (how[0].upper() + how[1:] + " would make it observable.") if how
                           else "No protocol change tried by faultiso makes it observable; "
                                "a dedicated test of this sensor is needed."})

    # A group member that hardly moves any combination of its group (WEAK_MEMBER_WEIGHT) is
    # in effect untested: say so, not only that it is certified as a combination.
    weight_of: dict[str, float] = {}
    for g in analysis.groups:
        if any(g is x for x in solo.values()):
            continue
        top = max(abs(w) for w in g.weights)
        for m, w in zip(g.members, g.weights, strict=True):
            weight_of[m] = max(weight_of.get(m, 0.0), abs(w) / top)
    for name, w in weight_of.items():
        if w < WEAK_MEMBER_WEIGHT and name not in nuisance and name not in [nt["name"] for nt in not_tested]:
            g = group_of[name]
            parameters[name]["status"] = "not_observable"
            not_tested.append({"name": name, "reason": f"its signature is taken for that of the other members of "
                                                       f"group {g} at this protocol's noise (its weight in the "
                                                       f"group's combination is {w:.2f} of the largest)",
                               "how_to_test": "A longer or less noisy test, or another protocol (faultiso protocol "
                                              "lists what would separate it)."})
    certified = [n for n, p in parameters.items() if p["status"] == "within_tolerance"]
    certified_groups = [g["name"] for g in groups if g["certified"]]

    # Fit quality.
    q = res.quality
    vel_rows = np.isin(np.asarray(sens.channels)[sens.row_channel], VELOCITY)
    sig_v = [e.sigma_white for (k, ch), e in res.noise.items() if ch in VELOCITY]
    sig_v_used = [e.sigma for (k, ch), e in res.noise.items() if ch in VELOCITY]
    outlier_mask = np.zeros(len(sens.row_run), dtype=bool)
    outlier_mask[res.outlier_rows] = True
    if res.residual_si is not None and vel_rows.any():
        inl = vel_rows & ~outlier_mask
        resid_rms = float(np.sqrt(np.mean(res.residual_si[inl] ** 2))) if inl.any() else None
    else:
        resid_rms = None
    quanta = sorted({e.quantum for e in res.noise.values() if e.quantum is not None})
    fit = {
        "noise_sigma_mps": float(np.median(sig_v_used)) if sig_v_used else None,
        "noise_sigma_white_mps": float(np.median(sig_v)) if sig_v else None,
        "residual_rms_mps": resid_rms,
        "outliers": int(len(res.outlier_rows)),
        "samples": int(sum(r.samples for r in sens.protocol.runs)),
        "rows": int(len(sens.row_run)),
        "channels": list(sens.channels),
        "misfit": bool(q.misfit) if q is not None else False,
        "chi2_ratio": None if q is None else q.chi2_ratio,
        "chi2_limit": None if q is None else q.chi2_limit,
        "lag1_autocorrelation": None if q is None else q.lag1_autocorrelation,
        "lag1_limit": None if q is None else q.lag1_limit,
        "dispersion": None if q is None else q.dispersion,
        "noise_model": "white" if res.process_noise.is_zero else "coloured",
        "process_noise": None if res.process_noise.is_zero else res.process_noise.to_dict(),
        "process_noise_levels": None if res.noise_levels is None else res.noise_levels.to_dict(),
        "output_quantum": quanta,
        "test_statistic": None if res.f_tol is None else float(res.f_tol - res.f_best),
        "test_threshold": float(res.delta),
        "test_dof": int(res.dof_test),
        "estimate_basis": res.estimate_basis,
        "l1_selection": [res.parameters[j] for j in res.l1_selected],
        "noise": [{"run_id": sens.protocol.runs[k].run_id, "channel": ch, "sigma": e.sigma,
                   "sigma_white": e.sigma_white, "quantum": e.quantum} for (k, ch), e in res.noise.items()],
    }

    # Verdict.
    if not res.solver_ok:
        verdict = "INCONCLUSIVE"
        notes.append("No solver reached an accepted optimal solution after the fallback ladder; the verdict "
                     "is INCONCLUSIVE. " + res.failure)
    elif res.fail and not _fail_stands(res, findings):
        verdict = "INCONCLUSIVE"
        notes.append(_unmodelled_note(res, findings, fit))
    elif res.fail:
        verdict = "FAIL"
        if q is not None and q.misfit:
            notes.append(f"The fit is also a misfit (χ² ratio {fit['chi2_ratio']:.2f}, lag-1 autocorrelation "
                         f"{fit['lag1_autocorrelation']:.2f}): the model does not explain every detail of the "
                         f"data; the FAIL stands because the deviation from an in-tolerance unit exceeds the "
                         f"test threshold even with the residual evidence inflated by the misfit's dispersion "
                         f"({q.dispersion:.1f}×).")
    else:
        ok = (not findings and all(parameters[n]["status"] == "within_tolerance"
                                   for n in judged if n not in analysis.unobservable and n not in group_of)
              and all(g["certified"] for g in groups) and not fit["misfit"])
        verdict = "PASS" if ok else "INCONCLUSIVE"
        if fit["misfit"]:
            notes.append(f"Model misfit: the residuals exceed the independently measured noise "
                         f"(χ² ratio {fit['chi2_ratio']:.2f}, limit {fit['chi2_limit']:.2f}; lag-1 "
                         f"autocorrelation {fit['lag1_autocorrelation']:.2f}, limit {fit['lag1_limit']:.2f}). "
                         "Check the record (table motion, warm-up, wrong latitude) before trusting any estimate.")
        undet = [n for n in judged if parameters[n]["status"] == "undetermined" and n not in group_of]
        if undet and verdict == "INCONCLUSIVE":
            notes.append("Not certified: " + ", ".join(undet) + " — the interval straddles the tolerance; "
                         "a longer or less noisy test would decide (minimum detectable values in the table).")
        uncert = [g["name"] for g in groups if not g["certified"]]
        if uncert and verdict == "INCONCLUSIVE":
            notes.append("Group combination not certified: " + ", ".join(uncert) + ".")
    for g in groups:
        within = [m for m in g["members"] if m in nuisance] + g.get("nuisances", [])
        extra = (f"; the combination includes the nuisance{'s' if len(within) > 1 else ''} "
                 f"{_join([_label(m) for m in within])} within {'their bounds' if len(within) > 1 else 'its bound'}"
                 if within else "")
        notes.append(f"{_join([_label(m) for m in g['members'] if m not in nuisance])} "
                     f"{'are' if len([m for m in g['members'] if m not in nuisance]) > 1 else 'is'} certified only as a combination "
                     f"(group {g['name']}): this protocol cannot tell them apart{extra}.")
    for name in [n for n in judged if n in parameters and parameters[n].get("includes")]:
        inc = parameters[name]["includes"]
        notes.append(f"{_label(name)}: this protocol cannot tell it from {_join([_label(m) for m in inc])}; "
                     f"its interval includes what {'they' if len(inc) > 1 else 'it'} can add within "
                     f"{'their bounds' if len(inc) > 1 else 'its bound'}.")
    if len(groups) > 1:
        notes.append("Each group's combination is bounded on condition that the members of the other groups are "
                     "within tolerance (the assumption under which a group is certified as its combination).")
    if nuisance:
        fams = sorted({spec_of(n).family for n in nuisance})
        notes.append("Nuisances in the fit, each within its physical bound and never judged: "
                     + ", ".join(f.replace("_", " ") for f in fams) + " (the `nuisances` table). Every interval "
                     "above holds whatever their values within the bounds; a nuisance at its bound never makes "
                     "a FAIL.")
    assumed: dict[tuple, list] = {}
    for n, p in parameters.items():
        if p.get("certified_assuming") and p["status"] != "not_observable":
            assumed.setdefault(tuple(p["certified_assuming"]), []).append(n)
    for cond, names in assumed.items():
        what = _join([_join([_label(m) for m in c.split("+")]) for c in cond])
        notes.append(f"{_join([_label(n) for n in names])}: interval on condition that {what} "
                     f"{'is' if len(cond) == 1 and '+' not in cond[0] else 'are'} within tolerance — this "
                     "protocol leaves them free to move along a direction that also moves "
                     f"{'it' if len(names) == 1 else 'these'} (certified only as a combination, or not "
                     "tested).")
    for nt in not_tested:
        notes.append(f"{_label(nt['name'])} was not tested: {nt['reason']}.")

    trail = [a.to_dict() for a in res.trail]
    steps_used = sorted({a["step"] for a in trail if a["accepted"]})
    final_status = "optimal" if res.solver_ok else "failed"
    provenance = {
        "faultiso_version": __version__,
        "input_sha256": input_sha256,
        "profile": profile.name,
        "profile_sha256": profile.sha256,
        "profile_source": getattr(profile, "source", None),
        "solver": "clarabel" if steps_used in ([], ["clarabel"]) else "+".join(steps_used),
        "solver_status": final_status,
        "status_trail": _compact_trail(trail),
        "solves": len([a for a in trail if a["accepted"]]),
        "cvxpy_version": _version_of("cvxpy"),
        "clarabel_version": _version_of("clarabel"),
        "route": "gram" if not any(a["route"] == "cvxpy" for a in trail if a["accepted"]) else "mixed",
    }
    coverage = {"certified": certified if verdict == "PASS" else certified,
                "certified_as_group": certified_groups,
                "not_tested": [nt["name"] for nt in not_tested]}
    proto = sens.protocol.to_dict()
    proto["channels"] = list(sens.channels)
    return {
        "schema": SCHEMA,
        "unit_id": record_meta.get("unit_id"),
        "serial": record_meta.get("serial"),
        "test_date": record_meta.get("test_date"),
        "system": record_meta.get("system"),
        "verdict": verdict,
        "parameters": parameters,
        "nuisances": nuisances,
        "groups": groups,
        "findings": findings,
        "not_tested": not_tested,
        "coverage": coverage,
        "fit": fit,
        "protocol": proto,
        "provenance": provenance,
        "notes": notes,
    }


def _fail_stands(res: EngineResult, findings: list[dict]) -> bool:
    """Whether a failed tolerance test makes a FAIL (docs/method.md, "Verdict").

    A FAIL must say why no in-tolerance unit fits: a finding not contradicted by the
    intervals (some candidate not shown within tolerance), or, with no candidate at all,
    a fit that is not a misfit.  On a misfitting fit the deviation must also exceed the
    threshold scaled by the misfit's dispersion (the quasi-likelihood rule: the residual
    evidence is inflated by how much larger it is than the noise model says), so that an
    unmodelled signal never reads as a fault; a dead gyro far beyond tolerance still FAILs.
    """
    q = res.quality
    misfit = q is not None and q.misfit
    if misfit and not (res.f_tol - res.f_best > q.dispersion * res.delta):
        return False
    if any(f["candidates"] and f["substantiated"] for f in findings):
        return True
    return not misfit and any(not f["candidates"] for f in findings)


def _unmodelled_note(res: EngineResult, findings: list[dict], fit: dict) -> str:
    """The note of a failed tolerance test that does not make a FAIL."""
    stat = res.f_tol - res.f_best
    q = res.quality
    if q is not None and q.misfit and not (stat > q.dispersion * res.delta):
        return (f"No in-tolerance unit fits the data exactly (test statistic {stat:.1f}, threshold "
                f"{res.delta:.1f}), but the fit is a misfit (χ² ratio {fit['chi2_ratio']:.2f}, lag-1 "
                f"autocorrelation {fit['lag1_autocorrelation']:.2f}; dispersion {q.dispersion:.1f}×): the "
                "deviation is within what the unmodelled signal in the residuals explains, so it is not "
                "attributed to any parameter; the verdict is INCONCLUSIVE.  Look at the residuals per run "
                "(table motion, warm-up, a wrong latitude, or an error the profile does not model).")
    return ("No in-tolerance unit fits the data, but no parameter is shown out of tolerance: every "
            "candidate that explains the deviation is certified within tolerance (on its own or as its "
            "group's combination), so the deviation is an unmodelled signal, not a located fault; the "
            "verdict is INCONCLUSIVE.  Look at the residuals per run before any repair.")


def _finite(x):
    if x is None or not np.isfinite(x):
        return None
    return float(x)


def _compact_trail(trail: list[dict]) -> list[dict]:
    """The status trail with runs of identical attempts collapsed into a count."""
    out: list[dict] = []
    for a in trail:
        if out and all(out[-1][k] == a[k] for k in ("step", "route", "status", "accepted", "note")):
            out[-1]["count"] += 1
        else:
            out.append({**a, "count": 1})
    return out


def _finding_message(names, f, res, groups, advice, parameters) -> str:
    params = res.parameters
    tol = res.tolerances
    group_names = {m: g["name"] for g in groups for m in g["members"]}
    in_groups = [n for n in names if n in group_names]
    if len(names) == 1 and (not in_groups or parameters[names[0]]["estimate"] is None):
        n = names[0]
        j = params.index(n)
        spec = spec_of(n)
        own = parameters[n]["estimate"]
        if own is not None or j not in f.estimates:
            # The parameter table's estimate, so that the finding and the table agree.
            est = own if own is not None else f.estimates.get(j, float(res.z_estimate[j])) * tol[j]
            ratio = abs(est) / tol[j]
            return (f"{_label(n)} {_fmt(est, spec.unit)} exceeds {_fmt_tol(tol[j], spec.unit)} "
                    f"({ratio:.1f}×): {_loop_label(n)} out of tolerance")
        # No estimate of its own in the parameter table (a weakly observable parameter, or a
        # group member): the value is what it takes alone to explain the deviation.
        est = f.estimates[j] * tol[j]
        ratio = abs(est) / tol[j]
        return (f"{_label(n)} explains the deviation alone at {_fmt(est, spec.unit)} "
                f"({ratio:.1f}× its tolerance {_fmt_tol(tol[j], spec.unit)}): {_loop_label(n)} out of "
                "tolerance.  This protocol cannot estimate it jointly with the others (no estimate in the "
                "parameter table); the value holds if it alone is at fault")
    if in_groups and set(names) == {m for g in groups if g["name"] in {group_names[x] for x in in_groups}
                                    for m in g["members"] if m not in res.nuisances}:
        gname = group_names[in_groups[0]]
        g = next(x for x in groups if x["name"] == gname)
        combo = g["estimate"]
        how = _advice_text(advice, group=gname)
        text = (f"{_join([_label(m) for m in g['members']])} cannot be told apart by this protocol; "
                f"their combination is {abs(combo):.1f} tolerance units" if combo is not None else "")
        text += f" (in-tolerance members give at most {sum(abs(w) for w in g['weights']):.1f})"
        if how:
            text += f"; {how} would separate them"
        return text
    parts = []
    for n in names:
        j = params.index(n)
        spec = spec_of(n)
        if j in f.estimates:
            est = f.estimates[j] * tol[j]
            parts.append(f"{_label(n)} ({_fmt(est, spec.unit)} if alone, {abs(est) / tol[j]:.1f}× tolerance)")
        else:
            parts.append(_label(n))
    head = "The deviation is explained by any one of: " if f.explained else \
        "Part of the deviation is explained by any one of: "
    text = head + "; ".join(parts) + ". This protocol cannot tell which"
    gnames = sorted({group_names[n] for n in in_groups})
    for gname in gnames:
        how = _advice_text(advice, group=gname)
        if how:
            text += f"; {how} would separate {gname}"
    return text + "."


# ----------------------------------------------------------------------------------------
# The API
# ----------------------------------------------------------------------------------------

def process_noise_of(profile):
    """The profile's noise datasheet (its ``[noise]`` table) as SI process-noise levels."""
    from faultiso.model.stochastic import NO_PROCESS_NOISE, ProcessNoise

    sheet = getattr(profile, "noise", None)
    if sheet is None:
        return NO_PROCESS_NOISE
    noise = ProcessNoise.from_datasheet(sheet)
    families = getattr(profile, "families", None) or {}
    if families.get("turn_on") == "nuisance":
        # The turn-on biases are then bounded copies in the fit (docs/method.md §10); the
        # likelihood must not count them a second time as a random constant per run.
        noise = dataclasses.replace(noise, gyro_turn_on=0.0, accel_turn_on=0.0)
    return noise


def level_range_of(profile) -> tuple[float, float] | None:
    """The range within which the diagnosis estimates the process-noise levels × the
    datasheet (the ``[noise]`` table's ``level_range``), or None: no noise datasheet, or a
    range of one point (the datasheet's levels as they are)."""
    sheet = getattr(profile, "noise", None)
    if sheet is None:
        return None
    lo, hi = sheet.level_range
    return None if lo >= hi else (float(lo), float(hi))


def engine_settings(profile, parameters, route: str = "gram") -> EngineSettings:
    """What the engine needs from ``profile`` for a fit of ``parameters`` (its
    ``fit_parameters``): tolerances, bounds, the noise model, and the nuisances, each
    scaled by its bound so that it spans ±1 (docs/method.md §10)."""
    p = profile
    floors = {ch: p.noise_floor_mps for ch in VELOCITY}
    floors.update({ch: p.position_noise_floor_m for ch in POSITION})
    floors.update({ch: p.attitude_noise_floor_rad for ch in ATTITUDE})
    tolerances, bounds = dict(p.tolerances), dict(p.bounds)
    nuisances = frozenset(n for n in parameters if p.role_of(n) == "nuisance")
    for name in nuisances:
        tolerances[name] = bounds[name] = p.bound_of(name)
    return EngineSettings(tolerances=tolerances, bounds=bounds, confidence=p.confidence,
                          huber_m=p.huber_threshold, model_fidelity=p.model_fidelity,
                          fidelity_floor=p.fidelity_floor, noise_floors=floors, route=route,
                          process_noise=process_noise_of(p), nuisances=nuisances, level_range=level_range_of(p))


class Diagnoser:
    """A reusable diagnoser for station loops and audits.

    It loads its profile once and caches what depends only on the protocol's shape
    (the sensitivity matrix).  Safe to use from several threads: the cache is
    guarded by a lock and each diagnosis builds its own programs.

    Parameters
    ----------
    profile : str, path, Profile, a list of them, or a ProfileSelector — "auto" (default:
        each record's ``system`` chooses a built-in profile), a built-in name, a TOML file,
        or several candidates for automatic selection (:mod:`faultiso.verdict.selection`)
    route : str — "gram" (fast, default) or "cvxpy" (the reference formulation)
    cache_size : int — protocol shapes kept
    force_profile : bool — diagnose with the one given profile even when its mechanization
        contradicts the record's (the report says so)

    Attributes
    ----------
    profile : Profile or None — the one profile given; None under automatic selection
    selector : ProfileSelector — what chooses each record's profile
    """

    def __init__(self, profile="auto", *, route: str = "gram", cache_size: int = 64, force_profile: bool = False):
        from faultiso.verdict.selection import ProfileSelector

        if route not in ("gram", "cvxpy"):
            raise ValueError(f"The 'route' parameter of Diagnoser must be 'gram' or 'cvxpy'. Got {route!r} instead.")
        self.selector = (profile if isinstance(profile, ProfileSelector)
                         else ProfileSelector(profile, force=force_profile))
        self.profile = self.selector.fixed
        self.route = route
        self._cache: dict = {}
        self._lock = threading.Lock()
        self._cache_size = cache_size

    def __repr__(self) -> str:
        return f"<Diagnoser profile={self.selector.describe()} route={self.route}>"

    def warm_up(self) -> Diagnoser:
        """Import the engine and compile its numba kernels now; returns the Diagnoser.

        The first diagnosis in a process otherwise pays for both: the kernels' compilation
        once after an install (a few seconds; numba caches it on disk), loading them and
        the solvers in every later process (~0.3 s).  Audit workers call this before
        they take a record, so that a per-record time limit measures the diagnosis.
        """
        import faultiso.estimate.engine  # noqa: F401 - the engine and its solvers
        from faultiso.estimate.kernels import compile_kernels

        compile_kernels()
        return self

    def sensitivity(self, protocol, channels, profile=None):
        """The sensitivity matrix of ``protocol`` under ``profile`` (default: the one given), cached by
        protocol shape."""
        from faultiso.model.sensitivity import sensitivity_matrix

        profile = profile if profile is not None else self.profile
        # The profile's whole fit: judged parameters, then the nuisance families and the
        # turn-on copies it keeps (Profile.fit_parameters).
        params = profile.fit_parameters(protocol)
        key = (protocol.shape_key(), protocol.mechanization, params, tuple(channels))
        with self._lock:
            hit = self._cache.get(key)
        if hit is not None:
            return hit
        sens = sensitivity_matrix(protocol, params, tuple(channels))
        with self._lock:
            if len(self._cache) >= self._cache_size:
                self._cache.pop(next(iter(self._cache)))
            self._cache[key] = sens
        return sens

    def diagnose(self, record, **options) -> Diagnosis:
        """Diagnose one record (a path, a DataFrame in the canonical schema, or a Record).

        Options: ``lat_deg`` (overrides the record's latitude), ``warmup_s``, ``drop_invalid``
        (passed to the reader for paths and DataFrames).
        """
        from faultiso._threads import single_blas_thread

        with single_blas_thread():
            return self._diagnose(record, **options)

    def _diagnose(self, record, **options) -> Diagnosis:
        from faultiso.model.identifiability import separation_advice
        from faultiso.records import Record, read_records

        if not isinstance(record, Record):
            read_opts = {k: options.pop(k) for k in ("lat_deg", "warmup_s", "drop_invalid") if k in options}
            records = list(read_records(record, **read_opts))
            if len(records) != 1:
                src = record if isinstance(record, str) else getattr(record, "name", "the input")
                raise RecordError(
                    f"{src}: expected one record, found {len(records)} (identities "
                    + ", ".join(str(r.identity) for r in records[:5])
                    + "). Diagnose each with read_records(...) and Diagnoser.diagnose, or use faultiso audit.",
                    code="several_records", file=str(src) if isinstance(src, str) else None)
            record = records[0]
        elif options.get("lat_deg") is not None:
            raise ValueError("lat_deg applies when reading a record; pass it to read_records for a Record")
        if options:
            raise TypeError(f"unknown options: {', '.join(sorted(options))}")
        choice = self.selector.choose(record)   # the record's profile, or a RecordError (issue 13 §4)
        profile = choice.profile
        protocol = record.protocol
        if (profile.mechanization == "platform" and getattr(profile, "platform_azimuth", None) == "free"
                and any(p.platform_azimuth_deg is None for r in protocol.runs for p in r.positions)):
            raise RecordError(
                f"{record.source or 'record'}: profile {profile.name!r} is for a free-azimuth platform, "
                "but the record has no platform_azimuth_deg column; expected the platform azimuth of every "
                "sample [deg]. Add the column, or use a north-slaved profile.",
                code="missing_column", file=record.source, column="platform_azimuth_deg")
        if profile.mechanization != protocol.mechanization:   # only when forced (choice.how == "forced")
            protocol = type(protocol)(protocol.lat_deg, protocol.runs, protocol.alt_m, profile.mechanization)
        channels = tuple(c for c in profile.channels if c in record.channels)
        if not any(c in VELOCITY for c in channels):
            raise RecordError(f"{record.source or 'record'}: no velocity channel (vn_mps, ve_mps) to diagnose; "
                              "add the velocity outputs", code="missing_column", file=record.source)
        y = record.observations(channels)
        sens = self.sensitivity(protocol, channels, profile)
        settings = engine_settings(profile, sens.parameters, self.route)
        res = run_engine(sens, y, settings)
        advice = ()
        if res.analysis.groups or res.analysis.unobservable:
            # The scales of the fit: tolerances, and the bounds of the nuisances.
            advice = separation_advice(sens, res.analysis, dict(settings.tolerances),
                                       float(np.median(res.sigma_rows)))
        meta = {"unit_id": record.unit_id, "serial": record.serial, "test_date": record.test_date,
                "system": record.system}
        data = assemble(res, sens, meta, profile, advice, record.sha256)
        data["provenance"]["profile_selection"] = choice.to_dict()
        if choice.how == "forced":
            data["notes"].append(f"The profile was forced: {choice.reason}.")
        # Plausibility (faultiso.records.plausibility): what the record carries and what the
        # measured noise shows turn any verdict into INCONCLUSIVE, each with a numbered note.
        from faultiso.records.plausibility import apply_findings, noise_findings

        datasheet = getattr(profile, "noise", None)
        findings = list(record.plausibility) + noise_findings(
            res.noise, sens.protocol.runs, datasheet.accel_vrw_mps_rts if datasheet is not None else None)
        data = apply_findings(data, findings)
        return Diagnosis(data=data, engine=res, record=record)


_DEFAULT_DIAGNOSERS: dict = {}
_DEFAULT_LOCK = threading.Lock()


def diagnose(record, profile="auto", **options) -> Diagnosis:
    """Diagnose one record with a tolerance profile.

    Parameters
    ----------
    record : str, Path, DataFrame or Record — the test record, in the canonical schema
    profile : str, Path, Profile or a list of them — "auto" (default: the record's
        ``system`` chooses "totem3000" or "ikw8"), a built-in name, a user TOML profile, or
        candidates for automatic selection (:mod:`faultiso.verdict.selection`)
    **options : ``lat_deg``, ``warmup_s``, ``drop_invalid``, ``route`` ("gram" or "cvxpy"),
        ``force_profile`` (diagnose with the given profile even when its mechanization
        contradicts the record's)

    Returns
    -------
    Diagnosis

    Raises
    ------
    RecordError
        ``profile_not_chosen`` when no profile serves the record's system, and
        ``profile_mechanization_mismatch`` when the profile's mechanization contradicts
        the record's (see :mod:`faultiso.verdict.selection`).
    """
    import os

    route = options.pop("route", "gram")
    force = bool(options.pop("force_profile", False))
    specs = list(profile) if isinstance(profile, (list, tuple)) else [profile]

    def key_of(spec):
        if hasattr(spec, "sha256"):
            return (spec.sha256,)
        # A profile file edited between calls is reloaded: the key holds its mtime.
        path = str(spec)
        return (path, os.path.getmtime(path) if os.path.exists(path) else None)

    key = (tuple(key_of(s) for s in specs), route, force)
    with _DEFAULT_LOCK:
        d = _DEFAULT_DIAGNOSERS.get(key)
        if d is None:
            d = Diagnoser(profile, route=route, force_profile=force)
            _DEFAULT_DIAGNOSERS[key] = d
    return d.diagnose(record, **options)

