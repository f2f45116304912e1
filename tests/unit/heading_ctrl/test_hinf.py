"""H-infinity controllers (thesis ch.9): reduction, synthesis and the combined sampled loop, checked
against partial fractions, polynomial algebra, frequency-grid norms and python-control."""
import warnings

import numpy as np
import pytest
from numpy.polynomial import polynomial as P
from scipy import signal

from mwcv_heading_ctrl.core import designs, hinf, lti
from mwcv_heading_ctrl.core.analysis import closed_loop_matrix
from mwcv_msgs_py.plant_model import THESIS_TFS, WHEELS, HeadingPlant, PlantModel

warnings.filterwarnings("ignore", category=FutureWarning)


def _freq(ss, w):
    A, B, C, D = ss
    if not A.size:
        return np.full(len(w), D[0, 0], complex)
    return np.array([(C @ np.linalg.solve(1j * x * np.eye(A.shape[0]) - A, B) + D)[0, 0] for x in w])


def test_published_controllers_have_the_fast_poles_of_the_gap_note():
    fastest = sorted(np.abs(np.roots(hinf.PUBLISHED[w][1])).max() for w in WHEELS)
    # R2's denominator s^3 + a s^2 + b s + c (eq. 9-9), derived by hand: c / b = 5e-4 rad/s is a
    # root to first order, so the other two are those of s^2 + a s + b, the fastest at
    # (a + sqrt(a^2 - 4 b)) / 2 = (2195 + 1656.0) / 2 = 1925.5 rad/s (the 2195 the coefficient
    # shows is their sum, not a pole).
    _, a, b, c = hinf.PUBLISHED["r2"][1]
    assert c / b < 1e-3 * b / a  # the slow root is far from the other two: the deflation holds
    assert fastest[0] == pytest.approx((a + np.sqrt(a * a - 4.0 * b)) / 2.0, rel=1e-5)
    assert fastest[0] == pytest.approx(1925.5, abs=0.1)
    assert 8000 < fastest[1] < fastest[2] < fastest[3] < 13100


@pytest.mark.parametrize("wheel", WHEELS)
@pytest.mark.parametrize("cutoff", [1000.0, 5000.0])
def test_residualisation_equals_partial_fractions(wheel, cutoff):
    """C_red(s) = sum over slow poles r/(s-p) + sum over fast poles of their DC value -r/p."""
    num, den = hinf.PUBLISHED[wheel]
    r, p, k = signal.residue(num, den)
    w = np.array([0.0, 0.01, 0.3, 3.0, 80.0, 700.0])
    s = 1j * w
    expected = sum(ri / (s - pi) if abs(pi) <= cutoff else np.full_like(s, -ri / pi) for ri, pi in zip(r, p))
    got = _freq(lti.residualize_fast(hinf.PUBLISHED[wheel], cutoff), w)
    np.testing.assert_allclose(got, expected, rtol=1e-9)
    # the DC gain is kept
    assert got[0] == pytest.approx(num[-1] / den[-1], rel=1e-9)


def test_residualisation_handles_a_fast_complex_pair():
    # (s + 1) / ((s + 2)(s^2 + 2000 s + 4e6)): a fast pair at |p| = 2000
    den = np.polymul([1, 2], [1, 2000, 4e6])
    red = lti.residualize_fast(([1.0, 1.0], den), 100.0)
    assert red[0].shape == (1, 1) and red[0][0, 0] == pytest.approx(-2.0)
    w = np.array([0.0, 0.5, 5.0])
    expected = (1j * w + 1) / ((1j * w + 2) * 4e6)  # fast pair at its DC value
    np.testing.assert_allclose(_freq(red, w), expected, rtol=1e-3)


def _single_loop_poles(num_g, den_g, num_c, den_c):
    """Closed-loop poles of one wheel alone, 1 + G C = 0, by polynomial algebra."""
    cp = np.polyadd(np.polymul(den_g, den_c), np.polymul(num_g, num_c))
    return np.roots(cp)


@pytest.mark.parametrize("wheel", WHEELS)
def test_mixsyn_with_wu_1_reproduces_the_published_single_wheel_loops(wheel):
    """Gap decision W_u = 1 (the second printed "W_t"): python-control's mixsyn with (W_p, 1, W_t)
    gives single-wheel loops like the published ones: the same fast closed-loop pole (within
    1 %) and complementary sensitivity T(jw) within 5 % of max(|T|, 1) from 1e-3 to 100 rad/s
    (above that the two differ in their roll-off: R2's published pole at 1925 rad/s)."""
    import control as ct
    syn = next(s for s in hinf.synthesized() if s.wheel == wheel)
    K = ct.tf(ct.ss(*syn.controller))
    num_k, den_k = K.num[0][0], K.den[0][0]
    ng, dg = THESIS_TFS[wheel]
    ours = _single_loop_poles(ng, dg, num_k, den_k)
    theirs = _single_loop_poles(ng, dg, *hinf.PUBLISHED[wheel])
    assert np.all(ours.real < 0) and np.all(theirs.real < 0)
    fast = lambda p: p[np.abs(p) < 1000][np.argmax(np.abs(p[np.abs(p) < 1000]))]  # noqa: E731
    assert abs(fast(ours) - fast(theirs)) < 0.01 * abs(fast(theirs))
    s = 1j * np.logspace(-3, 2, 600)
    g = np.polyval(ng, s) / np.polyval(dg, s)
    k_ours = np.polyval(num_k, s) / np.polyval(den_k, s)
    k_pub = np.polyval(hinf.PUBLISHED[wheel][0], s) / np.polyval(hinf.PUBLISHED[wheel][1], s)
    T_ours, T_pub = g * k_ours / (1 + g * k_ours), g * k_pub / (1 + g * k_pub)
    assert np.all(np.abs(T_ours - T_pub) <= 0.05 * np.maximum(np.abs(T_pub), 1.0))


def test_gamma_per_channel_is_the_weighted_closed_loop_norm():
    """gamma reported = max over frequency of the largest singular value of [W_p S; W_u K S; W_t T],
    computed here on a frequency grid from the transfer functions: equal within 2 % (SLICOT
    stops its gamma iteration at a tolerance)."""
    w = np.logspace(-5, 5, 4000)
    s = 1j * w
    for syn in hinf.synthesized():
        wh = syn.wheel
        g = np.polyval(THESIS_TFS[wh][0], s) / np.polyval(THESIS_TFS[wh][1], s)
        k = _freq(syn.controller, w)
        S = 1 / (1 + g * k)
        wp = np.polyval(hinf.WEIGHTS[wh]["wp"][0], s) / np.polyval(hinf.WEIGHTS[wh]["wp"][1], s)
        wt = np.polyval(hinf.WEIGHTS[wh]["wt"][0], s) / np.polyval(hinf.WEIGHTS[wh]["wt"][1], s)
        col = np.abs(np.stack([wp * S, k * S, wt * g * k * S]))  # one input: sigma_max = column 2-norm
        peak = np.sqrt((col ** 2).sum(axis=0)).max()
        assert abs(peak - syn.gamma) <= 0.02 * syn.gamma, (wh, peak, syn.gamma)
    gam = {s.wheel: s.gamma for s in hinf.synthesized()}
    assert all(g > 1 for g in gam.values())  # no weight set is met (gamma < 1 would be)
    assert gam["r2"] > 5 * max(gam[w] for w in ("r1", "l1", "l2"))  # R2: its RHP zero


def _char_poly_combined(chan_tfs):
    """1 + sum_i G_i C_i = 0 over the common denominator, ascending coefficients."""
    gn = [np.array(THESIS_TFS[w][0])[::-1] for w in WHEELS]
    gd = [np.array(THESIS_TFS[w][1])[::-1] for w in WHEELS]
    cn = [np.array(n)[::-1] for n, _ in chan_tfs]
    cd = [np.array(d)[::-1] for _, d in chan_tfs]
    den = np.ones(1)
    for i in range(4):
        den = P.polymul(den, P.polymul(gd[i], cd[i]))
    num = np.zeros(1)
    for i in range(4):
        term = P.polymul(gn[i], cn[i])
        for j in range(4):
            if j != i:
                term = P.polymul(term, P.polymul(gd[j], cd[j]))
        num = P.polyadd(num, term)
    return P.polyadd(den, num)


def test_published_combined_continuous_loop_is_stable_but_barely():
    """All four published controllers acting together (not what the thesis designed): stable,
    with a slow closed-loop pole near the near-integrators of the controllers."""
    roots = P.polyroots(_char_poly_combined([hinf.PUBLISHED[w] for w in WHEELS]))
    assert roots.real.max() < 0
    assert roots.real.max() > -1e-3  # the slowest mode has a time constant > 1000 s


@pytest.mark.parametrize("method", ["tustin", "zoh"])
@pytest.mark.parametrize("dt", [0.002, 0.004])
def test_sampled_combined_loop_matches_python_control(method, dt):
    """Closed-loop poles of the sampled loop (our assembly) vs python-control's interconnection
    of the c2d'd plant channels and the c2d'd reduced controllers."""
    import control as ct
    chans = hinf.reduced_channels("published")
    M = closed_loop_matrix(PlantModel(), lti.discretize_bank(chans, dt, method), dt)
    ours = np.linalg.eigvals(M)
    Gd = [ct.c2d(ct.ss(ct.tf(*THESIS_TFS[w])), dt, "zoh") for w in WHEELS]
    Cd = [ct.c2d(ct.ss(*c), dt, method) for c in chans]
    L = Gd[0] * Cd[0]
    for g, c in zip(Gd[1:], Cd[1:]):
        L = ct.parallel(L, g * c)
    theirs = ct.feedback(L, 1).poles()
    # compare the polynomials (roots near z = 1 are ill-conditioned; coefficients are not)
    np.testing.assert_allclose(np.real(np.poly(ours)), np.real(np.poly(theirs)), atol=1e-8)


def _simulate_unlimited(design, dt, delay, t_end):
    plant = HeadingPlant(dt_s=dt, actuator_limit=np.inf)
    c = design.make(dt, np.inf)
    queue = [np.zeros(4)] * delay
    err = []
    for _ in range(int(t_end / dt)):
        queue.append(c.step(1.0, plant.heading_deg))
        plant.step(queue.pop(0))
        err.append(abs(1.0 - plant.heading_deg))
    return np.array(err)


def test_max_stable_dt_of_the_published_loop_separates_simulations():
    d = designs.build("hinf_published")
    dmax = d.max_stable_dt(delay_steps=1)
    assert 0.003 < dmax < 0.005  # needs > 245 Hz: the node refuses 100 Hz
    ok = _simulate_unlimited(d, 0.9 * dmax, 1, 5.0)
    bad = _simulate_unlimited(d, 1.1 * dmax, 1, 5.0)
    assert ok[-100:].max() < 0.05
    assert bad[-100:].max() > 10.0


def test_residualising_the_fast_poles_is_what_makes_zoh_usable():
    """Without reduction the ZOH-discretised published bank needs dt < 8.5 ms (its fast poles act
    as an extra sample of delay); the reduced bank tolerates twice that (ZOH)."""
    full = designs.build("hinf_published", hinf_reduce_above_radps=1e9, hinf_discretization="zoh")
    red = designs.build("hinf_published", hinf_discretization="zoh")
    assert full.max_stable_dt(1) < 0.0085
    assert red.max_stable_dt(1) > 1.8 * full.max_stable_dt(1)


def test_bad_options_name_the_parameter():
    with pytest.raises(ValueError, match="hinf_discretization"):
        designs.build("hinf_published", hinf_discretization="euler")
    with pytest.raises(ValueError, match="cutoff_radps"):
        lti.residualize_fast(hinf.PUBLISHED["r1"], 0.0)
    with pytest.raises(ValueError, match="unknown controller options"):
        designs.build("pid", bogus=1)
    with pytest.raises(ValueError, match="wheel"):
        hinf.synthesize("r3")
