"""Test-wide fixtures."""

from __future__ import annotations

import pytest

SIGNING_ENV = "MISSION_SIGNING_KEY"  # read by mission upload / run / sim (link/sim/app.py)


@pytest.fixture(autouse=True)
def _no_signing_key_from_the_developer(monkeypatch: pytest.MonkeyPatch) -> None:
    """A developer with $MISSION_SIGNING_KEY exported would get a signing `mission sim` (the
    simulators inherit the environment) and every unsigned test link would fail; a test that
    wants the variable sets it itself (monkeypatch.setenv)."""
    monkeypatch.delenv(SIGNING_ENV, raising=False)
