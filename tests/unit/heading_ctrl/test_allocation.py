"""The limit-aware design (beyond the thesis): allocation checked against linear programming and
least squares, the virtual plant's zeros against polynomial algebra, the sampled loop against
python-control, and the limit by construction on every scenario."""
import numpy as np
import pytest
from numpy.polynomial import polynomial as P
from scipy import optimize

from mwcv_heading_ctrl.core import designs, metrics, scenarios
from mwcv_heading_ctrl.core.allocation import AllocatedPid, AllocGains, allocate, allocation_vector
from mwcv_heading_ctrl.core.analysis import closed_loop_matrix
from mwcv_heading_ctrl.core.simulate import simulate
from mwcv_msgs_py.plant_model import THESIS_TFS, WHEELS, HeadingPlant, PlantModel

G = PlantModel().dc_gains()


@pytest.mark.parametrize("v", [-38.0, -10.0, 0.5, 25.0, 38.8])
def test_minmax_allocation_minimises_the_largest_command(v):
    """min t s.t. g.u = v, -t <= u_i <= t (scipy linprog) has the value of our allocation."""
    c = np.r_[np.zeros(4), 1.0]
    A_ub = np.block([[np.eye(4), -np.ones((4, 1))], [-np.eye(4), -np.ones((4, 1))]])
    res = optimize.linprog(c, A_ub=A_ub, b_ub=np.zeros(8), A_eq=np.r_[G, 0.0].reshape(1, 5), b_eq=[v],
                           bounds=[(None, None)] * 5)
    u, achieved = allocate(v, G, limit=3.0)
    assert achieved == pytest.approx(v, abs=1e-9)
    assert np.abs(u).max() == pytest.approx(res.fun, rel=1e-7)


@pytest.mark.parametrize("v", [5.0, 20.0, 30.0, 36.0, 38.8, 80.0])
def test_pinv_with_redistribution_reaches_full_authority_within_the_limit(v):
    u, achieved = allocate(v, G, limit=3.0, method="pinv")
    reach = np.abs(G).sum() * 3.0
    assert np.abs(u).max() <= 3.0 + 1e-12
    assert achieved == pytest.approx(min(v, reach), abs=1e-9)
    if v <= 3.0 * G @ G / np.abs(G).max():  # nothing saturates: least squares
        np.testing.assert_allclose(u, np.linalg.lstsq(G.reshape(1, 4), [v], rcond=None)[0], atol=1e-12)


def _virtual_plant_zeros(a, lag_s=0.0):
    """Zeros of sum_i a_i G_i(s) (R2's share through 1/(lag s + 1)) by polynomial algebra."""
    gn = [np.array(THESIS_TFS[w][0])[::-1] for w in WHEELS]
    gd = [np.array(THESIS_TFS[w][1])[::-1] for w in WHEELS]
    lag = np.array([1.0, lag_s])  # ascending: 1 + lag s
    num = np.zeros(1)
    for i in range(4):
        t = a[i] * gn[i]
        for j in range(4):
            if j != i:
                t = P.polymul(t, gd[j])
        t = t if i == 1 else P.polymul(t, lag)
        num = P.polyadd(num, t)
    return P.polyroots(np.trim_zeros(num, "b"))


@pytest.mark.parametrize("lag_s", [0.0, 2.0])
def test_virtual_plant_has_no_right_half_plane_zero(lag_s):
    assert np.roots(THESIS_TFS["r2"][0]).real.max() > 0.16  # G_R2 alone: +0.163 rad/s
    for method in ("minmax", "pinv"):
        z = _virtual_plant_zeros(allocation_vector(G, method), lag_s)
        assert z.real.max() < -0.05, (method, z)


def test_sampled_virtual_loop_matches_python_control():
    """Closed loop of the PI + lag + allocation (our assembly) vs python-control's interconnection
    of the c2d'd wheels with v(z) = (kp + ki h z/(z-1)) e, u = a v, R2's share through
    (1-lam) z/(z-lam)."""
    import control as ct
    dt, kp, ki, lag = 0.01, 15.0, 15.0, 2.0
    c = AllocatedPid(AllocGains(kp, ki, 0.0, 0.05, "minmax", lag), dt)
    ours = np.linalg.eigvals(closed_loop_matrix(PlantModel(), c.linear_ss(), dt))
    lam = np.exp(-dt / lag)
    a = allocation_vector(G)
    Cv = ct.ss(ct.tf([kp + ki * dt, -kp], [1, -1], dt))
    F = ct.ss(ct.tf([1 - lam, 0], [1, -lam], dt))
    share = ct.append(*[ct.ss([], [], [], [[a[i]]], dt) if i != 1 else a[1] * F for i in range(4)])
    plant = ct.ss([], [], [], np.ones((1, 4)), dt) * ct.append(
        *[ct.c2d(ct.ss(ct.tf(*THESIS_TFS[w])), dt, "zoh") for w in WHEELS])
    L = plant * share * ct.ss([], [], [], np.ones((4, 1)), dt) * Cv
    theirs = ct.feedback(L, 1).poles()
    # ours also has the (unused, kd = 0) derivative filter state at z = tf/(tf+dt) and the
    # delayed-e state at 0: neither is connected to the loop
    al = 0.05 / (0.05 + dt)
    ours = np.delete(ours, np.argmin(np.abs(ours - al)))
    ours = ours[np.abs(ours) > 1e-9]
    assert len(ours) == len(theirs)
    np.testing.assert_allclose(np.real(np.poly(ours)), np.real(np.poly(theirs)), atol=1e-8)


@pytest.mark.parametrize("name, method, limit", [
    *[(n, "minmax", 3.0) for n in scenarios.SCENARIOS],
    ("unreachable", "minmax", 3.0), ("unreachable", "minmax", 1.0), ("unreachable", "pinv", 3.0),
    ("noise", "pinv", 3.0), ("sine35", "pinv", 1.0)])
def test_commands_never_exceed_the_limit(name, method, limit):
    import dataclasses
    sc = scenarios.get("step25" if name == "unreachable" else name)
    if name == "unreachable":  # 60 deg: beyond the 38.8 deg the plant can hold at limit 3
        sc = dataclasses.replace(sc, step_deg=60.0)
    c = AllocatedPid(AllocGains(method=method), 0.02, limit)
    run = simulate(c, sc, 0.02, plant_limit=np.inf)  # the plant would not clip
    assert np.abs(run.u).max() <= limit + 1e-12
    assert np.abs(run.u).max() > 0.3 * limit  # and it does use the authority


def _recovery_time(controller, limit=3.0, dt=0.01):
    """Unreachable 60 deg for 20 s, then back to 0: time to come within 1 deg of 0 for good."""
    plant = HeadingPlant(dt_s=dt, actuator_limit=limit)
    for _ in range(int(20 / dt)):
        plant.step(controller.step(60.0, plant.heading_deg))
    err = []
    for _ in range(int(60 / dt)):
        plant.step(controller.step(0.0, plant.heading_deg))
        err.append(abs(plant.heading_deg))
    err = np.array(err)
    bad = np.flatnonzero(err > 1.0)
    return (bad[-1] + 1) * dt if bad.size else 0.0


class _ClippedPi:
    """The same virtual PI without anti-windup (integrator keeps integrating when clipped)."""

    def __init__(self, kp, ki, dt, limit):
        self.kp, self.ki, self.dt, self.limit, self.i = kp, ki, dt, limit, 0.0
        self.a = allocation_vector(G)

    def step(self, ref, meas):
        e = ref - meas
        self.i += self.ki * self.dt * e
        return np.clip(self.a * (self.kp * e + self.i), -self.limit, self.limit)


def test_anti_windup_recovers_from_an_unreachable_reference():
    t_aw = _recovery_time(AllocatedPid(AllocGains(r2_lag_s=0.0), 0.01, 3.0))
    t_naive = _recovery_time(_ClippedPi(15.0, 15.0, 0.01, 3.0))
    assert t_aw < 2.0
    assert t_naive > 5.0 * t_aw


def test_bumpless_restart_continues_the_applied_command():
    c = AllocatedPid(AllocGains(), 0.01, 3.0)
    u0 = allocate(12.0, G, 3.0)[0]
    c.reset_bumpless(u0, ref_deg=5.0, meas_deg=5.0)
    np.testing.assert_allclose(c.step(5.0, 5.0), u0, atol=1e-12)


@pytest.mark.parametrize("lag_s", [2.0, 0.5, 0.0])
def test_bumpless_restart_continues_a_command_whose_r2_share_lags(lag_s):
    """issue 16: on a turn R2's lagged share is behind the virtual command, so g . u is not the
    virtual command; a restart from such a command (after a stale hold, or a stall of the node)
    must continue every wheel's command, not re-allocate g . u (0.15 units on R1/L1/L2 here)."""
    c = AllocatedPid(AllocGains(r2_lag_s=lag_s), 0.01, 3.0)
    for k in range(300):  # a reference ramp of 8 deg/s, the heading 0.5 deg behind
        r = 8.0 * k * 0.01
        u = c.step(r, r - 0.5)
    assert lag_s == 0.0 or abs(c.v_r2 - c.v) > 1.0  # R2's share well behind
    fresh = AllocatedPid(AllocGains(r2_lag_s=lag_s), 0.01, 3.0)
    fresh.reset_bumpless(u, ref_deg=r + 0.08, meas_deg=r + 0.08 - 0.6)
    u1 = fresh.step(r + 0.08, r + 0.08 - 0.6)
    # continuous to one step's integral share, ki h e a_i (0.007 units), against 0.15 re-allocated
    one_step = 15.0 * 0.01 * 0.6 * np.max(np.abs(fresh.a))
    assert np.max(np.abs(u1 - u)) <= 1.01 * one_step, (u1, u)


def test_under_the_limit_it_beats_the_thesis_designs_where_the_docs_say():
    """Claims of docs/controllers.md (25 deg step and noise, limit 3, 500 Hz, in-process; the
    runs shortened to 10 s and 15 s, which hold every settling time and the noise window)."""
    import dataclasses
    dt = 0.002
    short = {"step25": dict(duration_s=10.0), "noise": dict(duration_s=15.0, window_s=(5.0, 15.0))}

    def fig(name, sc_name):
        sc = dataclasses.replace(scenarios.get(sc_name), **short[sc_name])
        d = designs.build(name)
        r = simulate(d.make(dt, 3.0), sc, dt, 3.0)
        return metrics.compute(sc, r.t, r.r, r.y, r.u)

    a, p, h = (fig(n, "step25") for n in ("alloc", "pid", "hinf_published"))
    assert a["settling_time_s"] < 0.8 * p["settling_time_s"] and a["settling_time_s"] < 0.2 * h["settling_time_s"]
    assert a["overshoot_pct"] < 0.5 < h["overshoot_pct"]
    an, pn, hn = (fig(n, "noise") for n in ("alloc", "pid", "hinf_published"))
    assert an["u_variance"] < 0.6 * pn["u_variance"] and an["u_variance"] < 0.4 * hn["u_variance"]


def test_bad_alloc_options_name_the_parameter():
    with pytest.raises(ValueError, match="'alloc_method' must be one of minmax, pinv, got 'magic'"):
        designs.build("alloc", alloc_method="magic")
    with pytest.raises(ValueError, match="allocation method"):
        AllocGains(method="magic")
    with pytest.raises(ValueError, match="alloc gain kp"):
        designs.build("alloc", alloc_kp=-1.0)
    with pytest.raises(ValueError, match="r2_lag_s"):
        designs.build("alloc", alloc_r2_lag_s=float("nan"))
