"""Fixtures shared by the test files."""

from __future__ import annotations

import pytest

from scenarios.linear import LinearScenario, load_linear_scenario


@pytest.fixture(scope="module")
def paper() -> LinearScenario:
    """The paper's Section 4 example, as its preset gives it (read once per test file)."""
    return load_linear_scenario("paper")
