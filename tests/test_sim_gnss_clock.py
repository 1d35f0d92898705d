"""GNSS noise and dropouts; the simulated clock and a peer's view of it."""

from __future__ import annotations

import numpy as np
import pytest
from _peer_clock import PeerClock

from link.sim.clock import SimClock
from link.sim.gnss import NO_FIX, RTK_FIXED, Gnss, GnssConfig


def _run(cfg: GnssConfig, seconds: float, dt: float = 0.1):
    g = Gnss(cfg)
    fixes = [g.update(i * dt, 3.0, 4.0) for i in range(1, int(seconds / dt) + 1)]
    return g, fixes


@pytest.mark.parametrize("tau", [0.0, 2.0])
def test_noise_has_the_configured_sigma(tau: float) -> None:
    _, fixes = _run(GnssConfig(sigma_m=0.02, tau_s=tau, seed=3), 4000.0)
    ex = np.array([f.x - 3.0 for f in fixes])
    ey = np.array([f.y - 4.0 for f in fixes])
    assert np.std(ex) == pytest.approx(0.02, rel=0.15)
    assert np.std(ey) == pytest.approx(0.02, rel=0.15)
    assert abs(np.mean(ex)) < 0.005
    lag1 = np.corrcoef(ex[:-1], ex[1:])[0, 1]
    assert lag1 == pytest.approx(np.exp(-0.1 / tau) if tau else 0.0, abs=0.05)
    assert all(f.fix_type == RTK_FIXED for f in fixes)


def test_dropouts_last_their_duration_and_repeat_with_the_seed() -> None:
    cfg = GnssConfig(sigma_m=0.02, dropout_rate_hz=0.05, dropout_duration_s=3.0, seed=7)
    g, fixes = _run(cfg, 2000.0)
    lost = np.array([f.fix_type == NO_FIX for f in fixes])
    assert g.dropouts > 20
    assert lost.mean() == pytest.approx(0.05 * 3.0 / (1 + 0.05 * 3.0), rel=0.35)
    runs = np.diff(np.flatnonzero(np.diff(np.r_[0, lost.astype(int), 0])))[::2]
    assert runs.max() <= 31  # 3 s at 0.1 s steps (merged dropouts never overlap here)
    _, again = _run(cfg, 2000.0)
    assert [(f.x, f.fix_type) for f in again][:500] == [(f.x, f.fix_type) for f in fixes][:500]
    assert all(np.isnan(f.x) for f in fixes if f.fix_type == NO_FIX)


class FakeWall:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_sim_clock_paces_and_slips() -> None:
    wall = FakeWall()
    c = SimClock(20.0, epoch_unix_s=1_700_000_000.0, wall=wall)
    assert c.now() == 0.0 and c.behind() == 0.0
    wall.t += 0.01  # 0.2 simulated seconds are due
    assert c.behind() == pytest.approx(0.2)
    c.advance(0.2)
    assert c.wall_delay(0.4) == pytest.approx(0.01)
    assert c.time_boot_ms() == 200
    assert c.time_unix_usec() == 1_700_000_000_200_000
    wall.t += 10.0  # the host stalled: 200 s due, the clock gives up all but max_lag
    assert c.behind() == pytest.approx(c.max_lag_s)
    assert c.slipped_s == pytest.approx(200.0 - c.max_lag_s)
    with pytest.raises(ValueError):
        c.advance(-1.0)


def test_peer_clock_follows_time_boot_ms() -> None:
    wall = FakeWall()
    p = PeerClock(rate=None, wall=wall)
    assert not p.synced and p.now() == 0.0
    p.observe(1000)
    wall.t += 1.0
    p.observe(21000)  # 20 s of sim time in 1 s of wall time
    assert p.estimated_rate() == pytest.approx(20.0)
    wall.t += 0.5
    assert p.now() == pytest.approx(31.0)
    fixed = PeerClock(rate=20.0, wall=wall)
    fixed.observe(5000)
    wall.t += 0.1
    assert fixed.now() == pytest.approx(7.0)
