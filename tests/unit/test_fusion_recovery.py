"""Divergence recovery of the fusion core (issue 15 items 2, 5 and issue 22): re-anchoring
writes each covariance block where it belongs, a filter told a wrong state recovers from the
GNSS track, and a non-finite covariance re-initialises instead of crashing or publishing NaN."""
from __future__ import annotations

import math

import numpy as np

from mwcv_localization.core import simulate as S
from mwcv_localization.core.fusion import FusionOutput, LooseFusion
from mwcv_localization.core.ins import POS, VEL
from mwcv_localization.core.params import FusionParams

NS = 1_000_000_000


def _drive(seed=0, dur=40.0, vel_std=None, fix_std=0.01):
    traj = S.standstill_then_drive(heading_rad=-0.6, t_still_s=2.0, speed_mps=8.0,
                                   t_turn_s=14.0, turn_radps=0.12)
    return S.make_sim(traj, dur, np.random.default_rng(seed), fix_rate_hz=1.0,
                      fix_std_enu_m=(fix_std, fix_std, 2 * fix_std), vel_std_mps=vel_std)


def test_reanchor_puts_velocity_variances_on_the_velocity_rows():
    """Issue 15 item 5: ``P[v.axes, v.axes] = v.var`` wrote the GNSS velocity variances onto the
    position diagonal. Start 500 m off with a tiny P so every fix is rejected until the
    position is re-anchored; right after it the position block must be the fix covariance and
    the velocity block the GNSS velocity variances (both distinct, so a swap is seen)."""
    sim = _drive(vel_std=0.3, fix_std=0.05)
    p = FusionParams(zupt_enabled=False, nhc_enabled=False)
    fu = LooseFusion(p)
    nav = S.truth(sim.traj, 0.0)
    nav.lat_rad += 500.0 / 6.4e6
    fu.initialize(0, nav, np.diag([1e-4] * 3 + [1e-4] * 3 + [1e-6] * 3 + [1e-4] * 3 + [1e-8] * 3))
    seen = None
    # at equal stamps the velocity first (as the core's queue orders them)
    for t, kind, k in sorted(sim.events(), key=lambda e: (e[0], (0, 2, 1)[e[1]])):
        if t == 0.0:
            continue
        t_ns = int(round(t * NS))
        if kind == 0:
            fu.push_imu(t_ns, sim.omega_radps[k], sim.accel_mps2[k])
        elif kind == 1:
            fu.push_fix(t_ns, sim.fix_lat_deg[k], sim.fix_lon_deg[k], sim.fix_alt_m[k],
                        sim.fix_cov_enu_m2, cov_type=2)
        else:
            fu.push_velocity(t_ns, sim.vel_enu_mps[k], np.eye(3) * sim.vel_std_mps**2)
        before = fu.counters.reanchor
        fu.flush()  # process now: P seen right after the re-anchor
        if fu.counters.reanchor > before:
            seen = fu.P.copy()
            break
    assert seen is not None, "never re-anchored"
    pos_var = np.diag(seen[POS, POS])
    vel_var = np.diag(seen[VEL, VEL])
    np.testing.assert_allclose(pos_var, np.diag(sim.fix_cov_enu_m2), rtol=0.05)
    np.testing.assert_allclose(vel_var, [0.3**2] * 3, rtol=0.05)
