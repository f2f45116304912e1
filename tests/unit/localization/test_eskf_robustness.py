"""Real-data robustness: each bad input gives a counter and a warning, and the output stays
finite and accurate (duplicated IMU samples, jittery intervals, out-of-order IMU/GNSS, NaN
fixes, status -1, late data, IMU gaps, GNSS outages of any length)."""
from __future__ import annotations

import logging
import math

import numpy as np
import pytest

from mwcv_localization.testing import simulate as S
from mwcv_localization.core.fusion import FusionOutput, FusionStatus, LooseFusion, Mode
from mwcv_localization.core.params import FusionParams

NS = 1_000_000_000
FIX_STD = 0.5


@pytest.fixture(scope="module")
def sim():
    rng = np.random.default_rng(0)
    traj = S.standstill_then_drive(heading_rad=0.4, t_still_s=4.0, speed_mps=6.0, t_turn_s=12.0,
                                   turn_radps=0.15)
    return S.make_sim(traj, 40.0, rng, fix_rate_hz=5.0,
                      fix_std_enu_m=(FIX_STD, FIX_STD, 2 * FIX_STD), vel_std_mps=0.05)


def _params(**kw):
    m = S.ImuErrorModel()
    base = dict(accel_noise_density=m.accel_noise_density, gyro_noise_density=m.gyro_noise_density,
                accel_bias_std=m.accel_bias_std, gyro_bias_std=m.gyro_bias_std,
                output_rate_hz=10.0, latency_window_s=0.1)
    base.update(kw)
    return FusionParams(**base)


def _messages(sim: S.SimData):
    """(t_s, kind, payload) in time order; kind 'imu' / 'fix' / 'vel'."""
    out = []
    for t, kind, k in sim.events():
        if kind == 0:
            out.append((t, "imu", (sim.omega_radps[k], sim.accel_mps2[k])))
        elif kind == 1:
            out.append((t, "fix", (sim.fix_lat_deg[k], sim.fix_lon_deg[k], sim.fix_alt_m[k])))
        else:
            out.append((t, "vel", sim.vel_enu_mps[k]))
    return out


def _run(sim, msgs, params=None, clock=None):
    """Push ``msgs`` (any order) and call process_until after each with ``clock(i, t)``."""
    fu = LooseFusion(params or _params())
    outs, stats = [], []
    for i, (t, kind, pl) in enumerate(msgs):
        t_ns = int(round(t * NS))
        if kind == "imu":
            fu.push_imu(t_ns, *pl)
        elif kind == "fix":
            status = pl[3] if len(pl) > 3 else 0
            fu.push_fix(t_ns, pl[0], pl[1], pl[2], sim.fix_cov_enu_m2, status=status, cov_type=3)
        else:
            fu.push_velocity(t_ns, pl, np.eye(3) * sim.vel_std_mps**2)
        now = clock(i, t) if clock else t
        for o in fu.process_until(int(round(now * NS))):
            (outs if isinstance(o, FusionOutput) else stats).append(o)
    for o in fu.flush():
        (outs if isinstance(o, FusionOutput) else stats).append(o)
    return fu, outs, stats


def _final_error(sim, fu):
    e = S.nav_error(sim.traj, fu.time_ns / NS, fu.nav)
    return math.hypot(e[0], e[1])


def _all_finite(outs):
    return all(np.all(np.isfinite(o.position_map_m)) and np.all(np.isfinite(o.pose_covariance))
               for o in outs)


@pytest.fixture(scope="module")
def clean(sim):
    fu, outs, stats = _run(sim, _messages(sim))
    return fu, outs, stats


def test_clean_run_is_accurate(sim, clean):
    fu, outs, _ = clean
    assert fu.mode == Mode.LOOSE and _all_finite(outs)
    assert _final_error(sim, fu) < 3 * FIX_STD
    c = fu.counters
    assert c.imu_duplicate == c.late == c.fix_invalid == c.fix_no_fix == 0


def test_duplicated_imu_samples_are_counted_and_dropped(sim, clean, caplog):
    msgs = []
    n_dup = 0
    for m in _messages(sim):
        msgs.append(m)
        if m[1] == "imu" and len(msgs) % 3 == 0:
            msgs.append(m)  # the same sample logged twice (the walk recording's fault)
            n_dup += 1
    with caplog.at_level(logging.WARNING, logger="mwcv_localization.fusion"):
        fu, outs, _ = _run(sim, msgs)
    assert fu.counters.imu_duplicate == n_dup
    assert any("repeated stamp" in r.message for r in caplog.records)
    assert _all_finite(outs)
    # identical to the clean run: duplicates carry no information
    assert np.allclose(outs[-1].position_map_m, clean[1][-1].position_map_m, atol=1e-9)


def test_jittery_imu_intervals(sim):
    """Stamps jittered by up to +-4 ms (samples taken at the jittered times): same accuracy."""
    rng = np.random.default_rng(1)
    t = sim.t_s + np.r_[0.0, rng.uniform(-0.004, 0.004, len(sim.t_s) - 1)]
    w, f = S.ideal_imu(sim.traj, t)
    j = S.SimData(**{**sim.__dict__, "t_s": t, "omega_radps": w + (sim.omega_radps - S.ideal_imu(
        sim.traj, sim.t_s)[0]), "accel_mps2": f + (sim.accel_mps2 - S.ideal_imu(sim.traj,
                                                                                 sim.t_s)[1])})
    fu, outs, _ = _run(j, _messages(j))
    assert _all_finite(outs)
    assert _final_error(j, fu) < 3 * FIX_STD
    assert fu.counters.imu_gap == 0


def test_out_of_order_within_latency_window_equals_sorted(sim, clean):
    """GNSS messages delivered 60 ms late and IMU pairs swapped: with latency_window_s = 0.1
    the queue restores time order and the result is identical to the sorted run."""
    msgs = _messages(sim)
    shuffled = []
    pending = []
    for m in msgs:
        if m[1] in ("fix", "vel"):
            pending.append((m[0] + 0.06, m))  # arrives 60 ms after its stamp
            continue
        while pending and pending[0][0] <= m[0]:
            shuffled.append(pending.pop(0)[1])
        shuffled.append(m)
    shuffled += [p[1] for p in pending]
    for i in range(0, len(shuffled) - 1, 7):  # swap neighbours now and then
        shuffled[i], shuffled[i + 1] = shuffled[i + 1], shuffled[i]
    arrival = [m[0] for m in shuffled]
    clock = np.maximum.accumulate(arrival)  # a node's clock never goes back
    fu, outs, _ = _run(sim, shuffled, clock=lambda i, t: clock[i])
    assert fu.counters.late == 0
    a = np.array([o.position_map_m for o in outs])
    b = np.array([o.position_map_m for o in clean[1]])
    assert a.shape == b.shape and np.allclose(a, b, atol=1e-9)


def test_data_later_than_the_latency_window_is_rejected_and_counted(sim, caplog):
    msgs = _messages(sim)
    k = next(i for i, m in enumerate(msgs) if m[1] == "fix" and m[0] > 20.0)
    late = msgs.pop(k)
    j = next(i for i, m in enumerate(msgs) if m[0] > late[0] + 1.0)
    msgs.insert(j, late)  # delivered 1 s late
    with caplog.at_level(logging.WARNING, logger="mwcv_localization.fusion"):
        fu, outs, _ = _run(sim, msgs)
    assert fu.counters.late == 1
    assert any("older than the processed time" in r.message for r in caplog.records)
    assert _all_finite(outs) and _final_error(sim, fu) < 3 * FIX_STD


def test_nan_fix_no_fix_status_and_nan_imu_are_dropped(sim, caplog):
    msgs = _messages(sim)
    bad = 0
    for i, m in enumerate(msgs):
        if m[1] == "fix" and m[0] > 15.0 and bad < 6:
            lat, lon, alt = m[2]
            msgs[i] = (m[0], "fix", (math.nan, lon, alt) if bad % 2 else (lat, lon, alt, -1))
            bad += 1
    k = next(i for i, m in enumerate(msgs) if m[1] == "imu" and m[0] > 18.0)
    msgs[k] = (msgs[k][0], "imu", (np.array([np.nan, 0.0, 0.0]), msgs[k][2][1]))
    with caplog.at_level(logging.WARNING, logger="mwcv_localization.fusion"):
        fu, outs, _ = _run(sim, msgs)
    c = fu.counters
    assert c.fix_invalid == 3 and c.fix_no_fix == 3 and c.imu_invalid == 1
    text = " ".join(r.message for r in caplog.records)
    assert "NO_FIX" in text and "invalid position" in text and "NaN" in text
    assert _all_finite(outs) and _final_error(sim, fu) < 3 * FIX_STD


def test_imu_gap_is_counted_and_bridged(sim, caplog):
    msgs = [m for m in _messages(sim) if not (m[1] == "imu" and 25.0 < m[0] < 26.0)]
    with caplog.at_level(logging.WARNING, logger="mwcv_localization.fusion"):
        fu, outs, _ = _run(sim, msgs)
    assert fu.counters.imu_gap >= 1
    assert any("gap" in r.message for r in caplog.records)
    assert _all_finite(outs) and _final_error(sim, fu) < 3 * FIX_STD


@pytest.mark.parametrize("outage_s", [10.0, 180.0])
def test_gnss_outage_dead_reckoning_then_recovery(outage_s):
    """No GNSS for 10 s or 3 min: mode DEAD_RECKONING with a growing covariance, finite output;
    back to LOOSE and to fix-level accuracy within 10 s of the fixes returning."""
    rng = np.random.default_rng(4)
    T = 30.0 + outage_s + 20.0
    traj = S.circle(radius_m=80.0, speed_mps=8.0)
    sim = S.make_sim(traj, T, rng, fix_rate_hz=2.0, fix_std_enu_m=(FIX_STD, FIX_STD, 1.0),
                     vel_std_mps=0.05)
    a, b = 30.0, 30.0 + outage_s
    msgs = [m for m in _messages(sim) if m[1] == "imu" or not (a <= m[0] < b)]
    fu = LooseFusion(_params(latency_window_s=0.0, status_rate_hz=1.0))
    nav0 = S.truth(traj, 0.0)
    P0 = np.diag([1, 1, 1, .01, .01, .01, 1e-4, 1e-4, 1e-3, .01, .01, .01, 4e-6, 4e-6, 4e-6])
    fu.initialize(0, nav0, P0)
    outs, stats = [], []
    for t, kind, pl in msgs:
        t_ns = int(round(t * NS))
        if t == 0.0:
            continue
        if kind == "imu":
            fu.push_imu(t_ns, *pl)
        elif kind == "fix":
            fu.push_fix(t_ns, *pl, sim.fix_cov_enu_m2, cov_type=3)
        else:
            fu.push_velocity(t_ns, pl, np.eye(3) * sim.vel_std_mps**2)
        for o in fu.process_until(t_ns):
            (outs if isinstance(o, FusionOutput) else stats).append(o)
    assert _all_finite(outs)
    during = [s for s in stats if a + 3.0 < s.stamp_ns / NS < b]
    assert during and all(s.mode == Mode.DEAD_RECKONING for s in during)
    h = [s.horizontal_std_m for s in during]
    assert h[-1] > h[0] > 0 and all(np.isfinite(h))
    after = [s for s in stats if s.stamp_ns / NS > b + 10.0]
    assert after and all(s.mode == Mode.LOOSE for s in after)
    e = S.nav_error(traj, T, fu.nav)
    assert math.hypot(e[0], e[1]) < 3 * FIX_STD
    assert isinstance(stats[0], FusionStatus)
