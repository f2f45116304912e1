"""System identification (thesis ch.7): known models recovered within stated tolerances.

Data come from independent code: the plant core (exact ZOH state-space simulation) for the
published transfer functions, scipy.signal.lfilter for ARX/ARMAX; true discrete parameters from
python-control's ZOH discretisation.
"""

import control
import numpy as np
import pytest
import yaml
from scipy import signal

from mwcv_msgs_py.plant_model import THESIS_TFS, WHEELS, HeadingPlant, PlantModel
from mwcv_sim.core.sysid import (Orders, d2c_zoh, fit_armax, fit_arx, fit_oe, fit_percent, identify,
                                 plant_yaml)

TS = 0.1


def _zoh_q(num, den, ts=TS):
    """python-control ZOH discretisation as polynomials in q^-1 (b with its one-sample delay)."""
    Gd = control.sample_system(control.tf(list(num), list(den)), ts, method="zoh")
    b, f = np.asarray(Gd.num[0][0], float), np.asarray(Gd.den[0][0], float)
    b, f = b / f[0], f / f[0]
    return np.concatenate([np.zeros(f.size - b.size), b]), f


def _plant_data(n, seed, hold=20, noise_deg=0.0, offset_deg=0.0):
    rng = np.random.default_rng(seed)
    U = np.repeat(rng.choice([-1.0, 1.0], size=(-(-n // hold), 4)), hold, axis=0)[:n]
    plant = HeadingPlant(dt_s=TS, actuator_limit=10.0)  # exact ZOH steps of TS
    y = np.empty(n)
    for k in range(n):  # y[k] at t_k, then u[k] held over [t_k, t_k+1)
        y[k] = plant.heading_deg
        plant.step(U[k])
    return y + offset_deg + noise_deg * rng.standard_normal(n), U


def test_d2c_inverts_the_zero_order_hold_of_python_control():
    for w, (num, den) in THESIS_TFS.items():
        b, f = _zoh_q(num, den)
        nc, dc = d2c_zoh(b, f, TS)
        assert np.allclose(nc, num, rtol=1e-8, atol=1e-10), w
        assert np.allclose(dc, den, rtol=1e-8, atol=1e-10), w


def test_d2c_refuses_models_without_a_continuous_equivalent():
    with pytest.raises(ValueError, match="nk > 1"):
        d2c_zoh([0, 0, 1.0], [1.0, -0.5], TS)
    with pytest.raises(ValueError, match="negative real axis"):
        d2c_zoh([0, 1.0], [1.0, 0.5], TS)  # pole at z = -0.5


def test_fit_percent_of_known_predictions():
    y = np.sin(np.linspace(0, 20, 500))
    assert fit_percent(y, y) == pytest.approx(100.0)
    assert fit_percent(y, np.full_like(y, y.mean())) == pytest.approx(0.0)
    assert fit_percent(y, y.mean() + 0.5 * (y - y.mean())) == pytest.approx(50.0)
    with pytest.raises(ValueError, match="constant"):
        fit_percent(np.ones(5), np.ones(5))


def test_arx_recovers_an_arx_system_within_its_ols_confidence():
    rng = np.random.default_rng(1)
    n, sig, c = 4000, 0.1, 2.0
    u = rng.choice([-1.0, 1.0], n)
    e = sig * rng.standard_normal(n)
    y0 = signal.lfilter([0, 1.0, 0.5], [1, -1.5, 0.7], u) + signal.lfilter([1.0], [1, -1.5, 0.7], e)
    m = fit_arx(y0 + c, u, Orders(na=2, nb=2, nk=1), TS)
    # independent OLS covariance sigma^2 (Phi^T Phi)^-1 of (a1, a2, b1, b2, const)
    Phi = np.column_stack([-np.r_[0, y0[:-1]], -np.r_[0, 0, y0[:-2]], np.r_[0, u[:-1]], np.r_[0, 0, u[:-2]],
                           np.ones(n)])[2:]
    se = sig * np.sqrt(np.diag(np.linalg.inv(Phi.T @ Phi)))
    est = np.r_[m.A[1:], m.B[0][1:]]
    assert np.all(np.abs(est - [-1.5, 0.7, 1.0, 0.5]) < 4 * se[:4])
    assert m.offset == pytest.approx(c, abs=0.05)


def test_armax_recovers_coloured_noise_where_arx_is_biased():
    rng = np.random.default_rng(2)
    n = 5000
    u = rng.choice([-1.0, 1.0], n)
    A, B, Cn = [1, -1.5, 0.7], [0, 1.0, 0.5], [1, -0.9, 0.2]
    y = signal.lfilter(B, A, u) + signal.lfilter(Cn, A, 0.5 * rng.standard_normal(n))
    o = Orders(na=2, nb=2, nc=2, nk=1)
    ma, mx = fit_armax(y, u, o, TS), fit_arx(y, u, o, TS)
    true = np.r_[A[1:], B[1:]]
    assert np.max(np.abs(np.r_[ma.A[1:], ma.B[0][1:]] - true)) < 0.03
    assert np.max(np.abs(ma.C[1:] - Cn[1:])) < 0.05
    # the ARX bias the thesis notes (Sec. 7.3): well beyond the ARMAX tolerance
    assert np.max(np.abs(np.r_[mx.A[1:], mx.B[0][1:]] - true)) > 0.06


def test_oe_miso_recovers_the_published_tfs_from_noise_free_plant_data():
    y, U = _plant_data(3000, seed=3, offset_deg=4.0)
    m = fit_oe(y[:1500], U[:1500], Orders(nb=2, nf=2, nk=1), TS)
    assert fit_percent(y[1500:], m.simulate(U)[1500:]) > 99.99
    assert m.offset == pytest.approx(4.0, abs=1e-6)
    for i, w in enumerate(WHEELS):
        num, den = m.to_continuous(i)
        assert np.allclose(num, THESIS_TFS[w][0], rtol=1e-4), w
        assert np.allclose(den, THESIS_TFS[w][1], rtol=1e-4), w


def test_oe_miso_on_noisy_data_is_within_its_standard_errors_and_5_percent():
    sigma = 0.5  # deg, the compass emulator's default noise
    y, U = _plant_data(4000, seed=4, noise_deg=sigma)
    m = fit_oe(y[:2000], U[:2000], Orders(nb=2, nf=2, nk=1), TS)
    assert m.cost == pytest.approx(sigma**2, rel=0.1)  # residual = the measurement noise
    for i, w in enumerate(WHEELS):
        b, f = _zoh_q(*THESIS_TFS[w])
        true = np.r_[b[1:], f[1:]]
        est = np.r_[m.B[i][1:], m.F[i][1:]]
        assert np.all(np.abs(est - true) < 4 * m.param_std[4 * i:4 * i + 4]), w
        num, den = m.to_continuous(i)
        p_est, p_true = np.roots(den), np.roots(THESIS_TFS[w][1])
        assert np.max(np.abs(np.sort_complex(p_est) - np.sort_complex(p_true))) < 0.05 * np.min(np.abs(p_true)), w
        assert num[-1] / den[-1] == pytest.approx(THESIS_TFS[w][0][-1] / THESIS_TFS[w][1][-1], rel=0.05), w


def test_identify_reports_all_structures_and_writes_a_plant_model(tmp_path):
    y, U = _plant_data(2400, seed=5, noise_deg=0.3, offset_deg=1.0)
    res = identify(y, U, TS, Orders(), split=0.5)
    assert set(res.fits) == {"arx", "armax", "oe"}
    assert all(set(f) == {"r1", "r2", "l1", "l2", "miso"} for f in res.fits.values())
    assert res.fits["oe"]["miso"] > 95.0
    assert res.fits["oe"]["miso"] > res.fits["arx"]["miso"]  # Tables 7-1..7-3: TF best
    text = plant_yaml(res.models[("oe", "miso")], header="test")
    p = yaml.safe_load(text)["/**"]["ros__parameters"]
    model = PlantModel({w: (p[f"tf_{w}_num"], p[f"tf_{w}_den"]) for w in WHEELS})
    true = PlantModel().dc_gains()
    assert np.allclose(model.dc_gains(), true, rtol=0.05)


def test_orders_parse_and_validate():
    assert Orders.parse("na=3, nk=1") == Orders(na=3, nk=1)
    with pytest.raises(ValueError, match="not one of"):
        Orders.parse("nx=2")
    with pytest.raises(ValueError, match="must be an integer"):
        Orders.parse("na=two")
    with pytest.raises(ValueError, match="out of range"):
        Orders(nb=0)
