"""The fleet summary: verdict rates by parameter, system and year; worst units; weak spots.

Everything here is computed from ``results.parquet`` and ``trends.parquet`` (as
DataFrames), so the summary of a resumed audit equals that of an uninterrupted one.

Definitions (docs/fleet.md):

- a record's verdict is PASS, FAIL, INCONCLUSIVE, or INVALID when it has no
  diagnosis (invalid input, a crashed worker, a time-out); rates by system and by
  year are shares of all records of that system or year;
- by parameter, among the valid records: ``fail_rate`` is the share of records
  whose verdict is FAIL and one of whose findings names the parameter (directly,
  or through its ambiguity group); ``inconclusive_rate`` the share of records
  whose verdict is INCONCLUSIVE and in which the parameter is named by a finding or
  ``undetermined``; ``out_of_tolerance_rate`` the share with status
  ``out_of_tolerance``; ``undetermined_rate`` the share with status
  ``undetermined`` (``undetermined_in_group_rate``: because the parameter is an
  ambiguity-group member, which only a different protocol can resolve).
  INVALID is a property of a record, not of a parameter: its rate by parameter
  is the overall INVALID rate;
- worst units: per (unit_id, serial), the number of FAIL verdicts and the
  severity of its latest valid test, max |estimate| / tolerance over its
  parameters and |combination| / limit over its groups.
"""

from __future__ import annotations

import heapq
import json
import math

import pandas as pd

VERDICTS = ("PASS", "FAIL", "INCONCLUSIVE", "INVALID")
#: Rows of the worst-units table.
WORST_UNITS = 15


def _rate(k: int, n: int) -> float | None:
    return k / n if n else None


def _verdict_table(results, by: str) -> list[dict]:
    rows = []
    keys = pd.Series([("unknown" if v is None or v != v else str(v)) for v in results[by]], index=results.index)
    for value in sorted(set(keys)):
        sub = results[keys == value]
        n = len(sub)
        counts = {v: int((sub["verdict"] == v).sum()) for v in VERDICTS}
        rows.append({by: value, "records": n, **counts,
                     **{f"{v.lower()}_rate": _rate(counts[v], n) for v in ("FAIL", "INCONCLUSIVE", "INVALID")}})
    return rows


def _parameters(results) -> list[str]:
    from faultiso.fleet.results import parameters_of

    return parameters_of(list(results.columns))


def _groups(results) -> list[str]:
    from faultiso.fleet.results import groups_of

    return groups_of(list(results.columns))


def fleet_summary(results, trends, *, profile, horizon_days: float, findings=None) -> dict:
    """The summary tables as a JSON-ready dict (written to summary.json and shown in audit.html).

    ``findings`` : iterable of str or None, optional — the ``findings`` column, row by row in
    the order of ``results`` (the audit streams it from results.parquet, so that the table it
    holds need not carry the findings' text); None takes ``results["findings"]``.
    """
    n = len(results)
    counts = {v: int((results["verdict"] == v).sum()) for v in VERDICTS}
    params = _parameters(results)
    groups = _groups(results)
    # the valid records, with only the columns read below (a row filter copies what it is given)
    wanted = ["unit_id", "serial", "test_date", "record_key", "verdict"]
    wanted += [f"{p}_{x}" for p in params for x in ("estimate", "status")]
    wanted += [f"{g}_{x}" for g in groups for x in ("estimate", "limit")]
    valid = results.loc[results["verdict"] != "INVALID", [c for c in wanted if c in results.columns]]
    nv = len(valid)
    members = {}
    for g in groups:
        for m in g.split("+"):
            members.setdefault(m, g)

    named = {p: 0 for p in params}
    named_inconclusive = {p: 0 for p in params}
    is_valid = (results["verdict"] != "INVALID").to_numpy()
    texts = results["findings"] if findings is None else findings
    valid_texts = (text for text, ok in zip(texts, is_valid, strict=True) if ok)
    for verdict, text, statuses in zip(valid["verdict"], valid_texts,
                                       zip(*[valid[f"{p}_status"] for p in params], strict=True) if params
                                       else [() for _ in range(nv)], strict=True):
        cands = set()
        for f in json.loads(text or "[]"):
            cands.update(f.get("candidates", []))
        for p, status in zip(params, statuses, strict=True):
            hit = p in cands or members.get(p) in cands
            if verdict == "FAIL" and hit:
                named[p] += 1
            if verdict == "INCONCLUSIVE" and (hit or status == "undetermined"):
                named_inconclusive[p] += 1

    invalid_rate = _rate(counts["INVALID"], n)
    by_parameter = []
    for p in params:
        st = valid[f"{p}_status"]
        out = int((st == "out_of_tolerance").sum())
        und = int((st == "undetermined").sum())
        in_group = int(((st == "undetermined") & valid[f"{p}_estimate"].isna() & (p in members)).sum())
        by_parameter.append({
            "parameter": p, "valid_records": nv, "tested": int((st != "not_observable").sum()),
            "not_observable": int((st == "not_observable").sum()),
            "out_of_tolerance": out, "out_of_tolerance_rate": _rate(out, nv),
            "named_in_fail": named[p], "fail_rate": _rate(named[p], nv),
            "inconclusive_rate": _rate(named_inconclusive[p], nv), "invalid_rate": invalid_rate,
            "undetermined": und, "undetermined_rate": _rate(und, nv),
            "undetermined_in_group_rate": _rate(in_group, nv), "group": members.get(p),
        })
    most_undetermined = sorted((r for r in by_parameter if r["undetermined"]),
                               key=lambda r: (-r["undetermined"], r["parameter"]))

    # the year as a two-column frame of its own: copying the whole results table for it costs a table
    years = pd.DataFrame({"verdict": results["verdict"], "year": pd.Series(
        [str(d.year) if d is not None and d == d else None for d in results["test_date"]],
        index=results.index, dtype=object)})
    by_system = _verdict_table(results[["verdict", "system"]], "system")
    by_year = _verdict_table(years, "year")
    del years

    worst = _worst_units(valid, params, groups, profile)
    invalid = [{"source_file": r["source_file"], "source_row": _int(r["source_row"]),
                "unit_id": r["unit_id"], "test_date": str(r["test_date"]) if r["test_date"] is not None else None,
                "error_code": r["error_code"], "error": r["error"]}
               for r in results[results["verdict"] == "INVALID"].to_dict("records")]
    duplicates = [{"record_key": r["record_key"], "source_file": r["source_file"], "unit_id": r["unit_id"],
                   "serial": r["serial"], "test_date": str(r["test_date"]), "duplicate": r["duplicate"]}
                  for r in results[results["duplicate"].fillna("") != ""].to_dict("records")]
    flagged = []
    if len(trends):
        for r in trends[trends["flagged"]].to_dict("records"):
            flagged.append({k: _jsonable(r[k]) for k in (
                "unit_id", "serial", "quantity", "unit", "n_tests", "last_test", "level_last", "wear_rate_per_year",
                "wear_rate_lo", "wear_rate_hi", "projected_crossing", "earliest_crossing", "crossed")})
        flagged.sort(key=lambda r: (str(r["projected_crossing"]), r["unit_id"], r["quantity"]))
    return {
        "schema": "faultiso.audit.summary/1",
        "profile": profile.name, "profile_sha256": profile.sha256, "horizon_days": horizon_days,
        "records": n, "valid_records": nv, "units": int(results[["unit_id", "serial"]].drop_duplicates().dropna(
            subset=["unit_id"]).shape[0]),
        "counts": counts, "rates": {f"{v.lower()}_rate": _rate(counts[v], n) for v in VERDICTS},
        "by_parameter": by_parameter, "by_system": by_system, "by_year": by_year,
        "most_undetermined": [{"parameter": r["parameter"], "undetermined_rate": r["undetermined_rate"],
                               "undetermined_in_group_rate": r["undetermined_in_group_rate"], "group": r["group"]}
                              for r in most_undetermined],
        "worst_units": worst, "invalid": invalid, "duplicates": duplicates, "flagged": flagged,
        "flagged_units": len({(f["unit_id"], f["serial"]) for f in flagged}),
    }


def _int(v):
    try:
        return None if v is None or (isinstance(v, float) and math.isnan(v)) else int(v)
    except (TypeError, ValueError):
        return None


def _jsonable(v):
    if v is None:
        return None
    if isinstance(v, float):
        return None if math.isnan(v) else v
    if hasattr(v, "isoformat"):
        return v.isoformat()
    if hasattr(v, "item"):
        return v.item()
    return v


def _worst_units(valid, params: list[str], groups: list[str], profile) -> list[dict]:
    if valid.empty:
        return []
    tol = {p: profile.tolerance_of(p) for p in params}
    # only the columns read here: sorting copies what it is given
    cols = ["unit_id", "serial", "test_date", "record_key", "verdict"]
    cols += [f"{p}_estimate" for p in params] + [f"{g}_{x}" for g in groups for x in ("estimate", "limit")]
    df = valid[[c for c in cols if c in valid.columns]]
    df = df.assign(_serial=df["serial"].fillna(""))
    df = df.sort_values(["unit_id", "_serial", "test_date", "record_key"], kind="mergesort")
    rows = (_unit_row(unit, serial, sub, params, groups, tol)
            for (unit, serial), sub in df.groupby(["unit_id", "_serial"], sort=True))
    # the first rows of the sorted list, without a row per unit held (nsmallest sorts stably)
    return heapq.nsmallest(WORST_UNITS, rows, key=lambda r: (-r["fail"], -r["severity"], r["unit_id"]))


def _unit_row(unit, serial, sub, params: list[str], groups: list[str], tol: dict) -> dict:
    """One unit's worst-units row: its FAIL and INCONCLUSIVE counts, and its latest test's severity."""
    last = sub.iloc[-1]
    sev, worst = 0.0, None
    for p in params:
        est = last.get(f"{p}_estimate")
        if est is None or not math.isfinite(est):
            continue
        t = tol[p]
        if t and abs(est) / t > sev:
            sev, worst = abs(est) / t, p
    for g in groups:
        est, lim = last.get(f"{g}_estimate"), last.get(f"{g}_limit")
        if est is None or lim is None or not (math.isfinite(est) and math.isfinite(lim)) or lim <= 0:
            continue
        if abs(est) / lim > sev:
            sev, worst = abs(est) / lim, g
    return {"unit_id": unit, "serial": serial or None, "tests": len(sub),
            "fail": int((sub["verdict"] == "FAIL").sum()),
            "inconclusive": int((sub["verdict"] == "INCONCLUSIVE").sum()),
            "last_test": str(last["test_date"]), "last_verdict": last["verdict"],
            "severity": sev, "worst_quantity": worst}


__all__ = ["fleet_summary"]
