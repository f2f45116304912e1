"""Mamdani fuzzy heading controllers (thesis Sec. 8.2): inference checked against brute-force
integration, the local linearisation against polynomial algebra, the static error against a
fixed-point solution, and bad design files."""
import dataclasses

import numpy as np
import pytest
import yaml
from numpy.polynomial import polynomial as P
from scipy import integrate, optimize

from mwcv_heading_ctrl.core import designs, scenarios
from mwcv_heading_ctrl.core.analysis import max_stable_dt
from mwcv_heading_ctrl.core.fuzzy import FuzzyBank, FuzzyMaps, FuzzySet, load_design, membership
from mwcv_heading_ctrl.core.simulate import simulate
from mwcv_msgs_py.plant_model import THESIS_TFS, WHEELS, PlantModel

MAPS = FuzzyMaps(load_design())


def test_membership_functions_triangle_trapezoid_and_shoulders():
    assert membership("tri", (-1, 0, 1), [-1, -0.5, 0, 0.25, 1, 2]).tolist() == [0, 0.5, 1, 0.75, 0, 0]
    assert membership("trap", (0, 1, 2, 4), [0.5, 1.5, 3, 5]).tolist() == [0.5, 1, 0.5, 0]
    assert membership("trap", (-9, -9, -2, 0), [-100, -9, -2, -1, 0]).tolist() == [1, 1, 1, 0.5, 0]
    assert membership("trap", (0, 2, 9, 9), [100, 1]).tolist() == [1, 0.5]


def _brute_force(flc, e):
    """Mamdani by definition: mu(y) = max_rules min(w_rule(e), mu_B(y)); the centroid by the
    trapezoid rule on 200 001 points plus every output breakpoint (mu is piecewise linear, so
    that is the exact integral to ~1e-9: measured within 5e-10 of scipy quad of the same mu on
    all ten errors below, against the 5e-3 tolerance of the test). Decision (issue 18): quad
    called mu point by point in Python, 3.5 s of CPU for the ten cases; this is 0.5 s."""
    e = float(np.clip(e, *flc.input_universe))
    ins = {s.name: s for s in flc.inputs}
    outs = {s.name: s for s in flc.outputs}
    lo, hi = flc.output_universe
    y = np.union1d(np.linspace(lo, hi, 200_001), [p for s in flc.outputs for p in s.params if lo < p < hi])
    mu = np.max([np.minimum(float(ins[a](e)), outs[b](y)) for a, b in flc.rules], axis=0)
    return integrate.trapezoid(y * mu, y) / integrate.trapezoid(mu, y)


@pytest.mark.parametrize("e", [-50.0, -3.0, -1.1, -0.4, 0.0, 0.2, 0.75, 1.7, 4.0, 39.0])
def test_vectorised_inference_matches_brute_force_centroid(e):
    got = MAPS(np.array([e]))[0]
    flcs = load_design()
    ref = [_brute_force(flcs[w], e) for w in WHEELS]
    np.testing.assert_allclose(got, ref, atol=5e-3)  # grid of 401 points vs the exact integral


def test_maps_are_odd_monotone_bounded_and_signed_like_the_dc_gains():
    e = np.linspace(-45, 45, 1801)
    f = MAPS(e)
    np.testing.assert_allclose(f, -MAPS(-e), atol=1e-12)
    g = PlantModel().dc_gains()
    for i in range(4):
        fi = f[:, i] * np.sign(g[i])
        assert np.all(np.diff(fi) >= -1e-12), WHEELS[i]
        assert np.all(fi[e > 0] > 0)
    assert np.abs(f).max() <= 3.0 + 1e-9  # the design never asks for more than the default limit


def test_rule_base_has_five_sets_for_flc1_and_three_for_the_others():
    flcs = load_design()
    assert [s.name for s in flcs["r1"].inputs] == ["NB", "N", "Z", "P", "PB"]
    for w in ("r2", "l1", "l2"):
        assert [s.name for s in flcs[w].inputs] == ["N", "Z", "P"]
        assert [s.name for s in flcs[w].outputs] == ["N", "Z", "P"]
    kinds = {s.kind for f in flcs.values() for s in f.inputs}
    assert kinds == {"tri", "trap"}


def test_local_linearisation_loop_is_stable_by_polynomial_algebra():
    """The node checks the fuzzy loop on its slopes at e = 0: 1 + sum_i k_i G_i(s) = 0."""
    k = MAPS.slopes()
    # independent slope: secant over a small interval inside the central sets
    np.testing.assert_allclose(k, (MAPS(np.array([0.005]))[0] - MAPS(np.array([-0.005]))[0]) / 0.01, rtol=0.02)
    gn = [np.array(THESIS_TFS[w][0])[::-1] for w in WHEELS]
    gd = [np.array(THESIS_TFS[w][1])[::-1] for w in WHEELS]
    den = np.ones(1)
    for d in gd:
        den = P.polymul(den, d)
    num = np.zeros(1)
    for i in range(4):
        t = k[i] * gn[i]
        for j in range(4):
            if j != i:
                t = P.polymul(t, gd[j])
        num = P.polyadd(num, t)
    assert P.polyroots(P.polyadd(den, num)).real.max() < 0
    dmax = max_stable_dt(PlantModel(), lambda h: FuzzyBank(MAPS, h).linear_ss(), delay_steps=1)
    assert dmax > 0.012  # the node's 100 Hz with a sample of delay is inside


def test_static_controller_leaves_the_predicted_steady_state_error():
    """A static map on a type-0 plant: e_ss solves r - e = sum_i G_i(0) f_i(e) (root found by
    brentq on the maps and the DC gains), and the simulated loop ends there."""
    g = PlantModel().dc_gains()
    # slow modes: tau ~ 9 s. Decision (issue 18, was 150 s): 100 s, where the simulated error
    # is within 3.0e-4 deg of its end value (measured |r - y - e_ss| at 80 / 100 / 150 s:
    # 1.4e-3, 3.0e-4, 6e-6 deg, both limits): 1.5 % of the 0.02 tolerance, 2/3 of the steps
    sc = dataclasses.replace(scenarios.get("step25"), duration_s=100.0)
    for limit in (3.0, np.inf):
        run = simulate(FuzzyBank(MAPS, 0.02, limit), sc, 0.02, limit)
        e_ss = optimize.brentq(lambda e: 25.0 - e - g @ np.clip(MAPS(np.array([e]))[0], -limit, limit), 0.0, 25.0)
        assert 0.3 < e_ss < 3.0
        assert run.r[-1] - run.y[-1] == pytest.approx(e_ss, abs=0.02)


# Speed of one step of the four FLCs against the 10 ms period: a benchmark, not a test (a
# wall-clock threshold fails on a loaded machine): `mwcv bench`, control.cores fuzzy_step_us and
# fuzzy_share_of_period (bench/report.json).


def _design_with(tmp_path, mutate):
    import importlib.resources
    data = yaml.safe_load(importlib.resources.files("mwcv_heading_ctrl").joinpath("designs", "fuzzy.yaml").read_text())
    mutate(data)
    p = tmp_path / "fz.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


@pytest.mark.parametrize("mutate, match", [
    (lambda d: d["controllers"].pop("l2"), "missing controllers"),
    (lambda d: d["controllers"]["r1"]["rules"].update({"Z": "HUGE"}), "unknown set"),
    (lambda d: d["controllers"]["r2"]["input"]["sets"].update({"Z": ["tri", 1.0, 0.0, 2.0]}), "non-decreasing"),
    (lambda d: d["controllers"]["l1"]["input"]["sets"].update({"Z": ["gauss", 0.0, 1.0]}), "tri' or 'trap"),
    (lambda d: d["controllers"]["l1"]["output"].update({"universe": [2.0, -2.0]}), "universe"),
    (lambda d: d["controllers"]["l1"].pop("rules"), "missing or malformed"),
])
def test_bad_design_files_give_clear_errors(tmp_path, mutate, match):
    with pytest.raises(ValueError, match=match):
        load_design(_design_with(tmp_path, mutate))


def test_missing_design_file_names_the_path():
    with pytest.raises(ValueError, match="not found: /nope.yaml"):
        designs.build("fuzzy", fuzzy_design="/nope.yaml")


def test_fuzzyset_rejects_wrong_breakpoint_count():
    with pytest.raises(ValueError, match="needs 3 finite breakpoints"):
        FuzzySet("Z", "tri", (0.0, 1.0))
