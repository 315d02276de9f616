"""docs/benchmarks.md is generated: it must equal the page rendered from the saved results."""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import pytest

from faultiso.bench.page import render_page

DOCS = Path(__file__).resolve().parents[2] / "docs"


def _load(path: Path):
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rt", encoding="utf-8") as fh:
        return json.load(fh)


def test_benchmarks_page_is_generated_from_the_saved_results():
    acc, spd, page = DOCS / "benchmarks" / "accuracy.json.gz", DOCS / "benchmarks" / "speed.json", \
        DOCS / "benchmarks.md"
    if not (acc.exists() and spd.exists() and page.exists()):
        pytest.skip("benchmark results not saved in this checkout")
    audit, cli = DOCS / "benchmarks" / "audit.json", DOCS / "benchmarks" / "cli.json"
    limits = DOCS / "benchmarks" / "limits.json"
    extra = [DOCS / "benchmarks" / "accuracy_white.json.gz", DOCS / "benchmarks" / "realistic_nuisances_off.json.gz"]
    realistic = DOCS / "benchmarks" / "realistic.json.gz"
    design = DOCS / "benchmarks" / "design.json"
    worst = DOCS / "benchmarks" / "worst.json"
    expected = render_page(_load(acc), _load(spd), audit_raw=_load(audit) if audit.exists() else None,
                           cli_raw=_load(cli) if cli.exists() else None,
                           limits_raw=_load(limits) if limits.exists() else None,
                           extra_accuracy=[_load(p) for p in extra if p.exists()],
                           realistic_raw=_load(realistic) if realistic.exists() else None,
                           design_raw=_load(design) if design.exists() else None,
                           worst_raw=_load(worst) if worst.exists() else None)
    assert page.read_text(encoding="utf-8") == expected, (
        "docs/benchmarks.md differs from the page its saved results render; regenerate it with "
        "'faultiso bench page docs/benchmarks/accuracy.json.gz docs/benchmarks/speed.json "
        "docs/benchmarks/audit.json --cli docs/benchmarks/cli.json --limits docs/benchmarks/limits.json "
        "--accuracy docs/benchmarks/accuracy_white.json.gz --accuracy docs/benchmarks/realistic_nuisances_off.json.gz "
        "--realistic docs/benchmarks/realistic.json.gz --design docs/benchmarks/design.json "
        "--worst docs/benchmarks/worst.json -o docs/benchmarks.md'")


def test_audit_section_states_the_fleet_targets():
    rows = [{"engine": "local", "workers": w, "null_diagnosis": False, "records": 100, "diagnosed": 100,
             "diagnosed_per_s": v, "wall_s": 1.0, "end_to_end_per_s": v, "peak_rss_mib": 600,
             "peak_parent_rss_mib": 300, "load_before": [1.0, 1.0, 1.0], "load_after": [1.0, 1.0, 1.0],
             "exit_code": 0} for w, v in ((1, 50.0), (2, 90.0))]
    raw = {"machine": "test machine", "date": "2026-12-14 00:00 UTC", "command": "faultiso bench audit",
           "rows": rows}
    text = render_page(None, None, audit_raw=raw)
    assert "| ≥ 80 records/s on 2 cores, local engine | 90.0 | PASS |" in text
    assert "| scaling 1 → 2 workers ≥ 1.7× | 1.80× | PASS |" in text
    assert "| peak memory ≤ 1 GB (1024 MiB) | 600 MiB | PASS |" in text


def test_audit_section_states_the_fixed_cost_ratios():
    from faultiso.fleet.bench import FLEET_TARGETS

    cases = {k: {"cpu_s": {"median": c, "max": c}, "wall_s": {"median": w, "max": w}, "values": [[c, w]]}
             for k, c, w in (("diagnose", 1.2, 2.0), ("audit", 9.0, 10.0), ("resume", 0.8, 1.0))}
    ratios = [{"figure": f, "wall_ratio": cases[c]["wall_s"]["median"] / 2.0, "target": t,
               "met": cases[c]["wall_s"]["median"] / 2.0 <= t} for f, (c, t) in FLEET_TARGETS.items()]
    raw = {"machine": "test machine", "date": "2026-12-17 00:00 UTC", "command": "faultiso bench audit", "rows": [],
           "fleet_ratios": {"fleet": "datasets/fleet", "record": "demo.csv", "repeat": 3, "cases": cases,
                            "ratios": ratios, "load": [1.0, 1.0, 1.0]}}
    text = render_page(None, None, audit_raw=raw)
    assert "| audit of the shipped fleet ÷ one diagnose | 5.00 | ≤ 4 | MISS |" in text
    assert "| resume with nothing to do ÷ one diagnose | 0.50 | ≤ 1.2 | PASS |" in text
