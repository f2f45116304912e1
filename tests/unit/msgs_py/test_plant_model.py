"""The ROMWCV plant core against independent computations (scipy step responses, ODE solves)."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate, signal

from mwcv_msgs_py.plant_model import THESIS_TFS, WHEELS, HeadingPlant, PlantModel


@pytest.mark.parametrize("wheel", WHEELS)
def test_plant_single_wheel_step_matches_scipy(wheel):
    num, den = THESIS_TFS[wheel]
    dt = 0.01
    t = np.arange(0, 1501) * dt
    _, y_ref = signal.step(signal.lti(num, den), T=t)  # scipy's time starts at T[0] = 0
    y_ref = y_ref[1:]  # simulate() returns the heading after each step: t = dt, 2 dt, ...
    plant = HeadingPlant(dt_s=dt, actuator_limit=np.inf)
    u = np.zeros((len(t) - 1, 4))
    u[:, WHEELS.index(wheel)] = 1.0
    y = plant.simulate(u)
    np.testing.assert_allclose(y, y_ref, atol=1e-6 * np.max(np.abs(y_ref)))


def test_plant_superposition_of_four_wheels():
    rng = np.random.default_rng(0)
    dt = 0.02
    n = 1000
    U = np.repeat(rng.uniform(-1, 1, (n // 50, 4)), 50, axis=0)  # piecewise constant = exact for ZOH
    t = np.arange(n) * dt
    y_ref = np.zeros(n)
    for i, w in enumerate(WHEELS):
        _, yi, _ = signal.lsim(signal.lti(*THESIS_TFS[w]), U[:, i], t, interp=False)
        y_ref += yi
    plant = HeadingPlant(dt_s=dt, actuator_limit=np.inf)
    y = plant.simulate(U)
    # simulate() returns the output after each step: compare with lsim shifted by one sample
    np.testing.assert_allclose(y[:-1], y_ref[1:], atol=1e-6)


def test_dc_gains_and_holdable_heading():
    g0 = [THESIS_TFS[w][0][-1] / THESIS_TFS[w][1][-1] for w in WHEELS]
    m = PlantModel()
    np.testing.assert_allclose(m.dc_gains(), g0)
    assert m.max_holdable_heading_deg(1.0) == pytest.approx(12.94, abs=0.005)
    assert m.max_holdable_heading_deg(3.0) == pytest.approx(3 * 12.94, abs=0.02)


def test_g_r2_is_non_minimum_phase():
    num = THESIS_TFS["r2"][0]
    z = np.roots(num)
    assert z.real.max() == pytest.approx(1.158 / 7.118)


def test_pose_kinematics_match_ode_integration():
    """x' = U cos(yaw), y' = U sin(yaw), yaw from the TF state, against solve_ivp."""
    dt, U = 0.01, 2.0
    plant = HeadingPlant(dt_s=dt, actuator_limit=np.inf, speed_mps=U, yaw0_rad=0.3)
    u = np.array([-1.0, 0.5, 1.0, 0.8])
    A, B, C = plant.model.state_space()

    def f(_t, s):
        x = s[:-2]
        yaw = 0.3 + np.deg2rad(C[0] @ x)
        return np.concatenate([A @ x + B @ u, [U * np.cos(yaw), U * np.sin(yaw)]])

    T = 10.0
    sol = integrate.solve_ivp(f, (0, T), np.zeros(A.shape[0] + 2), rtol=1e-10, atol=1e-10)
    for _ in range(int(round(T / dt))):
        plant.step(u)
    np.testing.assert_allclose(plant.pos, sol.y[-2:, -1], atol=2e-3)
    np.testing.assert_allclose(plant.heading_deg, C[0] @ sol.y[:-2, -1], atol=1e-8)


def test_yaw_rate_is_derivative_of_yaw():
    plant = HeadingPlant(dt_s=0.001, actuator_limit=np.inf)
    u = np.array([1.0, 0.0, -1.0, 0.5])
    for _ in range(500):
        plant.step(u)
    y0, r = plant.yaw_rad, plant.yaw_rate_radps
    plant.step(u)
    assert (plant.yaw_rad - y0) / 0.001 == pytest.approx(r, rel=2e-3)


def test_commands_clipped_and_nan_zeroed():
    plant = HeadingPlant(actuator_limit=2.0)
    u, sat = plant.clip([5.0, -7.0, np.nan, 1.0])
    np.testing.assert_array_equal(u, [2.0, -2.0, 0.0, 1.0])
    assert sat
    plant.step([np.inf, np.nan, 0.0, 0.0])
    assert np.all(np.isfinite(plant.x))


@pytest.mark.parametrize("tfs, match", [
    ({"r1": ([1.0, 0.0, 1.0], [1.0, 1.0])}, "strictly proper"),
    ({"r1": ([1.0], [1.0, -1.0])}, "stable"),
    ({"r1": ([np.nan], [1.0, 1.0])}, "finite"),
])
def test_bad_transfer_functions_rejected(tfs, match):
    full = {k: v for k, v in THESIS_TFS.items()}
    full.update(tfs)
    with pytest.raises(ValueError, match=match):
        PlantModel(full)


def test_bad_plant_arguments_rejected():
    with pytest.raises(ValueError, match="actuator_limit"):
        HeadingPlant(actuator_limit=0.0)
    with pytest.raises(ValueError, match="dt_s"):
        HeadingPlant(dt_s=-1.0)


def test_speed_setpoint_ramps_at_the_acceleration_limit_and_distance_follows():
    """Accelerating from rest at a to U takes U/a s and U^2/(2a) m; then the speed holds; braking
    mirrors it (straight line, zero commands)."""
    a, U, dt = 0.5, 1.5, 0.005
    p = HeadingPlant(dt_s=dt, speed_mps=0.0, max_accel_mps2=a)
    p.speed_setpoint_mps = U
    n_ramp = int(round(U / a / dt))
    speeds = []
    for _ in range(n_ramp + 200):
        p.step(np.zeros(4))
        speeds.append(p.speed_mps)
    assert speeds[n_ramp - 1] == pytest.approx(U) and speeds[n_ramp // 2 - 1] == pytest.approx(U / 2, rel=1e-6)
    assert np.max(np.diff(speeds)) <= a * dt + 1e-12
    assert p.pos[0] == pytest.approx(U ** 2 / (2 * a) + U * 200 * dt, rel=1e-9)
    x0 = p.pos[0]
    p.speed_setpoint_mps = 0.0
    for _ in range(n_ramp + 50):
        p.step(np.zeros(4))
    assert p.speed_mps == 0.0 and p.pos[0] - x0 == pytest.approx(U ** 2 / (2 * a), rel=1e-9)
    with pytest.raises(ValueError, match="max_accel"):
        HeadingPlant(max_accel_mps2=0.0)


@pytest.mark.filterwarnings("ignore::scipy.signal.BadCoefficients")  # a generated leading 0
@settings(max_examples=60, deadline=None)
@given(st.integers(1, 4).flatmap(lambda n: st.tuples(
    st.lists(st.floats(-5, 5), min_size=1, max_size=n + 1),            # numerator, up to proper
    st.lists(st.floats(0.2, 3.0), min_size=n, max_size=n))),           # real stable poles
       st.floats(1e-3, 0.5))
def test_realisation_and_zoh_equal_scipy_signal(tf, dt):
    """tf2ss and zoh (written over scipy.linalg.expm so a node need not import scipy.signal)
    give scipy.signal's tf2ss and cont2discrete(zoh) on generated transfer functions."""
    from mwcv_msgs_py.plant_model import tf2ss, zoh
    num, poles = tf
    den = np.poly(-np.asarray(poles))
    mine = tf2ss(num, den)
    ref = signal.tf2ss(num, den)
    for a, b in zip(mine, ref):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
    A, B, C, D = ref
    Ad, Bd, *_ = signal.cont2discrete((A, B, C, D), dt, method="zoh")
    Ad2, Bd2 = zoh(A, B, dt)
    np.testing.assert_allclose(Ad2, Ad, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(Bd2, Bd, rtol=1e-10, atol=1e-12)
