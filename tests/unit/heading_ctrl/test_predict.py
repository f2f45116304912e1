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
