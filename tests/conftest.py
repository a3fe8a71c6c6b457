"""Shared fixtures: every named arm is loaded at most once per test session.

The cached arms are shared by all tests: a test must not mutate them (use ``arm.copy()`` or build a new
``RigidArm(arm.model, ...)`` instead).
"""

from __future__ import annotations

import functools

import pytest

import flexarm as fa
from flexarm.flexjoint import thesis
from flexarm.sim import _native
from flexarm.trajectories import cartesian_square


@functools.cache
def _load(name: str) -> fa.RigidArm:
    return fa.load(name)


@pytest.fixture(scope="session")
def get_arm():
    """``get_arm(name)`` -> the session's cached ``fa.load(name)``."""
    return _load


@pytest.fixture(scope="module")
def scara():
    """The thesis SCARA of Table 2.2 (a fresh plant per test module)."""
    return thesis.scara2()


@pytest.fixture(scope="module")
def square():
    """The literal 5.7 square (one lap)."""
    return cartesian_square(profile="literal")


@pytest.fixture(scope="module")
def lib():
    """The compiled plant step's library (the test is skipped where it cannot be built or is disabled)."""
    lib = _native.library() if _native.enabled() else None
    if lib is None:
        pytest.skip("native plant step unavailable (no compiler/headers, or FLEXARM_NATIVE=0)")
    return lib
