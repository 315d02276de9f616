"""What a station script expects of `faultiso diagnose` (issue 13 §4 and §5), through a real subprocess:
the profile chosen by the record's system, -h, '-' for stdin and stdout, --quiet, several records with
the worst exit status, and plain usage errors."""

from __future__ import annotations

import json
import subprocess
import sys

import pandas as pd
import pytest
from cli_helpers import CLI_CODE, DEMO, REPO, assert_clean_failure, assert_valid_diagnosis, run_cli

from faultiso.cli._common import EXIT_SEVERITY, worst_exit

HEALTHY = REPO / "datasets" / "totem3000" / "healthy.csv"
IKW8 = REPO / "datasets" / "ikw8" / "healthy_north_slaved.csv"
# Its gyro X interval, widened by the inseparable gyro X→Z misalignment, reaches past the
# tolerance: INCONCLUSIVE (tests/verdict/test_diagnosis.py::test_shipped_records_validate_and_match_truth).
UNCERTIFIED = REPO / "datasets" / "totem3000" / "tilted.csv"


def test_worst_exit_orders_70_3_1_4_0():
    assert EXIT_SEVERITY == (70, 3, 1, 4, 0)
    assert worst_exit([0, 4]) == 4 and worst_exit([4, 1, 0]) == 1 and worst_exit([1, 3]) == 3
    assert worst_exit([3, 70, 0]) == 70 and worst_exit([]) == 0
    with pytest.raises(ValueError, match=r"\[2\] are not exit statuses of a diagnosis"):
        worst_exit([0, 2])


def test_several_records_one_json_object_per_line_and_the_worst_status():
    """PASS, FAIL and INCONCLUSIVE records in one process: three JSON lines, exit 1 (FAIL outranks
    INCONCLUSIVE), each record with its own profile, and --quiet leaves stderr empty."""
    res = run_cli("diagnose", HEALTHY, DEMO, IKW8, UNCERTIFIED, "--format", "json", "--quiet")
    assert res.returncode == 1, res.stderr
    assert res.stderr == ""
    objs = [json.loads(line) for line in res.stdout.splitlines()]
    for obj in objs:
        assert_valid_diagnosis(obj)
    assert [o["verdict"] for o in objs] == ["PASS", "FAIL", "PASS", "INCONCLUSIVE"]
    assert [o["provenance"]["profile"] for o in objs] == ["totem3000", "totem3000", "ikw8", "totem3000"]
    assert [o["provenance"]["profile_selection"]["how"] for o in objs] == ["auto"] * 4


def test_an_invalid_record_among_good_ones_exits_3_and_the_others_are_reported(tmp_path):
    res = run_cli("diagnose", DEMO, tmp_path / "missing.csv", "--format", "json")
    assert res.returncode == 3, res.stderr
    first, second = (json.loads(line) for line in res.stdout.splitlines())
    assert first["verdict"] == "FAIL" and second["schema"] == "faultiso.error/1"
    assert second["code"] == "file_not_found"
    assert "verdict: FAIL" in res.stderr and "Traceback" not in res.stderr


def test_stdin_and_stdout_dashes():
    full_env = {"PYTHONPATH": str(REPO), "COLUMNS": "120", "PATH": ""}
    with open(DEMO, "rb") as fh:
        res = subprocess.run([sys.executable, "-c", CLI_CODE, "diagnose", "-", "-o", "-", "-q"], stdin=fh,
                             capture_output=True, text=True, timeout=300, cwd=REPO, env=full_env)
    assert res.returncode == 1, res.stderr
    assert res.stdout.startswith("FAIL  unit 3501/INS1") and res.stderr == ""


def test_an_error_in_a_stdin_record_names_stdin(tmp_path):
    bad = tmp_path / "short.csv"
    pd.read_csv(DEMO).head(3).to_csv(bad, index=False)
    with open(bad, "rb") as fh:
        res = subprocess.run([sys.executable, "-c", CLI_CODE, "diagnose", "-"], stdin=fh, capture_output=True,
                             text=True, timeout=300, cwd=REPO, env={"PYTHONPATH": str(REPO), "PATH": ""})
    assert_clean_failure(res, 3)
    assert "<stdin> row " in res.stderr and "faultiso-stdin-" not in res.stderr


def test_dash_h_is_help():
    for args in (("-h",), ("diagnose", "-h"), ("bench", "cli", "-h")):
        res = run_cli(*args)
        assert res.returncode == 0 and res.stdout.startswith("Usage: faultiso"), (args, res.stderr)


@pytest.mark.parametrize(("args", "says"), [
    (("--format", "xml"), "Invalid value for '--format': 'xml' is not one of 'text', 'json', 'html', 'junit', "
                          "'atml'."),
    (("--force-profile",), "--force-profile needs one profile named with --profile NAME|PATH"),
    ((str(HEALTHY), "--format", "html"), "--format html writes one document per record"),
    (("-", "-"), "'-' (standard input) can be given once"),
])
def test_plain_usage_errors(args, says):
    res = run_cli("diagnose", DEMO, *args)
    assert_clean_failure(res, 2)
    assert says in res.stderr and "Value error" not in res.stderr


def test_a_platform_record_gets_its_own_profile_and_a_contradiction_is_refused():
    auto = run_cli("diagnose", IKW8)
    assert auto.returncode == 0, auto.stderr
    assert "profile ikw8 (chosen by its system)" in auto.stderr and "(profile ikw8)" in auto.stdout
    refused = run_cli("diagnose", IKW8, "--profile", "totem3000")
    assert_clean_failure(refused, 3)
    assert "error [profile_mechanization_mismatch]" in refused.stderr
    assert "profile 'totem3000' is for a strapdown unit, but the record is a platform record" in refused.stderr
    forced = run_cli("diagnose", IKW8, "--profile", "totem3000", "--force-profile")
    assert forced.returncode in (0, 1, 4), forced.stderr
    assert "The profile was forced: profile totem3000 (strapdown) was forced on a platform record" in forced.stdout


def test_a_record_without_system_lists_the_profiles(tmp_path):
    path = tmp_path / "nosystem.csv"
    pd.read_csv(DEMO).drop(columns=["system"]).to_csv(path, index=False)
    res = run_cli("diagnose", path)
    assert_clean_failure(res, 3)
    assert "error [profile_not_chosen]" in res.stderr
    assert "Profiles: totem3000 (strapdown, systems: TOTEM-3000); ikw8 (platform, systems: IKW-8)" in res.stderr
    assert "Choose one with --profile NAME|PATH" in res.stderr
