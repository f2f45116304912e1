"""The small parts of the fusion core (issue 15 items 1, 3, 4): IMU noise conventions and
estimate, spike screening, the fix track's standstill/course, the driving direction, the
divergence monitor. Each against an independent computation on generated inputs."""
from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from mwcv_localization.core.alignment import FixTrack, drive_direction, wrap
from mwcv_localization.core.divergence import DivergenceMonitor
from mwcv_localization.core.imu_noise import ImuNoise, SpikeScreen, density_from_covariance
from mwcv_localization.core.rotation import rpy_to_dcm

NS = 1_000_000_000
LAT0, LON0 = 48.1, 11.5
R_E = 6_378_137.0


def test_covariance_conventions():
    dt = 0.005
    assert density_from_covariance([-1.0] + [0.0] * 8, dt) is None  # not provided
    assert density_from_covariance([0.0] * 9, dt) is None  # unknown
    assert density_from_covariance([float("nan")] + [0.0] * 8, dt) is None
    cov = [2e-4, 0, 0, 0, 5e-4, 0, 0, 0, 1e-4]
    # per-sample variance -> density: sigma_d = N / sqrt(dt), largest axis
    assert math.isclose(density_from_covariance(cov, dt), math.sqrt(5e-4) * math.sqrt(dt))


def test_noise_is_the_largest_of_parameter_message_and_standstill():
    n = ImuNoise(1e-4, 3e-3)
    dt = 0.01
    n.observe_message([1e-8, 0, 0, 0, 1e-8, 0, 0, 0, 1e-8], [1e-2, 0, 0, 0, 1e-2, 0, 0, 0, 1e-2],
                      dt)
    assert n.gyro == 1e-4  # the datasheet-like message is below the parameter: parameter
    assert math.isclose(n.accel, math.sqrt(1e-2 * dt))  # above it: the message
    rng = np.random.default_rng(3)
    g_true, a_true = 5e-3, 1.3e-2  # engine vibration, ~50x a datasheet's gyro noise
    for _ in range(20):
        w = rng.normal(0.0, g_true / math.sqrt(dt), (100, 3)) + [0.001, -0.002, 0.003]
        f = rng.normal(0.0, a_true / math.sqrt(dt), (100, 3)) + [0.0, 0.0, 9.81]
        n.observe_standstill(w, f, dt)
    assert abs(n.gyro / g_true - 1.0) < 0.1
    assert abs(n.accel / a_true - 1.0) < 0.1
    p = ImuNoise(1e-4, 3e-3, use_message=False, use_standstill=False)
    p.observe_message([1.0] * 9, [1.0] * 9, dt)
    p.observe_standstill(w, f, dt)
    assert (p.gyro, p.accel) == (1e-4, 3e-3)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), rate=st.floats(0.01, 0.1))
def test_spikes_are_replaced_and_counted_motion_is_not(seed, rate):
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 20.0, 0.01)
    w = np.stack([0.3 * np.sin(0.7 * t), 0.2 * np.cos(1.3 * t), 0.5 * np.sin(0.4 * t)], 1)
    f = np.stack([2.0 * np.sin(0.5 * t), 1.5 * np.sin(0.9 * t), 9.81 + 0.5 * np.sin(2 * t)], 1)
    w = w + rng.normal(0, 0.02, w.shape)
    bad = rng.random(len(t)) < rate
    bad[0] = False
    bad[1:] &= ~bad[:-1]  # isolated spikes
    ws = w.copy()
    ws[bad, rng.integers(0, 3)] += rng.choice([-5.0, 5.0], bad.sum())
    sc = SpikeScreen(1.0, 20.0)
    out = np.array([sc.screen(ws[k], f[k])[0] for k in range(len(t))])
    assert sc.rejected == bad.sum()
    # a replaced sample is the previous one: off by one sample's change (noise 0.02 x sqrt 2)
    assert np.max(np.abs(out - w)) < 0.2
    clean = SpikeScreen(1.0, 20.0)
    for k in range(len(t)):
        clean.screen(w[k], f[k])
    assert clean.rejected == 0


def test_a_persistent_step_is_accepted_after_the_run_limit():
    sc = SpikeScreen(1.0, 20.0, max_run=3)
    z = np.zeros(3)
    sc.screen(z, z)
    step = np.array([0.0, 0.0, 2.0])
    got = [sc.screen(step, z)[2] for _ in range(6)]
    assert got == [True, True, True, False, False, False]


def _fix_args(e, n, u=0.0):
    return (LAT0 + math.degrees(n / R_E), LON0 + math.degrees(e / (R_E * math.cos(
        math.radians(LAT0)))), 500.0 + u)


@settings(max_examples=40, deadline=None)
@given(heading=st.floats(-math.pi, math.pi), speed=st.floats(2.0, 25.0),
       turn=st.floats(-0.3, 0.3), seed=st.integers(0, 1000))
def test_course_from_fixes_is_the_heading_at_the_newest_fix(heading, speed, turn, seed):
    """A car on an arc (constant speed and turn rate) with 1 Hz fixes (1 cm): the course at the
    newest fix is the heading there (the mean over the baseline corrected by half the gyro yaw
    change), within its stated sigma x 3 plus the linearisation of the arc."""
    rng = np.random.default_rng(seed)
    tr = FixTrack()
    cov = np.diag([1e-4, 1e-4, 4e-4])
    x = y = 0.0
    psi = heading
    h = 0.001
    for k in range(6):
        if k:
            for _ in range(int(1.0 / h)):
                x += speed * math.cos(psi) * h
                y += speed * math.sin(psi) * h
                psi += turn * h
        tr.add(k * NS, *_fix_args(x + rng.normal(0, 0.01), y + rng.normal(0, 0.01)), cov, psi)
    r = tr.course(2.0, 1.0, math.radians(0.5))
    assert r is not None
    v, v_var, course, std, sp, acc = r
    assert abs(wrap(course - psi)) < 3 * std + 0.01
    assert abs(sp - speed) < 3 * math.sqrt(v_var[0]) + 0.01 * speed
    assert abs(acc) < 0.2


def test_fix_track_standstill_and_motion():
    rng = np.random.default_rng(1)
    tr = FixTrack()
    cov = np.diag([1e-4, 1e-4, 4e-4])
    for k in range(4):  # standing, 1 cm noise
        tr.add(k * NS, *_fix_args(rng.normal(0, 0.01), rng.normal(0, 0.01)), cov, 0.0)
    assert tr.motion() is True
    tr.add(4 * NS, *_fix_args(1.0, 0.0), cov, 0.0)  # 1 m/s
    assert tr.motion() is False
    noisy = FixTrack()  # a 2 m receiver cannot call 0.5 m/s creeping still over a few seconds
    big = np.diag([4.0, 4.0, 16.0])
    for k in range(4):
        noisy.add(k * NS, *_fix_args(0.5 * k, 0.0), big, 0.0)
    assert noisy.motion() is not True


@settings(max_examples=40, deadline=None)
@given(roll=st.floats(-0.1, 0.1), pitch=st.floats(-0.1, 0.1), sign=st.sampled_from([1, -1]),
       accel=st.floats(0.5, 3.0), seed=st.integers(0, 1000))
def test_drive_direction_from_the_imu(roll, pitch, sign, accel, seed):
    """Pulling away forward (a_x = +dv/dt) or backing out (a_x = -dv/dt): the sign is told
    from the levelled specific force, with turn-on biases and vibration."""
    rng = np.random.default_rng(seed)
    C = rpy_to_dcm(roll, pitch, 1.0)
    g_b = C.T @ np.array([0.0, 0.0, 9.80665])
    bias = rng.normal(0, 0.1, 3)
    f = g_b + np.array([sign * accel, 0.0, 0.0]) + rng.normal(0, 0.13, (100, 3)) + bias
    w = rng.normal(0, 0.05, (100, 3))
    got = drive_direction(w, f, C, 3.0, accel)
    # never the wrong sign; undecided (0) is allowed only where the function's contract says so:
    # the biased acceleration within its 0.3 m/s^2 threshold (+ 4 sigma of the 100-sample mean)
    assert got in (sign, 0)
    if abs(sign * accel + bias[0]) > 0.3 + 4 * 0.13 / 10:
        assert got == sign, (accel, bias)
    assert drive_direction(w, g_b + rng.normal(0, 0.13, (100, 3)), C, 3.0, 0.0) == 0


def test_divergence_monitor_rules():
    m = DivergenceMonitor(window_s=20.0, probability=0.999, min_count=5, reject_timeout_s=3.0,
                          max_consecutive=10, cooldown_s=20.0)
    m.reset(-100 * NS)
    rng = np.random.default_rng(0)
    for k in range(60):  # a consistent filter: NIS ~ chi2(3): never an alarm
        assert m.add_fix(k * NS, float(rng.chisquare(3)), 3, True) is None
    m.reset(60 * NS)
    for k in range(60, 63):  # rejected fixes for 2 s (within the cooldown): not yet
        assert m.add_fix(k * NS, 500.0, 3, False) is None
    assert "rejected" in m.add_fix(63 * NS, 500.0, 3, False)  # 3 s: always acted on
    m.reset(63 * NS)
    for k in range(64, 83):  # over-confident but accepted (NIS/dof 5): within the cooldown
        assert m.add_fix(k * NS, 15.0, 3, True) is None
    assert any(m.add_fix(k * NS, 15.0, 3, True) for k in range(84, 90))


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), g_white=st.floats(1e-3, 1e-2), a_white=st.floats(3e-3, 3e-2),
       hz=st.floats(20.0, 45.0))
def test_in_motion_noise_is_the_white_part_under_car_motion_and_engine_harmonics(
        seed, g_white, a_white, hz):
    """``observe_motion`` estimates the density that integrates (white noise) while the car
    turns and accelerates and an engine harmonic of the same variance is on top: the Hadamard
    variance of 0.1 s means. A per-sample scatter (what the standstill estimate measures) would
    count the manoeuvre and the harmonic in full."""
    rng = np.random.default_rng(seed)
    dt = 0.01
    t = np.arange(0.0, 30.0, dt)
    n = ImuNoise(1e-5, 1e-5)
    motion_w = np.stack([0.05 * np.sin(0.7 * t), 0.03 * np.sin(1.3 * t + 1),
                         0.3 * np.sin(0.25 * t)], axis=1)  # rad/s: turns, pitching
    motion_f = np.stack([1.5 * np.sin(0.2 * t), 2.0 * np.sin(0.25 * t + 2),
                         9.81 + 0.2 * np.sin(2.0 * t)], axis=1)  # m/s^2
    sw, sa = g_white / math.sqrt(dt), a_white / math.sqrt(dt)  # per-sample sigma
    harm = np.sin(2 * math.pi * hz * t + rng.uniform(0, 6.3))[:, None] * math.sqrt(2.0)
    w = motion_w + sw * (rng.normal(size=(len(t), 3)) + harm)
    f = motion_f + sa * (rng.normal(size=(len(t), 3)) + harm)
    for k in range(0, len(t) - 50, 50):  # the detector's disjoint 0.5 s windows
        n.observe_motion(w[k:k + 50], f[k:k + 50], dt)
    # upper bound: what a harmonic of the white noise's variance can leave in 0.1 s means at
    # worst (25 Hz: 2.5 periods per mean, alternating means: H <= 16 (0.2 s)^2 / 6 = 1.07
    # times the white part's s^2 / 10, i.e. x1.44 in density) plus the estimate's scatter;
    # a per-sample scatter would give > 5x (the manoeuvres)
    assert 0.8 * g_white < n.motion[0] < 1.65 * g_white
    assert 0.8 * a_white < n.motion[1] < 1.65 * a_white
    assert n.gyro == n.motion[0] and n.accel == n.motion[1]  # above the parameters: used
    assert n.scatter == (1e-5, 1e-5)  # never for the standstill detector's scatter test
