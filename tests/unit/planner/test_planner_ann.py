"""ANN planner (thesis ch.4): backpropagation gradient, deterministic training, the shipped
network reaching the goal from a start point that was not in its training grid."""
import json

import casadi as ca
import numpy as np
import pytest

from mwcv_planner.core import ann
from mwcv_planner.core.planner import plan
from mwcv_planner.core.scenario import load_scenario


def test_backprop_gradient_against_ad():
    rng = np.random.default_rng(0)
    Z = rng.normal(size=(40, 5))
    d = rng.normal(size=40)
    n = ann.N_HIDDEN * ann.N_IN + 2 * ann.N_HIDDEN + 1
    th = rng.normal(0, 0.5, n)
    loss, grad = ann.loss_and_gradient(th, Z, d, decay=1e-3)
    t = ca.SX.sym("t", n)
    W1 = ca.reshape(t[:100], 5, 20).T  # row-major (20, 5) as numpy's reshape
    b1 = t[100:120]
    W2 = t[120:140]
    out = ca.mtimes(ca.tanh(ca.mtimes(ca.DM(Z), W1.T) + ca.repmat(b1.T, 40, 1)), W2) + t[140]
    e = out - ca.DM(d)
    L = ca.dot(e, e) / 40 + 1e-3 * (ca.sumsqr(t[:100]) + ca.sumsqr(W2))
    f = ca.Function("f", [t], [L, ca.gradient(L, t)])
    L_ad, g_ad = f(th)
    assert loss == pytest.approx(float(L_ad), rel=1e-12)
    np.testing.assert_allclose(grad, np.array(g_ad).ravel(), rtol=1e-9, atol=1e-12)


def test_training_deterministic_and_seeded():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(300, 6))
    X[:, 5] = np.tanh(X[:, 2] + 0.3 * X[:, 3] - 0.2 * X[:, 4])
    a = ann.train(X, seed=3, max_iter=60)
    b = ann.train(X, seed=3, max_iter=60)
    c = ann.train(X, seed=4, max_iter=60)
    assert np.array_equal(a.W1, b.W1) and np.array_equal(a.W2, b.W2) and a.b2 == b.b2
    assert not np.array_equal(a.W1, c.W1)
    assert a.meta["train_mse_rad2"] < np.var(X[:, 5])  # it learned something


def test_save_load_round_trip(tmp_path):
    net = ann.load_shipped()
    net.save(tmp_path / "w.json")
    back = ann.Ann.load(tmp_path / "w.json")
    z = np.array([0.1, 0.05, 0.3, 20.0, 5.0])
    assert back(z) == net(z)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"W1": [[0.0]]}))
    with pytest.raises(ValueError, match="not a valid ANN weights file"):
        ann.Ann.load(bad)


def test_shipped_network_architecture_and_provenance():
    net = ann.load_shipped()
    assert net.W1.shape == (20, 5) and net.W2.shape == (20,)
    assert net.meta["scenario"] == "ann_ch4_2mps"
    starts = {(x, y) for x in net.meta["train_x0_m"] for y in net.meta["train_y0_m"]}
    for s in ann.TEST_STARTS:
        assert s not in starts   # the test starts are unseen


def test_shipped_network_reaches_goal_from_unseen_start():
    p = load_scenario("ann_ch4_2mps").with_start(7.5, 12.5)
    r = plan(p, "ann")
    ref = plan(p, "pmp")
    assert r.position_error_m < 0.5 and abs(r.heading_error_deg) < 3.0
    assert abs(r.J / ref.J - 1.0) < 0.02
    A, B = r.X[:, 3:5], ref.X[:, 3:5]
    dist = np.min(np.hypot(A[:, None, 0] - B[None, :, 0], A[:, None, 1] - B[None, :, 1]), axis=1)
    assert dist.max() < 1.0   # follows the optimal path
    # inference speed: `mwcv bench`, planner.thesis ann_step_us (a benchmark, not a test)


def test_copying_network_holds_its_steer_and_is_rejected():
    """A network that copies the yaw rate (delta = r / gr: what clean training data teach it,
    see the ann module docstring) holds whatever steer it has; from rest it drives straight
    on. The closed loop must report that, not return a path."""
    from mwcv_planner.core.errors import PlanningError

    p = load_scenario("ann_ch4_2mps")
    _gV, gr = p.coef.steady_state_gains()
    W1 = np.zeros((20, 5))
    W1[0, 1] = 1e-3                      # h0 = tanh(1e-3 r) ~ 1e-3 r
    copier = ann.Ann(W1=W1, b1=np.zeros(20), W2=np.r_[1e3, np.zeros(19)], b2=0.0,
                     x_mean=np.zeros(5), x_std=np.ones(5), d_mean=0.0, d_std=1.0 / gr)
    assert copier(np.array([0.0, 0.1, 0.0, 0.0, 0.0])) == pytest.approx(0.1 / gr, rel=1e-5)
    with pytest.raises(PlanningError) as exc:
        plan(p, "ann", ann=copier)
    assert exc.value.reason == "goal_not_reached"


def test_network_refuses_another_goal():
    from mwcv_planner.core.errors import PlanningError

    p = load_scenario("ann_ch4_2mps").with_goal(60.0, 40.0, 1.5707963)
    with pytest.raises(PlanningError) as exc:
        plan(p, "ann")
    assert exc.value.reason == "bad_method" and "trained for the goal" in str(exc.value)
