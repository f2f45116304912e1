"""core/fusion.py's adaptive latency window: GNSS delivered later than ``latency_window_s`` (a
loaded machine, a graph faster than real time) loses the first late measurements only, not
every one; the processed time keeps moving while the window widens (no output gap); the window
narrows back once the data is on time; a run that is never late is unchanged."""
from __future__ import annotations

import math

import numpy as np
import pytest

from mwcv_localization.testing import simulate as S
from mwcv_localization.core.fusion import FusionOutput, LooseFusion
from mwcv_localization.core.params import FusionParams

NS = 1_000_000_000
FIX_STD = 0.5
OUT_HZ = 20.0


@pytest.fixture(scope="module")
def sim():
    rng = np.random.default_rng(11)
    traj = S.standstill_then_drive(heading_rad=-0.7, t_still_s=4.0, speed_mps=5.0, t_turn_s=10.0,
                                   turn_radps=0.12)
    return S.make_sim(traj, 36.0, rng, fix_rate_hz=5.0,
                      fix_std_enu_m=(FIX_STD, FIX_STD, 2 * FIX_STD), vel_std_mps=0.05)


def _params(**kw):
    m = S.ImuErrorModel()
    return FusionParams(**dict(accel_noise_density=m.accel_noise_density, gyro_noise_density=m.gyro_noise_density,
                               accel_bias_std=m.accel_bias_std, gyro_bias_std=m.gyro_bias_std,
                               output_rate_hz=OUT_HZ, latency_window_s=0.1, **kw))


def _deliveries(sim, gnss_delay):
    """(arrival_s, stamp_s, kind, payload) in arrival order; GNSS arrives gnss_delay(t) after its
    stamp, the IMU on time (what a loaded node sees: the IMU callback runs, the GNSS one waits)."""
    out = []
    for t, kind, k in sim.events():
        if kind == 0:
            out.append((t, t, "imu", (sim.omega_radps[k], sim.accel_mps2[k])))
        elif kind == 1:
            out.append((t + gnss_delay(t), t, "fix", (sim.fix_lat_deg[k], sim.fix_lon_deg[k], sim.fix_alt_m[k])))
        else:
            out.append((t + gnss_delay(t), t, "vel", sim.vel_enu_mps[k]))
    return sorted(out, key=lambda m: m[0])


def _run(sim, msgs, params):
    """Push in arrival order, process up to the newest IMU stamp after each (the node's drain)."""
    fu = LooseFusion(params)
    outs, windows, newest = [], [], None
    for _arr, t, kind, pl in msgs:
        t_ns = int(round(t * NS))
        if kind == "imu":
            fu.push_imu(t_ns, *pl)
            newest = t_ns
        elif kind == "fix":
            fu.push_fix(t_ns, pl[0], pl[1], pl[2], sim.fix_cov_enu_m2, status=0, cov_type=3)
        else:
            fu.push_velocity(t_ns, pl, np.eye(3) * sim.vel_std_mps ** 2)
        if newest is not None:
            outs += [o for o in fu.process_until(newest) if isinstance(o, FusionOutput)]
            windows.append((newest / NS, fu.latency_window_s))
    return fu, outs, np.array(windows)


def _final_error(sim, fu):
    e = S.nav_error(sim.traj, fu.time_ns / NS, fu.nav)
    return math.hypot(e[0], e[1])


def _n_gnss(sim, t0=0.0):
    return sum(1 for t, kind, _ in sim.events() if kind != 0 and t >= t0)


def test_gnss_later_than_the_window_loses_only_the_first_ones(sim):
    late = lambda t: 0.25  # noqa: E731  (every GNSS message 0.25 s after the IMU of its instant)
    fixed, outs_f, _ = _run(sim, _deliveries(sim, late), _params(latency_window_max_s=0.0))
    # the fixed window drops every one of them (the behaviour until 2026-12-18)
    assert fixed.counters.late >= _n_gnss(sim) - 2
    fu, outs, win = _run(sim, _deliveries(sim, late), _params(latency_window_max_s=0.4))
    n = _n_gnss(sim)
    assert fu.counters.late <= 8, (fu.counters.late, n)  # only while it widened (<= 0.8 s of 5 Hz fix + vel)
    assert fu.counters.fix >= 0.9 * sum(1 for t, k, _ in sim.events() if k == 1)
    assert 0.1 < win[-1, 1] <= 0.4 + 1e-12 and win[:, 1].max() <= 0.4 + 1e-12
    assert _final_error(sim, fu) < 3 * FIX_STD
    # the processed time kept moving while the window widened: no output gap beyond one period
    st = np.array([o.stamp_ns for o in outs]) / NS
    assert np.all(np.diff(st) > 0) and np.diff(st).max() <= 2.0 / OUT_HZ + 1e-9, np.diff(st).max()


def test_the_window_narrows_back_once_gnss_is_on_time(sim):
    burst = lambda t: 0.25 if 12.0 <= t < 16.0 else 0.0  # noqa: E731
    fu, outs, win = _run(sim, _deliveries(sim, burst), _params(latency_window_max_s=0.4))
    assert 0 < fu.counters.late <= 8
    wide = win[(win[:, 0] > 13.0) & (win[:, 0] < 16.0), 1]
    assert wide.min() > 0.3  # widened while late
    # back to the base window: 10 s after the last late one plus the narrowing (half speed)
    assert np.allclose(win[win[:, 0] > 16.0 + 10.0 + 1.0, 1], 0.1)
    st = np.array([o.stamp_ns for o in outs]) / NS
    assert np.all(np.diff(st) > 0) and np.diff(st).max() <= 2.0 / OUT_HZ + 1e-9
    assert _final_error(sim, fu) < 3 * FIX_STD


def test_a_run_never_late_is_unchanged(sim):
    on_time = lambda t: 0.05  # noqa: E731  (within the base window)
    a, outs_a, win = _run(sim, _deliveries(sim, on_time), _params(latency_window_max_s=0.4))
    b, outs_b, _ = _run(sim, _deliveries(sim, on_time), _params(latency_window_max_s=0.0))
    assert a.counters.late == b.counters.late == 0
    assert np.all(win[:, 1] == 0.1)
    assert len(outs_a) == len(outs_b) and all(
        x.stamp_ns == y.stamp_ns and np.array_equal(x.position_map_m, y.position_map_m)
        and np.array_equal(x.pose_covariance, y.pose_covariance) for x, y in zip(outs_a, outs_b))
