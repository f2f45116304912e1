"""Scenarios, metrics, the in-process loop and the ctrl-eval command line: figures checked on
responses with analytic values, the loop against scipy's discrete simulation of the closed loop."""
import json
import re

import numpy as np
import pytest
from scipy import optimize, signal

from mwcv_bringup.cli import main
from mwcv_heading_ctrl.core import metrics, scenarios
from mwcv_heading_ctrl.core.simulate import simulate
from mwcv_msgs_py.plant_model import PlantModel


def test_step_metrics_of_an_analytic_second_order_response():
    """y = 1 - exp(-z w t)(cos(wd t) + z/sqrt(1-z^2) sin(wd t)): overshoot exp(-z pi/sqrt(1-z^2)),
    rise 10-90 % and 2 % settling from root finding on the formula."""
    z, w = 0.3, 4.0
    wd = w * np.sqrt(1 - z * z)
    f = lambda t: 1 - np.exp(-z * w * t) * (np.cos(wd * t) + z / np.sqrt(1 - z * z) * np.sin(wd * t))  # noqa: E731
    t = np.arange(0, 20, 1e-4)
    y = np.where(t >= 1.0, f(t - 1.0), 0.0)
    m = metrics.step_metrics(t, 25 * y, np.where(t >= 1.0, 25.0, 0.0), 1.0, 25.0)
    assert m["overshoot_pct"] == pytest.approx(100 * np.exp(-z * np.pi / np.sqrt(1 - z * z)), abs=0.01)
    t10 = optimize.brentq(lambda x: f(x) - 0.1, 0, 0.5)
    t90 = optimize.brentq(lambda x: f(x) - 0.9, t10, np.pi / wd)
    assert m["rise_time_s"] == pytest.approx(t90 - t10, abs=2e-4)
    # last time |y - 1| = 0.02: the envelope-crossing extremum or zero crossing of the error
    tt = np.arange(0, 10, 1e-5)
    last = tt[np.flatnonzero(np.abs(f(tt) - 1) > 0.02)[-1]]
    assert m["settling_time_s"] == pytest.approx(last, abs=2e-4)


def test_rejection_times_of_an_exponential_recovery():
    """|e| = D exp(-(t - td)/tau): 50 % at tau ln 2, 95 % at tau ln 20."""
    sc = scenarios.get("impulse")
    tau, dt = 0.2, 1e-4
    t = np.arange(0, 15, dt)
    d = sc.disturbance(t)
    y = np.where(t >= 1.0, 10.0 * np.exp(-(t - 1.0) / tau), 0.0)
    m = metrics.compute(sc, t, np.zeros_like(t), y, np.zeros((t.size, 4)))
    assert d[-1] == 10.0 and d[0] == 0.0
    assert m["reject_50_s"] == pytest.approx(tau * np.log(2), abs=2 * dt)
    assert m["reject_95_s"] == pytest.approx(tau * np.log(20), abs=2 * dt)
    assert m["rise_time_s"] is None and m["settling_time_s"] is None


@pytest.mark.parametrize("dt", [0.01, 0.002])
def test_noise_has_the_stated_power_spectral_density(dt):
    sc = scenarios.get("noise")
    n = sc.noise(200_000, dt)
    # variance per sample = PSD / dt (two-sided PSD of band-limited white noise)
    assert np.var(n) == pytest.approx(sc.noise_psd_deg2s / dt, rel=0.02)
    f, pxx = signal.welch(n, fs=1 / dt, nperseg=4096, return_onesided=False)
    assert np.median(pxx) == pytest.approx(sc.noise_psd_deg2s, rel=0.05)


def test_circle_profile_is_arcs_at_the_circles_yaw_rate():
    sc = scenarios.get("circle")
    t = np.arange(0, sc.duration_s, 0.01)
    r = sc.reference_deg(t)
    assert np.abs(r).max() == pytest.approx(30.0)
    kt, kv = map(np.array, zip(*sc.ramps))
    slopes = np.abs(np.diff(kv) / np.diff(kt))
    for s in slopes:  # every segment is straight (0) or an arc at U / R = 1.5 / 10 rad/s
        assert s == pytest.approx(0.0, abs=1e-12) or s == pytest.approx(np.degrees(1.5 / 10.0), rel=1e-9)
    assert np.abs(np.diff(r) / 0.01).max() <= np.degrees(0.15) * (1 + 1e-9)
    assert r[-1] == 0.0


def test_every_scenario_is_feasible_at_the_default_limit():
    reach = PlantModel().max_holdable_heading_deg(3.0)
    for name in scenarios.SCENARIOS:
        sc = scenarios.get(name)
        t = np.arange(0, sc.duration_s, 0.01)
        assert np.abs(sc.reference_deg(t) - sc.disturbance(t)).max() < reach
    with pytest.raises(ValueError, match="unknown scenario 'loop'"):
        scenarios.get("loop")


class _Gain:
    """A static-gain controller u = K e (to test the loop against an independent simulation)."""

    def __init__(self, K):
        self.K, self.limit, self.saturated = np.asarray(K, float), np.inf, False

    def step(self, ref, meas):
        return self.K * (ref - meas)


@pytest.mark.parametrize("delay", [0, 1, 2])
def test_inprocess_loop_matches_scipy_dlsim_of_the_closed_loop(delay):
    """simulate() vs scipy.signal.dlsim of the closed loop built from the ZOH plant and the delay line."""
    dt, K = 0.01, np.array([-0.5, 0.2, 0.5, 0.5])
    sc = scenarios.get("step10")
    run = simulate(_Gain(K), sc, dt, np.inf, delay_steps=delay)
    Ad, Bd, C = PlantModel().discretize(dt)
    n = Ad.shape[0]
    # states [x, z_1..z_delay] (z: queued commands), input r; u_k = K (r_k - C x_k)
    N = n + 4 * delay
    A = np.zeros((N, N))
    B = np.zeros((N, 1))
    if delay == 0:
        A[:n, :n] = Ad - Bd @ K.reshape(4, 1) @ C
        B[:n, 0] = Bd @ K
    else:
        A[:n, :n] = Ad
        A[:n, n:n + 4] = Bd  # oldest queued command
        for j in range(delay - 1):
            A[n + 4 * j:n + 4 * j + 4, n + 4 * (j + 1):n + 4 * (j + 2)] = np.eye(4)
        A[N - 4:, :n] = -K.reshape(4, 1) @ C
        B[N - 4:, 0] = K
    Cy = np.zeros((1, N))
    Cy[0, :n] = C[0]
    _, y, _ = signal.dlsim((A, B, Cy, np.zeros((1, 1)), dt), run.r.reshape(-1, 1))
    np.testing.assert_allclose(run.y, y[:, 0], atol=1e-9)


def test_quantisation_like_the_serial_link():
    sc = scenarios.get("step10")
    K = np.array([-0.5, 0.2, 0.5, 0.5])
    run = simulate(_Gain(K), sc, 0.01, np.inf, quantum_deg=0.5, quantum_cmd=0.1)
    # the measurement is the true heading (step10 has no noise) to the nearest half degree, and
    # the command the controller's output to the nearest 0.1: an all-zero or unquantised output
    # fails one of these (the heading moves through ~20 half-degree levels, so neither is trivial)
    assert np.all(np.abs(run.meas - run.y) <= 0.25 + 1e-9)
    assert np.allclose(run.meas / 0.5, np.round(run.meas / 0.5))
    assert len(np.unique(run.meas)) >= 10 and np.abs(run.y - run.meas).max() > 0.1
    np.testing.assert_allclose(run.u, np.round(np.outer(run.r - run.meas, K) / 0.1) * 0.1, atol=1e-12)
    assert np.allclose(run.u / 0.1, np.round(run.u / 0.1)) and np.abs(run.u).max() >= 0.5


def test_ctrl_eval_writes_json_and_plot(tmp_path, capsys):
    j, png = tmp_path / "r.json", tmp_path / "r.png"
    rc = main(["ctrl-eval", "--controller", "alloc,pid", "--scenario", "step10", "--limit", "3,none",
               "--json", str(j), "--plot", str(png)])
    assert rc == 0
    out = json.loads(j.read_text())
    assert [(r["controller"], r["limit"]) for r in out] == [("alloc", 3.0), ("alloc", None), ("pid", 3.0), ("pid", None)]
    keys = {"rise_time_s", "settling_time_s", "overshoot_pct", "steady_state_error_deg", "rms_error_deg",
            "reject_50_s", "reject_95_s", "u_variance", "max_abs_u"}
    assert all(keys <= set(r["metrics"]) for r in out)
    assert out[0]["metrics"]["max_abs_u"] <= 3.0
    assert png.stat().st_size > 10_000
    assert "alloc" in capsys.readouterr().out


@pytest.mark.parametrize("args, words", [
    (["--controller", "magic"], ["--controller", "magic", "available"]),
    (["--scenario", "moon"], ["--scenario", "moon"]),
    (["--limit", "-2"], ["--limit", "-2"]),
    (["--rate", "5000"], ["--rate", "[1, 2000]"]),
])
def test_ctrl_eval_bad_arguments_exit_2_with_clear_errors(capsys, args, words):
    assert main(["ctrl-eval", *args]) == 2
    err = capsys.readouterr().err
    assert all(w in err for w in words), err


def test_ctrl_eval_refuses_an_unstable_controller_rate_pair(capsys):
    assert main(["ctrl-eval", "--controller", "hinf_published", "--scenario", "step10", "--rate", "100"]) == 1
    err = capsys.readouterr().err
    assert "unstable" in err and "at 100 Hz" in err, err
    dmax_ms = float(re.search(r"largest stable sample time is ([0-9.]+) ms", err).group(1))
    assert 0.0 < dmax_ms < 10.0  # below the 10 ms asked for
