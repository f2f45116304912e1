"""The benchmark function used by `make bench` (quick mode), on its smallest input."""
import pytest


@pytest.mark.slow
def test_quick_bench_writes_figures_and_tables(tmp_path):
    """Every part of run_bench (the scenario x method table, DP against PMP, the ANN against
    the optimal path, the speed effect) and of markdown_tables runs and writes its figure.

    Decision (issue 18): one scenario (the obstacle-free 9 km/h one: every method and the
    dp_vs_pmp row on it) and one ANN start instead of quick's three scenarios and two starts:
    the same code paths and assertions (one_obstacle_9kmh's PMP and direct solves alone took
    34 s at load 5-12); A B A B at load 2.3-4.4: 65.9, 34.6 s -> 13.2, 15.5 s. The figures
    of the full bench are `mwcv bench`'s job."""
    from mwcv_planner.bench import markdown_tables, run_bench

    res = run_bench(tmp_path, quick=True, log=None, scenarios=("two_points_9kmh",), n_ann_starts=1)
    for name in res["figures"]:
        assert (tmp_path / name).stat().st_size > 10_000
    assert {"two_points_9kmh.png", "ann_vs_optimal.png", "speed_effect.png"} <= set(res["figures"])
    assert set(res["scenarios"]["two_points_9kmh"]) == {"pmp", "direct", "dp"}
    assert set(res["dp_vs_pmp"]) == {"two_points_9kmh"} and len(res["ann_vs_optimal"]) == 1
    assert set(res["speed_effect"]) == {"2", "10", "ann_2"}
    for name, r in res["dp_vs_pmp"].items():
        assert r["J_direct_over_J_pmp"] == pytest.approx(1.0, abs=5e-3)
        assert 0.98 < r["J_dp_over_J_pmp"] < 1.2
    for r in res["ann_vs_optimal"]:
        assert "error" not in r and r["position_error_m"] < 0.5
    text = markdown_tables(res)
    assert "J_dp / J_pmp" in text and "ANN at 2 m/s" in text
