"""PID bank and loop analysis: closed loops checked against independent polynomial algebra and
python-control, and closed-loop behaviour on the plant core."""
import numpy as np
import pytest
from numpy.polynomial import polynomial as P

from mwcv_heading_ctrl.core.analysis import closed_loop_matrix, max_stable_dt, spectral_radius
from mwcv_heading_ctrl.core.pid import TABLE_8_1, PidBank, PidGains
from mwcv_msgs_py.plant_model import THESIS_TFS, WHEELS, HeadingPlant, PlantModel

KP, KI, KD = (np.array(TABLE_8_1[k]) for k in ("kp", "ki", "kd"))


def _char_poly(c_nums, c_den):
    """Closed-loop characteristic polynomial of psi = sum G_i C_i e, e = -psi, with every C_i
    sharing the denominator c_den (coefficients in descending powers)."""
    gn = [np.array(THESIS_TFS[w][0])[::-1] for w in WHEELS]  # ascending for numpy.polynomial
    gd = [np.array(THESIS_TFS[w][1])[::-1] for w in WHEELS]
    cd = np.array(c_den)[::-1]
    den_all = cd
    for d in gd:
        den_all = P.polymul(den_all, d)
    num_all = np.zeros(1)
    for i in range(4):
        term = P.polymul(gn[i], np.array(c_nums[i])[::-1])
        for j in range(4):
            if j != i:
                term = P.polymul(term, gd[j])
        num_all = P.polyadd(num_all, term)
    return P.polyadd(den_all, num_all)


def test_ideal_form_is_unstable_parallel_is_stable():
    """Thesis eq. 8-1 read literally (Ki as integral time) vs as gains, no derivative filter."""
    parallel = [[kd, kp, ki] for kp, ki, kd in zip(KP, KI, KD)]  # (kd s^2 + kp s + ki)/s
    ideal = [[kp * ki * kd, kp * ki, kp] for kp, ki, kd in zip(KP, KI, KD)]  # kp(Ti Td s^2+Ti s+1)/(Ti s)
    ideal = [np.array(c) / ki for c, ki in zip(ideal, KI)]  # shared denominator s
    roots_par = np.roots(_char_poly(parallel, [1.0, 0.0])[::-1])
    roots_ideal = np.roots(_char_poly(ideal, [1.0, 0.0])[::-1])
    assert roots_par.real.max() < 0.0
    assert roots_ideal.real.max() > 0.0


def _discrete_char_poly(dt, tf_s):
    """Same loop sampled: ZOH plant (python-control c2d), backward-Euler PID, by polynomials."""
    import control as ct
    a, b = tf_s / (tf_s + dt), 1.0 / (tf_s + dt)
    gd = [ct.c2d(ct.tf(*THESIS_TFS[w]), dt, method="zoh") for w in WHEELS]
    # C_i(z) = kp + ki dt z/(z-1) + kd b (z-1)/(z-a); common denominator (z-1)(z-a)
    den_c = np.polymul([1, -1], [1, -a])
    nums = []
    for kp, ki, kd in zip(KP, KI, KD):
        n = kp * den_c + ki * dt * np.polymul([1, 0], [1, -a]) + kd * b * np.polymul([1, -1], [1, -1])
        nums.append(n)
    den_all = den_c
    for g in gd:
        den_all = np.polymul(den_all, g.den[0][0])
    num_all = np.zeros(1)
    for i, g in enumerate(gd):
        term = np.polymul(g.num[0][0], nums[i])
        for j, h in enumerate(gd):
            if j != i:
                term = np.polymul(term, h.den[0][0])
        num_all = np.polyadd(num_all, term)
    return np.polyadd(den_all, num_all)


@pytest.mark.parametrize("dt", [0.005, 0.01, 0.03])
def test_sampled_loop_poles_match_python_control(dt):
    gains = PidGains.thesis(tf_s=0.2)
    M = closed_loop_matrix(PlantModel(), PidBank(gains, dt).linear_ss(), dt)
    eig = np.linalg.eigvals(M)
    eig = eig[np.abs(eig) > 1e-9]  # the delayed-e state adds an exact zero
    cp = _discrete_char_poly(dt, 0.2)
    cp = cp / cp[0]
    # roots clustered near z = 1 are ill-conditioned to find, but the polynomial built from the
    # eigenvalues is well-conditioned: compare coefficients
    assert len(eig) == len(cp) - 1
    np.testing.assert_allclose(np.real(np.poly(eig)), cp, atol=1e-9)


def _simulate_linear(dt, delay, n, tf_s=0.2):
    """Unclipped loop from a 1 deg initial error; returns |psi - ref| history."""
    plant = HeadingPlant(dt_s=dt, actuator_limit=np.inf)
    bank = PidBank(PidGains.thesis(tf_s=tf_s), dt)
    queue = [np.zeros(4)] * delay
    err = np.empty(n)
    for k in range(n):
        u = bank.step(1.0, plant.heading_deg)
        queue.append(u)
        plant.step(queue.pop(0))
        err[k] = abs(1.0 - plant.heading_deg)
    return err


@pytest.mark.parametrize("delay", [0, 1])
def test_max_stable_dt_separates_stable_from_unstable_simulations(delay):
    gains = PidGains.thesis(tf_s=0.2)
    dmax = max_stable_dt(PlantModel(), lambda h: PidBank(gains, h).linear_ss(), delay_steps=delay)
    assert 1e-3 < dmax < 0.2
    ok = _simulate_linear(0.9 * dmax, delay, int(60 / dmax))
    bad = _simulate_linear(1.1 * dmax, delay, int(60 / dmax))
    assert ok[-50:].max() < 0.05  # converged onto the reference
    assert bad[-50:].max() > 10.0  # diverging


def test_step_settles_without_steady_state_error_within_limit():
    dt, limit = 0.01, 3.0
    plant = HeadingPlant(dt_s=dt, actuator_limit=limit)
    bank = PidBank(PidGains.thesis(), dt, limit=limit)
    umax = 0.0
    y = []
    for _ in range(int(30 / dt)):
        u = bank.step(25.0, plant.heading_deg)
        umax = max(umax, np.abs(u).max())
        plant.step(u)
        y.append(plant.heading_deg)
    y = np.array(y)
    assert umax <= limit
    assert np.abs(y[-int(5 / dt):] - 25.0).max() < 0.1  # integral action: no offset


def _recovery_time(anti_windup: bool) -> float:
    """Unreachable 60 deg for 20 s, then back to 0: time to come within 1 deg of 0."""
    dt, limit = 0.01, 3.0
    plant = HeadingPlant(dt_s=dt, actuator_limit=limit)
    bank = PidBank(PidGains.thesis(), dt, limit=limit if anti_windup else np.inf)
    for _ in range(int(20 / dt)):
        plant.step(np.clip(bank.step(60.0, plant.heading_deg), -limit, limit))
    for k in range(int(200 / dt)):
        plant.step(np.clip(bank.step(0.0, plant.heading_deg), -limit, limit))
        if k > 10 and abs(plant.heading_deg) < 1.0:
            rest = [abs(plant.heading_deg)]
            # must stay there for 2 s
            for _ in range(int(2 / dt)):
                plant.step(np.clip(bank.step(0.0, plant.heading_deg), -limit, limit))
                rest.append(abs(plant.heading_deg))
            if max(rest) < 1.0:
                return k * dt
    return np.inf


def test_anti_windup_recovers_faster_than_a_winding_integrator():
    t_aw = _recovery_time(True)
    t_naive = _recovery_time(False)
    assert t_aw < 5.0
    assert t_naive > 2.0 * t_aw


def test_bumpless_transfer_continues_the_applied_command():
    bank = PidBank(PidGains.thesis(), 0.01, limit=3.0)
    u0 = np.array([0.5, -0.2, 1.0, 0.7])
    bank.reset_bumpless(u0, ref_deg=5.0, meas_deg=4.0)
    u1 = bank.step(5.0, 4.0)
    # only one sample of integral action separates the two
    np.testing.assert_allclose(u1, np.clip(u0 + KI * 0.01 * 1.0, -3, 3), atol=1e-12)


def test_bad_gains_rejected():
    with pytest.raises(ValueError, match="kp"):
        PidGains([1, 2, 3], KI, KD)
    with pytest.raises(ValueError, match="finite"):
        PidGains([1, 2, 3, np.nan], KI, KD)
    with pytest.raises(ValueError, match="tf_s"):
        PidGains(KP, KI, KD, tf_s=0.0)
    with pytest.raises(ValueError, match="dt_s"):
        PidBank(PidGains.thesis(), 0.0)


def test_spectral_radius_reports_instability_with_delay_at_slow_rate():
    gains = PidGains.thesis()
    f = lambda h: PidBank(gains, h).linear_ss()  # noqa: E731
    assert spectral_radius(PlantModel(), f, 0.01, delay_steps=1) < 1.0
    assert spectral_radius(PlantModel(), f, 0.05, delay_steps=1) > 1.0


def _python_control_step(b: float, c: float, tf_s: float, step_deg: float, t: np.ndarray) -> np.ndarray:
    """Unlimited step response of the continuous 2-DOF PID loop, built with python-control alone:
    u_i = Cr_i r - Cy_i psi, Cr_i = Kp b + Ki/s + Kd c s/(Tf s + 1), Cy_i the same with b = c = 1,
    psi = sum_i G_i u_i, so psi/r = (sum G_i Cr_i) / (1 + sum G_i Cy_i)."""
    import control as ct
    s = ct.tf("s")
    gr = gy = 0
    for w, kp, ki, kd in zip(WHEELS, KP, KI, KD):
        g = ct.tf(*THESIS_TFS[w])
        gr = gr + ct.ss(g * (kp * b + ki / s + kd * c * s / (tf_s * s + 1)))
        gy = gy + ct.ss(g * (kp + ki / s + kd * s / (tf_s * s + 1)))
    loop = ct.series(gr, ct.feedback(ct.ss(ct.tf([1.0], [1.0])), gy))
    return step_deg * ct.step_response(loop, T=t).outputs.squeeze()


@pytest.mark.parametrize("b,c", [(1.0, 0.0), (1.0, 1.0), (0.5, 0.5)])
def test_setpoint_weighted_step_matches_an_independent_python_control_simulation(b, c):
    """The bank's unlimited 25 deg step (backward Euler at 1 ms, no delay) follows python-control's
    continuous simulation of the same 2-DOF loop, and its 2 % settling time agrees. The weights
    matter: derivative on the measurement (c = 0) settles in ~6 s, on the error (c = 1) in ~0.2 s
    (issue 18), so a bank that ignored b or c would be seconds off for one of the pairs."""
    from mwcv_heading_ctrl.core import metrics
    from mwcv_heading_ctrl.core.scenarios import Scenario
    from mwcv_heading_ctrl.core.simulate import simulate
    dt, step, t0 = 0.001, 25.0, 0.1  # the bank sees r = 0 first, then the step (a kick when c > 0)
    sc = Scenario("step", "25 deg step at 0.1 s", 8.0, step_time_s=t0, step_deg=step)
    run = simulate(PidBank(PidGains.thesis(tf_s=0.2, b=b, c=c), dt), sc, dt)
    after = run.t >= t0 - 1e-9
    ref_y = np.zeros_like(run.y)
    ref_y[after] = _python_control_step(b, c, 0.2, step, run.t[after] - run.t[after][0])
    # within a few samples of the kick the one-sample difference of the discrete loop shows
    late = run.t >= t0 + 0.02
    assert np.max(np.abs(run.y[late] - ref_y[late])) < 0.01 * step
    mine = metrics.step_metrics(run.t, run.y, run.r, t0, step)["settling_time_s"]
    theirs = metrics.step_metrics(run.t, ref_y, run.r, t0, step)["settling_time_s"]
    assert mine == pytest.approx(theirs, rel=0.1, abs=0.02)


def test_derivative_on_the_measurement_settles_slowly_and_on_the_error_fast():
    """The figures behind the default c = 1 (docs/controllers.md), from python-control alone."""
    from mwcv_heading_ctrl.core import metrics
    t = np.arange(0.0, 12.0, 0.001)
    r = np.full_like(t, 25.0)
    slow = metrics.step_metrics(t, _python_control_step(1.0, 0.0, 0.2, 25.0, t), r, 0.0, 25.0)["settling_time_s"]
    fast = metrics.step_metrics(t, _python_control_step(1.0, 1.0, 0.2, 25.0, t), r, 0.0, 25.0)["settling_time_s"]
    assert 5.0 < slow < 7.0 and fast < 0.5


def test_setpoint_weights_leave_the_loop_and_its_bumpless_restart_unchanged():
    """b and c change only the reference path: a pure output disturbance (r = 0) gives the same
    commands for any weights, and a bumpless restart continues from the applied command."""
    rng = np.random.default_rng(3)
    meas = np.cumsum(rng.normal(0, 0.3, 300))
    outs = []
    for b, c in [(1.0, 1.0), (0.3, 0.0), (0.0, 0.7)]:
        bank = PidBank(PidGains.thesis(b=b, c=c), 0.01)
        outs.append(np.array([bank.step(0.0, m) for m in meas]))
    np.testing.assert_allclose(outs[1], outs[0], atol=1e-12)
    np.testing.assert_allclose(outs[2], outs[0], atol=1e-12)
    bank = PidBank(PidGains.thesis(b=0.4, c=0.6), 0.01)
    u0 = np.array([0.5, -1.0, 2.0, 0.1])
    bank.reset_bumpless(u0, 12.0, 3.0)
    np.testing.assert_allclose(bank.step(12.0, 3.0), u0 + KI * 0.01 * 9.0, atol=1e-12)
    with pytest.raises(ValueError, match="setpoint weight c"):
        PidGains.thesis(c=1.5)
