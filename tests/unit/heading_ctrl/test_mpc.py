"""The mpc heading controller (issue 21): the QP against independent computations, the
constraints, offset-free tracking, the closed-loop acceptance figures, the fallback and the
minimum-time bound."""
from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import optimize

from mwcv_heading_ctrl.core import designs, metrics, scenarios
from mwcv_heading_ctrl.core.mpc import MpcController, MpcWeights
from mwcv_heading_ctrl.core.simulate import simulate
from mwcv_heading_ctrl.eval import run_inprocess
from mwcv_msgs_py.plant_model import THESIS_TFS, PlantModel

DT = 0.01
EXACT = MpcWeights(time_budget_s=math.inf, eps=1e-7, max_iter=20000)  # tight solves for comparisons


def _run(scenario, weights=None, limit=3.0, model=None, delay=0, duration_s=None, **kw):
    c = MpcController(weights or MpcWeights(time_budget_s=math.inf, **kw), DT, limit)
    sc = scenarios.get(scenario)
    if duration_s:
        sc = dataclasses.replace(sc, duration_s=duration_s)
    run = simulate(c, sc, DT, limit, delay, model=model)
    return c, run, metrics.compute(sc, run.t, run.r, run.y, run.u)


@functools.cache
def _default_metrics(scenario: str) -> dict:
    """The metrics of the default MPC (limit 3, no delay) on ``scenario``, computed once per
    module: the step25 run (2000 QP solves) is asserted on by two tests (issue 18: suite time).
    Tests only read the dict."""
    return _run(scenario)[2]


@functools.cache
def _alloc_metrics(scenario: str) -> dict:
    return run_inprocess("alloc", scenario, 100.0, 3.0, check_stability=False).metrics


# the two tests that read the step25 runs above from the cache: one worker (tests/conftest.py;
# dispatched apart, a second worker ran the 2000 QP solves again)
_SAME_WORKER = pytest.mark.xdist_group("test_mpc:step25")


def test_unconstrained_mpc_is_the_lqr_of_python_control():
    """Without active constraints the first move is u~ = -K [x~; u~_prev] with K the
    infinite-horizon LQR (python-control dlqr with the du penalty's cross term)."""
    import control as ct
    for w in (MpcWeights(), MpcWeights(q=5.0, r=0.1, s=0.0, horizon_steps=5)):
        c = MpcController(w, DT, solver=False)
        n, m = 8, 4
        A, B = c.A, c.B
        Aa = np.block([[A, np.zeros((n, m))], [np.zeros((m, n + m))]])
        Ba = np.vstack([B, np.eye(m)])
        Q = w.q * c.C.T @ c.C
        Q = 0.5 * (Q + Q.T)
        K, _, _ = ct.dlqr(Aa, Ba, np.block([[Q, np.zeros((n, m))], [np.zeros((m, n)), w.s * np.eye(m)]]),
                          (w.r + w.s) * np.eye(m), np.vstack([np.zeros((n, m)), -w.s * np.eye(m)]))
        np.testing.assert_allclose(c.unconstrained_gain(), K, rtol=1e-6, atol=1e-6 * np.abs(K).max())


def _cost_by_simulation(U, c: MpcController, x0, up, us, xs):
    """The MPC cost written out by simulating the model (absolute variables), independent of
    the condensed matrices."""
    w, N = c.w, c.N
    U = U.reshape(N, 4)
    x, J, prev = x0.copy(), 0.0, up
    for k in range(N):
        if k:
            J += w.q * float(c.C[0] @ (x - xs)) ** 2
        J += w.r * np.sum((U[k] - us) ** 2) + w.s * np.sum((U[k] - prev) ** 2)
        x = c.A @ x + c.B @ U[k]
        prev = U[k]
    xi = np.r_[x - xs, prev - us]
    return J + xi @ c.P @ xi


def test_constrained_first_move_matches_a_general_bounded_minimiser():
    """A 25 deg error far beyond what the box allows: OSQP's move equals L-BFGS-B's minimiser of
    the same cost computed by simulating the model, and the box is active."""
    w = MpcWeights(horizon_steps=8, time_budget_s=math.inf, eps=1e-8, max_iter=50000)
    c = MpcController(w, DT, 3.0)
    u = c.step(0.0, 0.0)  # at rest
    u = c.step(25.0, 0.0)
    x, d = c.z[:8].copy(), float(c.z[-1])
    us = c.target(25.0, d)
    xs = c._Xs @ us
    up = np.zeros(4)  # the previous command (first step: zero)
    res = optimize.minimize(_cost_by_simulation, np.zeros(4 * c.N), args=(c, x, up, us, xs), method="L-BFGS-B",
                            bounds=[(-3.0, 3.0)] * (4 * c.N), options={"maxiter": 20000, "ftol": 1e-15, "gtol": 1e-10})
    np.testing.assert_allclose(u, res.x[:4], atol=2e-3)
    assert np.sum(np.abs(np.abs(u) - 3.0) < 1e-6) >= 3  # the limit is what shapes this move


@settings(max_examples=8, deadline=None)
@given(ref=st.floats(-60.0, 60.0), limit=st.floats(0.5, 5.0), rate=st.sampled_from([0.0, 20.0, 100.0]),
       noise=st.booleans())
def test_commands_never_exceed_the_limit_or_the_rate(ref, limit, rate, noise):
    # with a rate limit OSQP needs hundreds of iterations (docs): a generous cap, no fallback
    w = MpcWeights(time_budget_s=math.inf, rate_limit=rate, horizon_steps=10, max_iter=20000)
    c = MpcController(w, DT, limit)
    rng = np.random.default_rng(1)
    meas, u_prev = 0.0, np.zeros(4)
    from mwcv_msgs_py.plant_model import HeadingPlant
    plant = HeadingPlant(dt_s=DT, actuator_limit=math.inf)
    for k in range(80):
        u = c.step(ref if k > 5 else 0.0, plant.heading_deg + (rng.normal(0, 0.5) if noise else 0.0))
        assert np.all(np.abs(u) <= limit)
        if rate:
            # exactly: OSQP alone meets the rate rows only to its tolerance (3e-3 seen here)
            assert np.all(np.abs(u - u_prev) <= rate * DT + 1e-12), (k, u - u_prev)
        u_prev = u
        plant.step(u)
    assert c.fallbacks == 0


def test_unconstrained_closed_loop_is_its_linear_model():
    """The stability check's model: the unconstrained MPC with its observer (linear_ss) in a
    hand-built loop reproduces the simulated loop of the core (no limit, output disturbance)."""
    c = MpcController(EXACT, DT, math.inf)
    sc = scenarios.get("impulse")
    run = simulate(c, sc, DT, math.inf, 0)
    Ac, Bc, Cc, Dc = MpcController(EXACT, DT, solver=False).linear_ss()
    Ap, Bp, Cp = PlantModel().discretize(DT)
    # from rest with y_0 = 0 the core's start (measurement into the disturbance) is the zero state
    x, xc = np.zeros(8), np.zeros(Ac.shape[0])
    y = np.empty(run.t.size)
    d = sc.disturbance(run.t)
    for k in range(run.t.size):
        y[k] = float(Cp[0] @ x) + d[k]
        e = -y[k]  # r = 0
        u = Cc @ xc + Dc[:, 0] * e
        xc = Ac @ xc + Bc[:, 0] * e
        x = Ap @ x + Bp @ u
    assert np.ptp(y) > 5.0  # the disturbance does move the loop
    np.testing.assert_allclose(run.y, y, atol=1e-4)


@_SAME_WORKER
def test_step_at_the_limit_meets_the_acceptance_and_beats_alloc_in_tracking():
    step = _default_metrics("step25")
    assert step["settling_time_s"] <= 0.48 and step["overshoot_pct"] <= 2.0, step
    assert step["max_abs_u"] <= 3.0
    for sc in ("sine35", "circle"):
        m = _default_metrics(sc)
        alloc = _alloc_metrics(sc)
        assert m["rms_error_deg"] < alloc["rms_error_deg"], (sc, m["rms_error_deg"], alloc["rms_error_deg"])


@pytest.mark.parametrize("wheel", ["r1", "r2", "l1", "l2"])
@pytest.mark.parametrize("factor", [0.8, 1.2])
def test_offset_free_with_a_wrong_gain_in_the_plant(wheel, factor):
    tfs = {k: (np.array(nu) * (factor if k == wheel else 1.0), np.array(de)) for k, (nu, de) in THESIS_TFS.items()}
    # the disturbance estimate absorbs R2's gain error in ~10 s (observer sigma_y 0.5 deg)
    _, run, m = _run("step25", model=PlantModel(tfs), duration_s=14.0)
    assert abs(m["steady_state_error_deg"]) < 0.1
    assert m["overshoot_pct"] < 5.0 and m["settling_time_s"] < 2.0  # stable, and still fast
    assert np.max(np.abs(run.y - run.r)[run.t > 12.0]) < 0.1


def test_offset_free_under_a_constant_output_disturbance():
    _, run, m = _run("impulse", duration_s=6.0)
    assert abs(m["steady_state_error_deg"]) < 0.01
    assert m["reject_95_s"] < 0.5


def test_a_failed_or_late_solve_gives_the_alloc_command():
    # every solve late: the run is alloc's, exactly (the first fallback starts from rest)
    sc = dataclasses.replace(scenarios.get("step25"), duration_s=4.0)
    c = designs.build("mpc", mpc_time_budget_s=1e-9).make(DT, 3.0)
    run = simulate(c, sc, DT, 3.0, 0)
    assert c.fallbacks == run.t.size
    ra = simulate(designs.build("alloc").make(DT, 3.0), sc, DT, 3.0, 0)
    np.testing.assert_allclose(run.u, ra.u, atol=1e-12)
    # one failed solve in the middle of the transient: alloc continues from the last command
    c = MpcController(MpcWeights(time_budget_s=math.inf), DT, 3.0)
    orig = c._solver.solve
    calls = [0]

    def flaky(**kw):
        calls[0] += 1
        res = orig(**kw)
        if calls[0] == 130:
            res.info.status_val = 7  # OSQP_MAX_ITER_REACHED
        return res
    c._solver.solve = flaky
    run = simulate(c, sc, DT, 3.0, 0)
    assert c.fallbacks == 1
    assert np.all(np.abs(run.u) <= 3.0)
    assert metrics.compute(sc, run.t, run.r, run.y, run.u)["settling_time_s"] <= 0.6


def test_stability_check_covers_the_mpc_and_its_fallback():
    d = designs.build("mpc")
    alloc = designs.build("alloc").max_stable_dt(delay_steps=1)
    dmax = d.max_stable_dt(delay_steps=1)
    assert dmax <= alloc + 1e-12 and dmax > 0.01  # accepted at 100 Hz, limited by the fallback here


def test_bad_mpc_options_name_the_parameter():
    with pytest.raises(ValueError, match="horizon_steps"):
        designs.build("mpc", mpc_horizon_steps=0).make(DT, 3.0)
    with pytest.raises(ValueError, match="sigma_y"):
        designs.build("mpc", mpc_sigma_y=-1.0)
    with pytest.raises(ValueError, match="r and s"):
        designs.build("mpc", mpc_r=0.0, mpc_s=0.0)


@_SAME_WORKER
def test_minimum_time_bound_is_below_every_controller_and_holds_the_band():
    from mwcv_heading_ctrl.core.min_time import min_settling_time
    r = min_settling_time(25.0, 3.0, n_move=20, n_hold=60)
    assert r.status == "solved" and r.band_violation_deg < 0.05
    assert np.all(np.abs(r.u) <= 3.0 + 1e-7)
    # no controller settles faster than the bound (mpc and alloc at 100 Hz, no delay)
    m = _default_metrics("step25")
    assert r.T_s <= m["settling_time_s"] + DT
    assert r.T_s < _alloc_metrics("step25")["settling_time_s"]
    # and no trajectory can enter the band sooner: with |u_i| <= U the heading at T is at most
    # U sum_i int_0^T |h_i| (h_i: G_i's impulse response; bang-bang on each sign change)
    from scipy import signal
    t = np.linspace(0.0, 1.0, 10001)
    reach = sum(np.cumsum(np.abs(signal.impulse(THESIS_TFS[w], T=t)[1])) * (t[1] - t[0]) for w in THESIS_TFS)
    t_reach = t[np.argmax(3.0 * reach >= 24.5)]
    assert t_reach - 1e-3 <= r.T_s
    # ... and here that necessary condition is also sufficient: the OCP meets it within 1 %
    # (a bang-bang move on each wheel's response sign that then holds the band)
    assert r.T_s <= 1.01 * t_reach


def test_restart_without_a_gap_changes_nothing_and_the_fallback_does_not_kick():
    """The node restarts a controller bumplessly when fresh input returns: for the mpc a restart
    mid-turn (the mission's stale bursts) keeps the observer, so without a gap the run is the
    same; and an isolated fallback step stays near the last command (no single-wheel kick)."""
    sc = dataclasses.replace(scenarios.get("step25"), duration_s=3.0)
    ref = simulate(MpcController(MpcWeights(time_budget_s=math.inf), DT, 3.0), sc, DT, 3.0, 0)

    class Restarted(MpcController):
        def step(self, r, m):
            if self.steps == 125:  # mid-transient
                self.reset_bumpless(self.u, r, m)
            return super().step(r, m)
    run = simulate(Restarted(MpcWeights(time_budget_s=math.inf), DT, 3.0), sc, DT, 3.0, 0)
    np.testing.assert_allclose(run.u, ref.u, atol=1e-6)
    c = MpcController(MpcWeights(time_budget_s=math.inf), DT, 3.0, fallback_gains=designs.build("alloc").make(
        DT, 3.0).gains)
    orig = c._solver.solve

    def flaky(**kw):
        res = orig(**kw)
        if c.steps == 250:  # settled: the MPC holds a command alloc would allocate differently
            res.info.status_val = 7
        return res
    c._solver.solve = flaky
    run = simulate(c, sc, DT, 3.0, 0)
    k = 250
    assert c.fallbacks == 1
    assert np.max(np.abs(run.u[k] - run.u[k - 1])) < 0.05
    assert np.max(np.abs(run.u[k] - c.a * float(c.g_dc @ run.u[k - 1]))) > 0.1  # alloc alone would kick
