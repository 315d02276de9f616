"""Fixtures for the fleet-audit tests (helpers live in fleet_helpers.py).

The fleets are written once per test session (and xdist worker) into a
temporary folder; tests audit them into their own ``tmp_path``.
"""

from __future__ import annotations

import pytest
from fleet_helpers import plan_fleet, write_fleet, write_malformed


@pytest.fixture(scope="session")
def small_fleet(tmp_path_factory):
    """3 installations × 3 yearly tests (one wearing fast) in fleet_<year>.csv.gz, plus malformed/ (3 files)."""
    root = tmp_path_factory.mktemp("small_fleet")
    tests = plan_fleet(n_units=3, n_tests=3, seed=11)
    write_fleet(root / "in", tests)
    write_malformed(root / "in" / "malformed", tests[0])
    return root / "in"


@pytest.fixture(scope="session")
def valid_fleet(tmp_path_factory):
    """The same kind of fleet with no malformed record: 2 installations × 3 tests."""
    root = tmp_path_factory.mktemp("valid_fleet")
    write_fleet(root / "in", plan_fleet(n_units=2, n_tests=3, seed=5))
    return root / "in"


@pytest.fixture(scope="session")
def rich_fleet(tmp_path_factory):
    """Multi-test units, a serial change, copies, a duplicate identity, malformed files, a reset event."""
    from fleet_helpers import write_rich_fleet

    return write_rich_fleet(tmp_path_factory.mktemp("rich_fleet"))
