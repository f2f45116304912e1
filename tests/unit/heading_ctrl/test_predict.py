"""The heading node's prediction through a gap of its input (mwcv_heading_ctrl.core.predict,
issue 16/18), on generated headings: what the controller sees when the fusion's output stalls,
arrives late in a burst, or loses samples."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from mwcv_heading_ctrl.core.predict import HeadingPredictor
from mwcv_heading_ctrl.core.trigger import steps_due

DT = 10_000_000  # 100 Hz
H = 150_000_000  # predict_max_s


def test_a_sample_is_used_as_is_and_carried_with_its_rate_up_to_the_horizon():
    p = HeadingPredictor(0.1, math.radians(3.0))
    p.add(1_000_000_000, 0.2, 0.5, None)
    assert p.at(1_000_000_000, H) == 0.2
    assert p.at(1_050_000_000, H) == pytest.approx(0.2 + 0.5 * 0.05)
    assert p.at(1_400_000_000, H) == pytest.approx(0.2 + 0.5 * 0.15)  # held beyond the horizon
    assert p.at(900_000_000, H) == 0.2  # never carried backwards
    p.add(1_010_000_000, 0.3, 0.0, 1_000_000_000)  # the controller stepped on the sample: no blend
    assert p.at(1_010_000_000, H) == 0.3 and p.blended == 0


def test_a_late_sample_keeps_the_heading_continuous_and_its_error_decays():
    """The controller stepped to 1.08 s on the prediction of the 1.00 s sample; the late sample
    of 1.03 s differs from that prediction: at 1.08 s the heading is unchanged, then it converges
    to the new sample's own prediction with the blend's time constant."""
    tau = 0.1
    p = HeadingPredictor(tau, math.radians(3.0))
    p.add(1_000_000_000, 0.0, 0.2, None)
    t_c = 1_080_000_000
    used = p.at(t_c, H)
    assert used == pytest.approx(0.016)
    p.add(1_030_000_000, 0.01, 0.1, t_c)  # its own prediction at 1.08 s: 0.015
    assert p.at(t_c, H) == pytest.approx(used, abs=1e-15)
    err = used - (0.01 + 0.1 * 0.05)
    t = t_c + 100_000_000
    assert p.at(t, H) - (0.01 + 0.1 * 0.15) == pytest.approx(err * math.exp(-1.0), rel=1e-9)
    assert p.blended == 1


def test_a_large_prediction_error_is_taken_at_once():
    p = HeadingPredictor(0.1, math.radians(3.0))
    p.add(1_000_000_000, 0.0, 0.0, None)
    p.at(1_050_000_000, H)
    p.add(1_020_000_000, math.radians(10.0), 0.0, 1_050_000_000)  # a re-initialised estimate
    assert p.at(1_050_000_000, H) == pytest.approx(math.radians(10.0))


def _run(truth, rate, arrivals, predict: bool):
    """The node's event/watchdog logic on a 100 Hz heading, sample k (stamp k*DT) arriving at
    ``arrivals[k]``; a watchdog tick every period. Returns the heading the controller used at each
    step and the step instants."""
    p = HeadingPredictor(0.1, math.radians(3.0))
    last, used, times = None, [], []
    sent = np.isfinite(arrivals)  # inf: a sample lost
    end = int(arrivals[sent].max())
    events = sorted([(int(a), 1, k) for k, a in enumerate(arrivals) if sent[k]]
                    + [(int(t), 0, -1) for t in range(0, end + DT, DT)])
    newest = -1
    for now, kind, k in events:
        if kind == 1:
            if k < newest:
                continue  # an older sample after a newer one (not produced here)
            newest = k
            p.add(k * DT, truth(k * DT), rate(k * DT), last)
            n = steps_due(k * DT, last, DT, 20)
            if n:
                last = k * DT
                used.append(p.at(last, 0)), times.append(last)
        elif predict and last is not None and newest >= 0 and 25_000_000 <= now - newest * DT <= H:
            n = steps_due(now, last, DT, 20)
            if n:
                last = last + n * DT
                used.append(p.at(last, H)), times.append(last)
    return np.array(used), np.array(times)


@settings(max_examples=40, deadline=None)
@given(w=st.floats(-0.6, 0.6), a=st.floats(-2.0, 2.0), f=st.floats(0.2, 3.0),
       gap_at=st.integers(20, 150), gap=st.integers(4, 14), lost=st.booleans(), seed=st.integers(0, 1000))
def test_through_a_gap_of_the_input_the_heading_used_moves_like_the_heading(w, a, f, gap_at, gap, lost, seed):
    """A heading with rate and a sinusoidal yaw acceleration; for ``gap`` periods its samples are
    lost, or stalled and then delivered in a burst. With the prediction the heading the controller
    uses changes per period by at most the true heading's largest change per period plus the
    prediction error's share (blended over 0.1 s), and it stays within the prediction error of
    the truth. Without it, a gap of lost samples makes the first step after it jump by the whole
    gap's motion (which the bound fails whenever the heading moved)."""
    amp = a / (2 * math.pi * f) ** 2

    def truth(t):
        s = t * 1e-9
        return w * s + amp * math.sin(2 * math.pi * f * s)

    def rate(t):
        s = t * 1e-9
        return w + amp * 2 * math.pi * f * math.cos(2 * math.pi * f * s)

    n = 300
    k = np.arange(n)
    arrivals = k * DT + 2_000_000 + np.random.default_rng(seed).integers(0, 3_000_000, n)
    arrivals = arrivals.astype(float)
    arrivals[gap_at:gap_at + gap] = np.inf if lost else (gap_at + gap) * DT + 2_000_000  # lost / a burst
    used, times = _run(truth, rate, arrivals, predict=True)
    true_used = np.array([truth(t) for t in times])
    per_period = max(abs(truth((j + 1) * DT) - truth(j * DT)) for j in range(n)) + 0.5 * abs(a) * (DT * 1e-9) ** 2
    # the constant-rate prediction's error after tau: |a| tau^2 / 2, tau <= the gap
    pred_err = 0.5 * abs(a) * ((gap + 1) * DT * 1e-9) ** 2
    steps = np.abs(np.diff(used)) / (np.diff(times) / DT)
    assert np.all(steps <= per_period + pred_err * (1 - math.exp(-0.01 / 0.1)) + 1e-12)
    assert np.max(np.abs(used - true_used)) <= pred_err + 1e-12
    if lost:
        held, _ = _run(truth, rate, arrivals, predict=False)
        jump = np.max(np.abs(np.diff(held)))
        moved = abs(truth((gap_at + gap) * DT) - truth((gap_at - 1) * DT))
        assert jump >= moved - 1e-12  # the failure the prediction removes


# ------------------------------------------------------------------ the model-based prediction (issue 16)
def test_the_command_model_is_the_plant_under_irregular_publish_instants():
    """CommandModel's heading against an independent continuous simulation (scipy's lsim of the
    ch.7 transfer functions, zero-order hold) of the same commands switching at irregular instants."""
    from scipy import signal

    from mwcv_heading_ctrl.core.predict import CommandModel
    from mwcv_msgs_py.plant_model import THESIS_TFS
    from mwcv_msgs_py.contract import WHEELS

    rng = np.random.default_rng(3)
    switches = np.cumsum(rng.integers(20, 400, 40)) * 100_000  # 2-40 ms apart, on lsim's 0.1 ms grid [ns]
    cmds = rng.uniform(-3.0, 3.0, (len(switches), 4))
    m = CommandModel(history_s=10.0)
    for t, u in zip(switches, cmds):
        m.command(int(t), u)
    grid = np.arange(switches[0], switches[-1] + 30_000_000, 100_000)  # 0.1 ms
    idx = np.searchsorted(switches, grid, side="right") - 1
    u_grid = cmds[idx]
    tt = (grid - grid[0]) * 1e-9
    psi = np.zeros(len(grid))
    for j, w in enumerate(WHEELS):
        num, den = THESIS_TFS[w]
        _, y, _ = signal.lsim(signal.lti(num, den), u_grid[:, j], tt, interp=False)
        psi += y
    probe = rng.integers(0, len(grid), 200)
    got = np.array([m.psi(int(grid[i])) for i in probe])
    assert np.max(np.abs(got - psi[probe])) < 1e-6


def test_the_command_model_composes_any_interval_exactly_from_a_bounded_cache():
    """Intervals scattered by microseconds (publish instants under load): the state advanced over
    each equals the matrix exponential of the whole interval (1e-12), while the expm cache stays
    bounded by the millisecond and microsecond parts (issue 18 aim 3: keyed by the whole interval
    it missed on almost every call)."""
    from scipy.linalg import expm

    from mwcv_heading_ctrl.core.predict import CommandModel
    from mwcv_msgs_py.plant_model import PlantModel

    A, B, _ = PlantModel().state_space()
    n, m = A.shape[0], B.shape[1]
    aug = np.zeros((n + m, n + m))
    aug[:n, :n], aug[:n, n:] = A, B
    cm = CommandModel()
    rng = np.random.default_rng(11)
    h_us = np.concatenate([rng.integers(1, 400_000, 300), rng.integers(9_000, 31_000, 3000)])
    for h in h_us[:300]:
        phi, gam = cm._pg(int(h))
        e = expm(aug * (h * 1e-6))
        assert np.max(np.abs(phi - e[:n, :n])) < 1e-12 and np.max(np.abs(gam - e[:n, n:])) < 1e-12, h
    for h in h_us[300:]:
        cm._pg(int(h))
    # expm calls: at most one per whole millisecond (<= 400) and per microsecond remainder (< 1000)
    # of the 3300 intervals (the cache keyed by the interval held ~3000 of them)
    assert cm._pg_exact.cache_info().currsize < 1400


def _loop(gap_from: int, gap_len: int, model: bool, n: int = 250, ref_deg: float = 10.0):
    """alloc on the ch.7 plant at 100 Hz with the node's event/watchdog logic: headings k*DT arrive
    on time except ``gap_len`` lost ones from ``gap_from``, through which the watchdog steps on the
    prediction; each command is published (and applied by the plant) at its step instant."""
    from mwcv_heading_ctrl.core import designs
    from mwcv_heading_ctrl.core.predict import CommandModel
    from mwcv_msgs_py.plant_model import HeadingPlant

    bank = designs.build("alloc").make(0.01, 3.0)
    plant = HeadingPlant(dt_s=0.01, actuator_limit=3.0)
    cm = CommandModel(limit=3.0) if model else None
    p = HeadingPredictor(0.1, math.radians(3.0), cm, math.radians(4.0))
    last, used, us = None, [], []
    for k in range(n):
        t = k * DT
        if not gap_from <= k < gap_from + gap_len:
            p.add(t, math.radians(plant.heading_deg), plant.yaw_rate_radps, last)
            meas = p.at(t, 0)
        else:
            meas = p.at(t, H)
        last = t
        u = bank.step(ref_deg, math.degrees(meas))
        if cm is not None:
            cm.command(t, u)
        used.append(math.degrees(meas)), us.append(u)
        plant.step(u)
    return np.array(used), np.array(us)


@pytest.mark.parametrize("gap_from", [8, 16, 25])
def test_through_a_gap_the_model_keeps_the_loop_the_nominal_loop(gap_from):
    """A gap of 14 lost headings (140 ms, the fusion's stalls under load) while the loop moves: with
    the model the watchdog's steps see the true heading and command what the gap-free loop commands
    (model = plant here); the constant-rate prediction (open loop: the commands of the gap do not
    move the heading it sees) does not, and its commands step by more than the nominal loop's
    (up to the full 6 units of a limit-to-limit swing: the ringing seen at 1x under load)."""
    ref_used, ref_u = _loop(10_000, 0, True)
    used, u = _loop(gap_from, 14, True)
    assert np.max(np.abs(used - ref_used)) < 1e-9 and np.max(np.abs(u - ref_u)) < 1e-9
    _, u_rate = _loop(gap_from, 14, False)
    assert np.max(np.abs(u_rate - ref_u)) > 0.5
    late = slice(gap_from, None)
    assert np.abs(np.diff(u_rate[late], axis=0)).max() > np.abs(np.diff(ref_u[late], axis=0)).max() + 0.05


@settings(max_examples=60, deadline=None)
@given(off=st.floats(-3.0, 3.0).filter(lambda v: abs(v) > 1e-6), tau=st.floats(0.01, 1.0), rate=st.floats(0.5, 50.0))
def test_the_blend_back_never_moves_faster_than_its_rate_limit(off, tau, rate):
    """The offset of a late sample's prediction error decays at most ``max_blend_rate`` per second
    (checked on a 1 ms grid) and still reaches zero: exponentially once that is slower."""
    p = HeadingPredictor(tau, math.radians(5.0), None, math.radians(rate))
    p.add(0, 0.0, 0.0, None)
    p.at(50_000_000, H)
    p.add(10_000_000, -math.radians(off), 0.0, 50_000_000)  # prediction error: off deg
    ts = np.arange(50_000_000, 50_000_000 + int(10 * 1e9 * max(tau, abs(off) / rate)), 1_000_000)
    o = np.array([p.offset(int(t)) for t in ts])
    assert o[0] == pytest.approx(math.radians(off))
    assert np.all(np.abs(np.diff(o)) <= math.radians(rate) * 1e-3 * (1 + 1e-9))
    assert abs(o[-1]) < 1e-3 * abs(o[0])


def test_with_the_model_a_sample_is_carried_back_to_the_missed_instants_before_it():
    """A heading lost, the next one on time: the node steps the missed period on the new sample
    carried back with the model (the held inputs stepped two periods' worth at once): with model =
    plant that is the true heading of the missed instant."""
    from mwcv_heading_ctrl.core.predict import CommandModel
    from mwcv_msgs_py.plant_model import HeadingPlant

    plant = HeadingPlant(dt_s=0.01, actuator_limit=3.0)
    cm = CommandModel(limit=3.0)
    p = HeadingPredictor(0.1, math.radians(3.0), cm, math.radians(4.0))
    rng = np.random.default_rng(1)
    truth = []
    for k in range(30):
        u = rng.uniform(-3.0, 3.0, 4)
        truth.append(math.radians(plant.heading_deg))
        cm.command(k * DT, u)
        plant.step(u)
    p.add(29 * DT, truth[29], 0.0, 27 * DT)
    for j in (28, 27, 20):
        assert p.at(j * DT, H) == pytest.approx(truth[j], abs=1e-12)
    without = HeadingPredictor(0.1, math.radians(3.0))
    without.add(29 * DT, truth[29], 0.0, 27 * DT)
    assert without.at(28 * DT, H) == truth[29]  # the constant-rate one holds the sample
