"""Shared fixtures: the table FMU is built once per test session."""

from __future__ import annotations

import os

import pytest

# The profile OCPs' compiled-solver cache (ratetable.profiles.ocp_cache) would start, for every problem
# structure the suite solves, a detached gcc compile of tens of seconds that takes a core and ~300 MB while
# the tests go on (and writes into the user's cache).  The suite solves them in CasADi's virtual machine
# instead, which gives the same bits (tests/profiles/test_ocp_cache.py compares them and sets its own modes);
# an explicit setting in the environment wins.
os.environ.setdefault("RATETABLE_OCP_COMPILE", "off")


@pytest.fixture(scope="session")
def table_fmu(tmp_path_factory):
    """Path of a freshly built table FMU (built by the real pipeline)."""
    from ratetable.compiler.build import build_fmu

    out = tmp_path_factory.mktemp("fmu") / "RateTable.fmu"
    return build_fmu(out).path
