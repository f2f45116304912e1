"""The planner's ``mwcv`` verbs, called through register() on a local parser."""
import argparse
import json

import pytest

from mwcv_planner import cli
from mwcv_planner.core import ann


def _run(argv):
    parser = argparse.ArgumentParser(prog="mwcv")
    sub = parser.add_subparsers(dest="verb", required=True)
    cli.register(sub)
    args = parser.parse_args(argv)
    return args.func(args)


def test_plan_direct_writes_json_and_plot(tmp_path, capsys):
    out, png = tmp_path / "r.json", tmp_path / "r.png"
    rc = _run(["plan", "one_obstacle_28kmh", "--method", "direct", "--json", str(out),
               "--plot", str(png), "--path-rows", "5"])
    assert rc == 0
    text = capsys.readouterr().out
    for words in ("J =", "solve time", "final state error", "min distance to obstacle 0",
                  "t_s", "u_radps"):
        assert words in text
    d = json.loads(out.read_text())
    assert d["method"] == "direct" and d["J"] > 0
    path = d["path"]
    assert len(path["t_s"]) == len(path["X"]) == len(path["u"]) and len(path["X"][0]) == 6
    assert path["X"][-1][3] == pytest.approx(50.0, abs=1e-6)
    assert len(d["min_obstacle_distance_m"]) == 1
    assert png.stat().st_size > 10_000


def test_plan_direct_command_imports_no_ros_no_plotting_no_dp(tmp_path):
    """`mwcv plan SCEN --method direct` (the whole `mwcv` entry point, a fresh process) plans
    without importing rclpy, matplotlib or the DP's scipy.sparse/spatial (issue 18: their
    imports were a third of the command's time); with --plot it does import matplotlib.

    One fresh process runs both commands, the plain one first: what it imported is read before
    the --plot run, and after that run the set is what the plain run left plus what --plot
    added (only matplotlib), the two facts two processes showed (issue 18: one interpreter, numpy
    and casadi start instead of two, about a third of the test's CPU)."""
    import os
    import subprocess
    import sys

    out = json_out = tmp_path / "r.json"
    args = ["plan", "two_points_28kmh", "--method", "direct", "--path-rows", "0", "--json", str(out)]
    runs = [(args, []), (args + ["--plot", str(tmp_path / "r.png")], ["matplotlib"])]
    code = ("import sys; from mwcv_bringup.cli import main\n"
            f"for argv in {[a for a, _ in runs]!r}:\n"
            "    rc = main(argv)\n"
            "    heavy = sorted({m.split('.')[0] if not m.startswith('scipy') else '.'.join(m.split('.')[:2]) "
            "for m in sys.modules} & {'rclpy', 'matplotlib', 'scipy.sparse', 'scipy.spatial'})\n"
            "    print('HEAVY', rc, heavy, flush=True)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=dict(os.environ),
                       timeout=300)
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("HEAVY")]
    assert lines == [f"HEAVY 0 {want}" for _, want in runs], (r.stdout[-2000:], r.stderr[-2000:])
    assert json.loads(json_out.read_text())["J"] > 0


def test_plan_bad_inputs_exit_codes(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("speed: 2.5\n")
    assert _run(["plan", str(bad)]) == 2
    assert "missing the required key" in capsys.readouterr().err
    assert _run(["plan", str(tmp_path / "nope.yaml")]) == 2
    with pytest.raises(SystemExit):
        _run(["plan", "two_points_9kmh", "--method", "rrt"])


def test_train_ann_parallel_equals_serial(tmp_path, capsys):
    """`mwcv train-ann` regenerates weights deterministically, whatever the number of jobs."""
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    common = ["train-ann", "--scenario", "two_points_28kmh", "--x0", "0", "10", "--y0", "0",
              "--max-iter", "40", "--no-check"]
    assert _run(common + ["--jobs", "2", "--out", str(a)]) == 0
    assert _run(common + ["--jobs", "1", "--out", str(b)]) == 0
    assert a.read_text() == b.read_text()
    net = ann.Ann.load(a)
    assert net.meta["train_x0_m"] == [0.0, 10.0] and net.meta["seed"] == 0
    assert "2/2 optimal paths" in capsys.readouterr().out
