"""Repository-wide checks: a light import, the console script, the top-level layout
and the README's Quick start (foundation issue §1)."""

from __future__ import annotations

import json
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import faultiso

REPO = Path(__file__).resolve().parents[1]

#: What the top level may hold (foundation issue §1): the five fixed entries, README,
#: LICENSE, CI, and tool config files.  Add a tool's config file here when one is added.
ALLOWED_TOP_LEVEL = {
    "pyproject.toml", "faultiso", "tests", "datasets", "docs",
    "README.md", "LICENSE", ".ci",
    # tool config files
    "mkdocs.yml", ".gitignore", ".gitattributes", ".editorconfig", ".pre-commit-config.yaml",
}

#: Build and tool by-products that .gitignore keeps out of the repository; they appear
#: in a working tree after `pip install .` or a test run, never in a clean clone.
BUILD_ARTIFACTS = re.compile(
    r"^(\.git|build|dist|site|\.venv|venv|__pycache__|\.pytest_cache|\.hypothesis|\.ruff_cache"
    r"|.*\.egg-info)$"
)


def _faultiso_script() -> str:
    """The ``faultiso`` console script of the environment running the tests."""
    beside_python = Path(sys.executable).with_name("faultiso")
    found = str(beside_python) if beside_python.exists() else shutil.which("faultiso")
    assert found, "the faultiso console script is not installed; run: pip install ."
    return found


def _run(args, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run(args, capture_output=True, text=True, timeout=120, cwd=REPO, **kwargs)


def test_import_is_light():
    code = (
        "import json, sys; import faultiso; "
        "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in "
        "('cvxpy', 'pandas', 'clarabel', 'scipy', 'matplotlib', 'pyarrow', 'numba'))))"
    )
    out = _run([sys.executable, "-c", code])
    assert out.returncode == 0, out.stderr
    heavy = json.loads(out.stdout)
    assert not [m for m in heavy if m.split(".")[0] in ("cvxpy", "pandas", "numba")], (
        f"`import faultiso` must not import cvxpy, pandas or numba; it imported {heavy}"
    )


def test_version_is_one_source():
    from faultiso._version import __version__

    assert faultiso.__version__ == __version__
    assert re.fullmatch(r"\d+\.\d+\.\d+(\S*)", __version__)


def test_console_script_version():
    out = _run([_faultiso_script(), "--version"])
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == f"faultiso {faultiso.__version__}"


def test_console_script_help():
    out = _run([_faultiso_script(), "--help"])
    assert out.returncode == 0, out.stderr
    assert "Usage" in out.stdout and "--version" in out.stdout
    assert "Traceback" not in out.stdout + out.stderr


def _top_level_entries() -> set[str]:
    if (REPO / ".git").exists() and shutil.which("git"):
        # What is committed, plus what `git add` would add (untracked, not ignored).
        listed = _run(["git", "ls-files", "--cached", "--others", "--exclude-standard", "-z"])
        assert listed.returncode == 0, listed.stderr
        return {p.split("/", 1)[0] for p in listed.stdout.split("\0") if p}
    return {p.name for p in REPO.iterdir() if not BUILD_ARTIFACTS.match(p.name)}


def test_top_level_holds_only_the_allowed_entries():
    entries = _top_level_entries()
    unexpected = sorted(entries - ALLOWED_TOP_LEVEL)
    assert not unexpected, (
        f"the top level of the repository may hold only {sorted(ALLOWED_TOP_LEVEL)}; "
        f"found also {unexpected}. Move them under faultiso/, tests/, datasets/ or docs/."
    )
    for required in ("pyproject.toml", "faultiso", "tests", "datasets", "docs", "README.md", "LICENSE", ".ci"):
        assert (REPO / required).exists(), f"{required} is missing from the top level"


def _quick_start_commands() -> list[str]:
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    sections = re.findall(r"^## +(.+)$", readme, flags=re.M)
    assert sections and sections[0].strip().lower() == "quick start", (
        f"README.md must open with a '## Quick start' section; its first section is {sections[:1]}"
    )
    body = readme.split(sections[0], 1)[1].split("\n## ", 1)[0]
    block = re.search(r"^```[^\n]*\n(.*?)^```", body, flags=re.M | re.S)
    assert block, "the Quick start has no fenced code block"
    return [ln.strip() for ln in block.group(1).splitlines() if ln.strip() and not ln.strip().startswith("#")]


def test_readme_quick_start_has_exactly_two_commands():
    commands = _quick_start_commands()
    assert len(commands) == 2, f"the Quick start must hold exactly two commands; it holds {commands}"
    main, tests = commands
    assert re.fullmatch(r"pip install \. && faultiso \S.*", main), main
    assert tests == "pip install '.[test]' && pytest", tests


def test_readme_main_command_runs():
    """The part of the first Quick start command after ``pip install . &&`` runs: it
    exits with a verdict (0 PASS, 1 FAIL, 4 INCONCLUSIVE), not a usage, input or internal error."""
    main = _quick_start_commands()[0]
    args = shlex.split(main.split("&&", 1)[1])
    assert args[0] == "faultiso"
    out = _run([_faultiso_script(), *args[1:]])
    assert out.returncode in (0, 1, 4), (
        f"the README's main command `{' '.join(args)}` exited with {out.returncode}:\n"
        f"{out.stdout[-2000:]}\n{out.stderr[-2000:]}"
    )
    assert "Traceback" not in out.stderr


@pytest.mark.parametrize("entry", ["datasets", "tests", "docs"])
def test_fixed_directories_exist_in_a_clean_clone(entry):
    """An empty directory is not kept by git; each fixed directory must hold a tracked file."""
    if not (REPO / ".git").exists() or not shutil.which("git"):
        pytest.skip("not a git checkout")
    listed = _run(["git", "ls-files", "--", entry])
    assert listed.stdout.strip(), f"{entry}/ holds no committed file, so a clean clone lacks it"
