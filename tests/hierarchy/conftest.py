"""Fixtures of the macro tests: the simulator tests' hand-built-state helpers (see macro_helpers)."""

from __future__ import annotations

import pytest
from macro_helpers import build_state, run_transition


@pytest.fixture(scope="session")
def make_state():
    return build_state


@pytest.fixture(scope="session")
def step_state():
    return run_transition
