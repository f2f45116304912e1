"""DP on scenarios it was not sized for (issue 23): seeded random starts, goals, 1-3
obstacles, speeds 2.5-7.8 m/s, fixed horizons 11-16 s (:func:`mwcv_planner.testing.
fixed_tf_scenario`); the direct method is the reference. And the thesis comparison on a
shipped scenario (DP against PMP).

The horizons are kept short and the grid the default (4 m box + one 2 m tube, then the NLP
refinement) so that each case takes seconds; the acceptance scenarios (to 36 s) are the
bench entry ``planner.dp_unseen`` (``mwcv bench --only planner.dp_unseen``)."""
import numpy as np
import pytest

from mwcv_planner.core.dp import DPGrid, solve_dp
from mwcv_planner.core.planner import plan
from mwcv_planner.core.scenario import load_scenario, problem_from_dict
from mwcv_planner.testing import fixed_tf_scenario


def _clear_of_obstacles(p, r):
    return all(dist >= s for dist, (_x, _y, s, _c) in zip(r.min_obstacle_distance_m,
                                                          p.obstacles))


@pytest.mark.parametrize("seed", [1, 3])
def test_dp_holds_where_direct_solves(seed):
    """Where the direct method solves a generated scenario (it does for these seeds: a
    failure of the reference fails the test), DP solves it too: J at most 5 % above the
    direct J (below is allowed: the DP is the global reference, the direct method a local
    one; seed 1 measured 0.69), the end pose within 0.2 m, clear of every obstacle's sigma,
    the fixed final time kept. Without the NLP refinement (``refine_nlp=False``: the DP path
    with its minimum-norm polish) seeds 1 and 3 measured J_dp / J_direct = 1.115, 1.265."""
    p = problem_from_dict(fixed_tf_scenario(seed))
    ref = plan(p, "direct", nodes=60)
    r = plan(p, "dp")
    assert r.position_error_m <= 0.2 and abs(r.heading_error_deg) <= 1.0
    assert r.tf_s == pytest.approx(p.tf, abs=1e-9)
    assert _clear_of_obstacles(p, r)
    assert r.J <= 1.05 * ref.J, (r.J, ref.J)
    ref_info = r.diagnostics["grid"]["refine"]
    assert ref_info["accepted"] and ref_info["J_dp_path"] > 0.0  # the DP path's J reported


def test_cost_bound_shrinks_with_the_grid():
    """The DP's own cost estimate (the value function at the start, no polish, no NLP)
    against the direct optimum on a generated scenario: its gap shrinks at each of two
    refinements (a 6 m / 15 deg box, then tube levels at 3 m / 7.5 deg and 1.5 m / 3.75 deg;
    measured J_grid / J* = 709, 3.20, 1.57 for seed 6 (the box's start value mixes in
    forbidden cells), 11.6, 3.72, 2.02 for seed 1). A tube that did not refine, or a
    refinement that lost the path, would not shrink it.

    One three-level solve: its per-level report holds the value at the start of each level
    (the last attempt of a level is the one the next level refines), which is what the
    solves with levels=1 and levels=2 return (the level loop of a finer setting repeats the
    coarser one's; measured equal to the last digit on this seed). Issue 18: half the DP
    work of three separate solves."""
    p = problem_from_dict(fixed_tf_scenario(6))
    ref = plan(p, "direct", nodes=60).J
    s = solve_dp(p, DPGrid(dxy_m=6.0, dpsi_deg=15.0, levels=3, polish=False,
                           refine_nlp=False))
    assert s.grid["levels_used"] == 3
    last = {e["level"]: e for e in s.grid["levels"]}  # the last attempt of each level
    assert sorted(last) == [0, 1, 2] and last[2]["J_grid"] == s.J_grid
    gaps = [abs(last[lv]["J_grid"] - ref) / ref for lv in (0, 1, 2)]
    assert gaps[2] < gaps[1] < gaps[0], gaps
    assert gaps[2] < 1.0, gaps


def test_dp_against_pmp_on_a_shipped_scenario():
    """The thesis comparison (ch.5) on shipped two_obstacles_9kmh (free final time, two
    obstacles, the scenario where the old fixed grid took the costlier route north of the
    first obstacle, J_dp / J_pmp = 1.047): J_dp / J_pmp <= 1.05, the end pose within 0.2 m,
    clear of both obstacles, each passed on PMP's side. Measured 1.0001; without the NLP
    refinement (the polished DP path) 1.079; refined from the tube level's path only, the
    north route at 1.027 (hence the coarse level's path as a second seed)."""
    p = load_scenario("two_obstacles_9kmh")
    pmp = plan(p, "pmp")
    r = plan(p, "dp")
    assert r.J / pmp.J <= 1.05, (r.J, pmp.J)
    assert r.position_error_m <= 0.2
    assert _clear_of_obstacles(p, r)
    # the same route as PMP: each obstacle on the same side of both paths
    for ox, oy, _s, _c in p.obstacles:
        assert _side(pmp.X, ox, oy) == _side(r.X, ox, oy)


def _side(X, ox, oy):
    """+1 if the obstacle at (ox, oy) is left of the path X (K, 6) where it passes closest."""
    k = int(np.argmin(np.hypot(X[:, 3] - ox, X[:, 4] - oy)))
    c, s = np.cos(X[k, 2]), np.sin(X[k, 2])
    return int(np.sign(c * (oy - X[k, 4]) - s * (ox - X[k, 3])))
