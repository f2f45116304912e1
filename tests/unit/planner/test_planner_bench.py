"""The benchmark function used by `make bench` (quick mode)."""
import pytest


@pytest.mark.slow
def test_quick_bench_writes_figures_and_tables(tmp_path):
    from mwcv_planner.bench import markdown_tables, run_bench

    res = run_bench(tmp_path, quick=True, log=None)
    for name in res["figures"]:
        assert (tmp_path / name).stat().st_size > 10_000
    assert {"two_points_9kmh.png", "ann_vs_optimal.png", "speed_effect.png"} <= set(res["figures"])
    for name, r in res["dp_vs_pmp"].items():
        assert r["J_direct_over_J_pmp"] == pytest.approx(1.0, abs=5e-3)
        assert 0.98 < r["J_dp_over_J_pmp"] < 1.2
    for r in res["ann_vs_optimal"]:
        assert "error" not in r and r["position_error_m"] < 0.5
    text = markdown_tables(res)
    assert "J_dp / J_pmp" in text and "ANN at 2 m/s" in text
