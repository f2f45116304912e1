"""REP-105 bookkeeping of the fusion (mwcv_localization.core.frames): the odom track is
continuous while the map pose jumps, and map -> odom -> base_link is the fused pose."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from mwcv_localization.core.frames import ContinuousPrediction, OdomTracker, Pose, body_increment, yaw_pose
from mwcv_localization.core.rotation import exp_so3, rpy_to_dcm

NS = 1_000_000_000


def _arc(t, v, w):
    """Planar constant-rate arc from the origin heading +x (closed form)."""
    return yaw_pose(v / w * math.sin(w * t), v / w * (1.0 - math.cos(w * t)), w * t)


def _run(rng, n=1000, dt=0.01, v=1.5, w=0.2, jump_every=10, jump_m=0.3, jump_rad=0.02):
    """Truth on an arc; the "filter" pose = truth + corrections that step every ``jump_every``
    outputs (GNSS updates), body velocity = truth (the filter's motion, not its position)."""
    tr = OdomTracker()
    offset = Pose.identity()
    rows = []
    for k in range(n):
        t = k * dt
        if k and k % jump_every == 0:
            offset = Pose(exp_so3([0.0, 0.0, rng.normal(0, jump_rad)]), np.r_[rng.normal(0, jump_m, 2), 0.0]) * offset
        truth = _arc(t, v, w)
        fused = offset * truth
        T_mo, T_ob = tr.update(int(round(t * NS)), fused, [v, 0.0, 0.0], [0.0, 0.0, w])
        rows.append((truth, fused, T_mo, T_ob))
    return tr, rows


def test_composition_is_the_fused_pose_and_odom_never_jumps():
    _, rows = _run(np.random.default_rng(1))
    v, dt = 1.5, 0.01
    map_steps, odom_steps = [], []
    for (_, f0, _, o0), (_, f1, mo1, o1) in zip(rows, rows[1:]):
        comp = mo1 * o1
        assert np.allclose(comp.p, f1.p, atol=1e-9) and np.allclose(comp.R, f1.R, atol=1e-9)
        map_steps.append(np.linalg.norm(f1.p - f0.p))
        odom_steps.append(np.linalg.norm(o1.p - o0.p))
    # the fused pose jumps (the test would pass trivially otherwise) ...
    assert max(map_steps) > 5 * v * dt
    # ... the odom track moves at most the motion between two outputs
    assert max(odom_steps) <= v * dt * (1 + 1e-9)


def test_odom_follows_the_true_motion():
    """Dead reckoning of the filter's body rates: odom relative to its start == the true arc
    (closed form), to the integration error only, although the map pose jumps metres."""
    _, rows = _run(np.random.default_rng(2), n=1001)
    o_start = rows[0][3]
    t_start = rows[0][0]
    for truth, _, _, odom in rows[::50]:
        rel_odom = o_start.inverse() * odom
        rel_true = t_start.inverse() * truth
        assert np.linalg.norm(rel_odom.p - rel_true.p) < 1e-4
        assert abs(math.remainder(rel_odom.yaw - rel_true.yaw, 2 * math.pi)) < 1e-9
    # and the map pose is off by the accumulated corrections
    assert np.linalg.norm(rows[-1][1].p - rows[-1][0].p) > 0.1


def test_starts_with_odom_on_map_and_prediction_lands_in_odom():
    tr = OdomTracker()
    first = yaw_pose(3.0, -2.0, 0.7)
    T_mo, T_ob = tr.update(5 * NS, first, [1.0, 0, 0], [0, 0, 0.1])
    assert np.allclose(T_mo.R, np.eye(3)) and np.allclose(T_mo.p, 0.0)
    pred = yaw_pose(3.1, -1.9, 0.71)
    assert np.allclose((T_mo * tr.odom_pose(pred)).p, pred.p)


def test_time_backwards_restarts_without_a_jump_and_gaps_hold():
    tr = OdomTracker(max_gap_s=0.5)
    tr.update(10 * NS, yaw_pose(0, 0, 0), [1.0, 0, 0], [0, 0, 0])
    _, o1 = tr.update(10 * NS + NS // 10, yaw_pose(0.1, 0, 0), [1.0, 0, 0], [0, 0, 0])
    assert o1.p[0] == pytest.approx(0.1)
    # a gap of 2 s (filter restarted): not integrated, odom holds, map -> odom takes it up
    mo, o2 = tr.update(12 * NS, yaw_pose(5.0, 1.0, 0.3), [1.0, 0, 0], [0, 0, 0])
    assert np.allclose(o2.p, o1.p)
    assert np.allclose((mo * o2).p, [5.0, 1.0, 0.0])
    # the clock jumps back (bag looped): the track goes on from where it was
    mo, o3 = tr.update(1 * NS, yaw_pose(-7.0, 0.0, 0.0), [1.0, 0, 0], [0, 0, 0])
    assert tr.restarts == 1 and np.allclose(o3.p, o2.p)
    with pytest.raises(ValueError, match="non-finite"):
        tr.update(2 * NS, yaw_pose(0, 0, 0), [math.nan, 0, 0], [0, 0, 0])


@settings(max_examples=60, deadline=None)
@given(rpy=st.tuples(*[st.floats(-3.1, 3.1)] * 3), p=st.tuples(*[st.floats(-1e4, 1e4)] * 3),
       v=st.tuples(*[st.floats(-20, 20)] * 3), w=st.tuples(*[st.floats(-3, 3)] * 3),
       dt=st.floats(1e-3, 0.2))
def test_increment_and_composition_on_generated_poses(rpy, p, v, w, dt):
    """Any 3D pose and twist: the increment is a rigid motion no longer than |v| dt, with the
    rotation of the mean rate, and the composition reproduces the pose."""
    inc = body_increment(v, w, v, w, dt)
    assert np.allclose(inc.R @ inc.R.T, np.eye(3), atol=1e-12)
    assert np.linalg.norm(inc.p) <= np.linalg.norm(v) * dt * (1 + 1e-12) + 1e-12
    assert np.allclose(inc.R, exp_so3(np.array(w) * dt))
    tr = OdomTracker()
    T0 = Pose(rpy_to_dcm(*rpy), np.array(p))
    tr.update(0, T0, v, w)
    T1 = T0 * inc * yaw_pose(0.5, -0.2, 0.05)  # motion plus a correction
    mo, ob = tr.update(int(dt * NS), T1, v, w)
    comp = mo * ob
    assert np.allclose(comp.p, T1.p, atol=1e-6 * (1 + np.abs(p).max())) and np.allclose(comp.R, T1.R, atol=1e-9)


def test_set_pose_state_gives_that_pose_back_from_the_filter():
    """nav_at_map_pose (set_pose): a filter initialised with it outputs exactly the pose given
    in map (through geodetic, ECEF and the datum's ENU, computed independently by the core's
    output()), 100 m and 1 km from the datum; velocity kept in the body frame."""
    from mwcv_localization.core.fusion import LooseFusion
    from mwcv_localization.core.frames import nav_at_map_pose
    from mwcv_localization.core.ins import NavState
    from mwcv_localization.core.params import FusionParams

    datum = (math.radians(43.9455), math.radians(-78.8964), 84.0)
    for p_map, rpy in (((100.0, -40.0, 2.0), (0.02, -0.01, 1.2)), ((-700.0, 800.0, -5.0), (0.0, 0.05, -2.5))):
        C_bm = rpy_to_dcm(*rpy)
        like = NavState(datum[0], datum[1], datum[2], np.array([1.0, 0.5, 0.0]), rpy_to_dcm(0, 0, 0.3))
        nav = nav_at_map_pose(datum, p_map, C_bm, like)
        f = LooseFusion(FusionParams(datum="43.9455, -78.8964, 84.0"))
        f.initialize(NS, nav, np.eye(15) * 1e-4)
        out = f.output()
        assert np.allclose(out.position_map_m, p_map, atol=1e-6)
        R = Pose.from_quat(out.position_map_m, out.orientation_map_xyzw).R
        assert np.allclose(R, C_bm, atol=1e-9)
        # body velocity as before (the vehicle keeps moving the way it faces)
        assert np.allclose(out.velocity_body_mps, like.C_bn.T @ like.v_enu_mps, atol=1e-9)
    with pytest.raises(ValueError, match="finite"):
        nav_at_map_pose(datum, (math.nan, 0.0, 0.0), np.eye(3))


def _circle(t: float, v: float = 1.5, r: float = 0.2) -> Pose:
    """Planar pose on a circle (speed v, yaw rate r) at time t: an independent closed form."""
    psi = r * t
    return yaw_pose(v / r * math.sin(psi), v / r * (1.0 - math.cos(psi)), psi)


def test_continuous_prediction_follows_an_exact_prediction_and_bounds_a_jump():
    """A prediction that jumps (a velocity update times the prediction horizon) moves the
    published track by at most the body motion plus the pull; the track then joins the
    prediction; a prediction without jumps is published as it is."""
    v, r, dt, pull = 1.5, 0.2, 0.01, 0.05
    cp = ContinuousPrediction(max_gap_s=1.0, pull_mps=pull, pull_radps=0.01)
    jump = np.array([0.02, 0.0, 0.0])  # 0.1 m/s x 0.2 s of horizon, along the track
    out = []
    for k in range(200):
        t = k * dt
        T = _circle(t, v, r)
        if k >= 100:  # from the update on, the prediction is 2 cm ahead (in its own axes)
            T = T * Pose(np.eye(3), jump)
        P = cp.step(int(round(t * 1e9)), T, [v, 0.0, 0.0], [0.0, 0.0, r])
        out.append((T, P))
    for T, P in out[:100]:  # no jump: published = prediction (the trapezoid is exact on a circle
        assert np.abs(P.p - T.p).max() < 1e-9 and abs(P.yaw - T.yaw) < 1e-9  # at a constant rate)
    steps = [np.linalg.norm(b[1].p - a[1].p) for a, b in zip(out, out[1:])]
    assert max(steps) <= v * dt + pull * dt + 1e-9, max(steps)  # never more than motion + pull
    assert np.linalg.norm(out[100][1].p - out[100][0].p) > 0.019  # the jump was not taken at once
    k_join = 100 + int(np.ceil(0.02 / (pull * dt))) + 1  # 0.4 s at 0.05 m/s
    assert all(np.linalg.norm(P.p - T.p) < 1e-6 for T, P in out[k_join:]), k_join
    assert cp.resets == 0


def test_continuous_prediction_pulls_the_heading_at_its_rate_and_takes_a_reset():
    cp = ContinuousPrediction(pull_radps=0.01, reset_m=1.0, reset_rad=0.2)
    dt = 0.01
    assert cp.step(0, yaw_pose(0, 0, 0.0), [0, 0, 0], [0, 0, 0]) is not None
    P = cp.step(10_000_000, yaw_pose(0, 0, math.radians(1.0)), [0, 0, 0], [0, 0, 0])
    assert abs(P.yaw - 0.01 * dt) < 1e-12  # a 1 deg correction: 0.1 mrad per 10 ms step
    assert cp.step(10_000_000, yaw_pose(0, 0, 0.0), [0, 0, 0], [0, 0, 0]) is None  # not newer
    assert cp.step(5_000_000, yaw_pose(0, 0, 0.0), [0, 0, 0], [0, 0, 0]) is None  # older
    P = cp.step(20_000_000, yaw_pose(3.0, 0, 0.0), [0, 0, 0], [0, 0, 0])  # re-initialised 3 m away
    assert np.allclose(P.p, [3.0, 0.0, 0.0]) and cp.resets == 1
    cp.reset()
    P = cp.step(1_000_000, yaw_pose(0.5, 0, 0.3), [0, 0, 0], [0, 0, 0])  # after a reset: as it is
    assert np.allclose(P.p, [0.5, 0, 0]) and abs(P.yaw - 0.3) < 1e-12
    with pytest.raises(ValueError, match="pull_mps"):
        ContinuousPrediction(pull_mps=0.0)


def test_continuous_prediction_orthonormalises_every_256_outputs_and_stays_a_rotation(monkeypatch):
    """Issue 18: the SVD runs every 256 pulled outputs, as OdomTracker's, not at every one; the
    track's rotation stays orthonormal to rounding in between (3-axis motion, pulled each step)."""
    from mwcv_localization.core import frames

    calls = []

    def counting(R):
        calls.append(1)
        return frames.orthonormalize.__wrapped__(R)

    counting.__wrapped__ = frames.orthonormalize
    monkeypatch.setattr(frames, "orthonormalize", counting)
    cp = ContinuousPrediction(pull_radps=0.01)
    w = np.array([0.3, -0.2, 0.5])
    worst = 0.0
    for k in range(1, 601):
        T = Pose(exp_so3(w * k * 0.01 + 1e-3 * math.sin(k)), np.array([0.01 * k, 0.0, 0.0]))
        P = cp.step(k * 10_000_000, T, [1.0, 0.0, 0.0], w)
        worst = max(worst, float(np.abs(P.R @ P.R.T - np.eye(3)).max()))
    assert len(calls) == 599 // 256  # the first step takes the prediction as it is
    assert worst < 1e-13
