"""The headline benchmark table of docs/benchmarks.md (mwcv_bringup.bench.table): at most 25 rows,
its columns, ratios computed from the report's figures (never its stored ratio_ keys), aims
checked, and `mwcv bench --from-json` writing it between the markers."""
from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mwcv_bringup.bench import table as bt

ROOT = next(p for p in Path(__file__).resolve().parents if (p / "pyproject.toml").exists())  # wherever the test lives


def _table_rows(md: str) -> list[list[str]]:
    lines = [ln for ln in md.splitlines() if ln.startswith("|")]
    return [[c.strip() for c in ln.strip("|").split("|")] for ln in lines]


def _num(cell: str) -> float:
    return float(cell.split()[0].rstrip("x"))


def _report(values: dict[tuple[str, str], float], calibration_s: float = 2e-5) -> dict:
    """A report with ``values[(bench, key)]``; ``a.b`` keys of fusion.sim_drive nested, as
    that benchmark writes them, and every stored ratio_ key deliberately wrong."""
    results: dict = {}
    for (bench, key), v in values.items():
        res = results.setdefault(bench, {})
        if bench == "fusion.sim_drive" and "." in key:
            head, rest = key.split(".", 1)
            res.setdefault(head, {})[rest] = v
        else:
            res[key] = v
        res[f"ratio_{key}"] = -12345.0  # outside every generated figure
    return {"created": "2026-12-17T12:00:00+0000", "quick": False, "errors": {},
            "machine": {"cpus": 2, "processor": "x86_64", "python": "3.11.7", "load_avg_1m": 1.0},
            "calibration": {"seconds": calibration_s}, "results": results}


def test_the_table_has_at_most_25_rows_and_its_columns():
    rep = json.loads((ROOT / "bench" / "report.json").read_text())
    rows = _table_rows(bt.markdown(rep))
    assert rows[0] == list(bt.COLUMNS)
    assert rows[0] == ["package: benchmark", "figure", "value", "same-run baseline", "ratio", "aim"]
    body = rows[2:]
    assert len(body) == len(bt.HEADLINES) <= 25
    assert all(len(r) == len(bt.COLUMNS) for r in body)
    # every package of the project has its headline
    pkgs = {r[0].split(":")[0] for r in body}
    assert pkgs == {"mwcv_sim", "mwcv_heading_ctrl", "mwcv_localization", "mwcv_planner", "mwcv_bringup"}


def test_ratios_of_the_shipped_report_are_its_figures_over_their_baselines():
    """Recomputed here from the JSON, by hand, for one row of each kind of baseline."""
    rep = json.loads((ROOT / "bench" / "report.json").read_text())
    R = rep["results"]
    by_label = {r[1]: r for r in _table_rows(bt.markdown(rep))[2:]}
    def cal_us(bench):  # the calibration unit of the run that measured the entry (a merged report)
        return R[bench].get("measured", {}).get("calibration_s", rep["calibration"]["seconds"]) * 1e6
    expect = {
        "PID bank step (Table 8-1)": R["control.cores"]["pid_step_us"] / cal_us("control.cores"),
        "fusion core, CPU per IMU sample (car drive)":
            R["fusion.core_step"]["cpu_seconds_per_imu_sample"] * 1e6 / cal_us("fusion.core_step"),
        "heading -> wheel command over DDS, p99": R["control.dds_latency"]["p99_ms"] / R["control.dds_latency"]["control_period_ms"],
        "mission asked for 5x real time: reached": R["graph.mission_rtf"]["rtf_at_5x"] / 5.0,
        "PMP solve, median of the same": R["planner.thesis"]["pmp_solve_time_median_s"]
            / R["planner.thesis"]["dp_solve_time_median_s"],
        "real walk, 3 satellites: switching fusion, RMS": R["fusion.tight"]["walk.3sat.switching.rms_m"]
            / R["fusion.tight"]["walk.3sat.loose_raw.rms_m"],
        "mission, CPU s per sim s, all nodes (EventsExecutor)": R["graph.mission_cpu"]["cpu_s_per_sim_s.total"]
            / R["graph.mission_cpu"]["single.cpu_s_per_sim_s.total"],
    }
    for label, ratio in expect.items():
        got = _num(by_label[label][4])
        assert got == pytest.approx(ratio, rel=0.006), label  # three significant figures
    # a figure without a baseline has no ratio; the aim is judged on the figure
    assert by_label["same recording: horizontal RMS against its reference"][4] == "-"
    met = R["control.dds_latency"]["p99_ms"] <= 2.0  # issue 18's aim, judged here from the JSON
    assert by_label["heading -> wheel command over DDS, p99"][5].endswith("**met**" if met else "not met")
    # a benchmark missing from a report still has its row, saying so
    rep_without = dict(rep, results={k: v for k, v in R.items() if k != "planner.replan"})
    rows = {r[1]: r for r in _table_rows(bt.markdown(rep_without))[2:]}
    assert rows["replan in the node (warm start), median"][2] == "not in this report"


@settings(max_examples=40, deadline=None)
@given(st.data())
def test_ratio_and_aim_follow_any_report(data):
    """Generated figures and baselines: the ratio cell is value / baseline computed here, the
    stored ratio_ keys (all -12345) are never used, and the aim verdict follows the value."""
    pos = st.floats(min_value=1e-3, max_value=1e3, allow_nan=False)
    values: dict[tuple[str, str], float] = {}
    for h in bt.HEADLINES:
        values[(h.bench, h.key)] = data.draw(pos)
        if isinstance(h.baseline, str) and h.baseline != "calibration":
            values[(h.bench, h.baseline)] = data.draw(pos)
    cal = data.draw(st.floats(min_value=1e-7, max_value=1e-4))
    rows = _table_rows(bt.markdown(_report(values, cal)))[2:]
    assert len(rows) == len(bt.HEADLINES)
    for h, cells in zip(bt.HEADLINES, rows):
        v = values[(h.bench, h.key)] * h.scale
        if h.baseline is None:
            base = None
        elif h.baseline == "calibration":
            base = cal * {"us": 1e6, "ms": 1e3, "s": 1.0}[h.unit]
        elif isinstance(h.baseline, str):
            base = values[(h.bench, h.baseline)] * h.scale
        else:
            base = float(h.baseline)
        assert _num(cells[2]) == pytest.approx(v, rel=0.006, abs=6e-4), h.label  # 3 significant figures
        if base is None:
            assert cells[4] == "-"
        else:
            ratio = v / base
            assert _num(cells[4]) == pytest.approx(ratio, rel=0.006, abs=6e-4), h.label
            assert _num(cells[4]) > 0
        if h.aim is not None:
            op, limit, _src = h.aim
            x = v / base if h.aim_on_ratio else v
            met = x <= limit if op == "<=" else x >= limit
            assert cells[5].endswith("**met**" if met else "not met"), (h.label, x, cells[5])


def test_more_than_25_rows_is_refused():
    many = bt.HEADLINES + bt.HEADLINES[:26 - len(bt.HEADLINES)]
    assert len(many) == 26
    with pytest.raises(ValueError, match="at most 25"):
        bt.markdown(_report({}), headlines=many)


def test_nan_and_missing_figures_are_dashes_not_numbers():
    h = bt.HEADLINES[0]
    rep = _report({(h.bench, h.key): math.nan})
    cells = _table_rows(bt.markdown(rep))[2]
    assert cells[2] == "-" and cells[4] == "-"


def test_from_json_writes_the_table_between_the_markers_only(tmp_path):
    from mwcv_bringup.cli import main
    doc = tmp_path / "docs" / "benchmarks.md"
    doc.parent.mkdir()
    doc.write_text("# Benchmarks\n\nbefore\n\n<!-- bench:begin -->\nold table\n<!-- bench:end -->\n\nafter\n")
    rep = tmp_path / "bench" / "report.json"
    rep.parent.mkdir()
    rep.write_text((ROOT / "bench" / "report.json").read_text())
    assert main(["bench", "--from-json", str(rep), "--doc", str(doc)]) == 0
    text = doc.read_text()
    assert text.startswith("# Benchmarks\n\nbefore\n") and text.endswith("<!-- bench:end -->\n\nafter\n")
    assert "old table" not in text
    assert "[bench/report.json](../bench/report.json)" in text  # the link, relative to the doc
    inner = text.split("<!-- bench:begin -->")[1].split("<!-- bench:end -->")[0]
    assert len(_table_rows(inner)) == 2 + len(bt.HEADLINES)


def test_from_json_errors_are_one_line(tmp_path, capsys):
    from mwcv_bringup.cli import main
    assert main(["bench", "--from-json", str(tmp_path / "nope.json")]) == 1
    assert "cannot read the bench report" in capsys.readouterr().err
    doc = tmp_path / "d.md"
    doc.write_text("no markers here\n")
    assert main(["bench", "--from-json", str(ROOT / "bench" / "report.json"), "--doc", str(doc)]) == 1
    assert "bench:begin" in capsys.readouterr().err
    assert doc.read_text() == "no markers here\n"


def test_docs_benchmarks_holds_the_table_of_the_shipped_report():
    """docs/benchmarks.md is what `mwcv bench --from-json bench/report.json` writes."""
    rep = json.loads((ROOT / "bench" / "report.json").read_text())
    text = (ROOT / "docs" / "benchmarks.md").read_text()
    assert bt.markdown(rep) in text, ("docs/benchmarks.md is not the table of bench/report.json: run "
                                      "`mwcv bench --from-json bench/report.json --doc docs/benchmarks.md`")


def test_merged_reports_keep_each_entrys_own_run(tmp_path):
    """`mwcv bench --from-json A B --out M`: B's entries replace A's, A's others stay, and a row
    against the calibration unit uses the unit of the run that measured it (recomputed here), not
    the merged heading's (B's)."""
    from mwcv_bringup.cli import main
    cal_row = next(h for h in bt.HEADLINES if h.baseline == "calibration")
    other = next(h for h in bt.HEADLINES if h.bench != cal_row.bench and h.baseline is None)
    a = _report({(cal_row.bench, cal_row.key): 40.0, (other.bench, other.key): 1.0}, calibration_s=1e-5)
    a["errors"] = {"graph.never_fixed": "RuntimeError: x", other.bench: "RuntimeError: an earlier failure"}
    b = _report({(other.bench, other.key): 1.5}, calibration_s=3e-5)
    b["created"], b["machine"]["load_avg_1m"] = "2026-12-18T01:00:00+0000", 7.5
    pa, pb, out = tmp_path / "a.json", tmp_path / "b.json", tmp_path / "m" / "report.json"
    pa.write_text(json.dumps(a))
    pb.write_text(json.dumps(b))
    doc = tmp_path / "benchmarks.md"
    doc.write_text("<!-- bench:begin -->\n<!-- bench:end -->\n")
    assert main(["bench", "--from-json", str(pa), str(pb), "--out", str(out), "--doc", str(doc)]) == 0
    m = json.loads(out.read_text())
    assert bt.lookup(m["results"][other.bench], other.key) == 1.5  # the later run's
    assert m["results"][other.bench]["measured"]["load_avg_1m"] == 7.5
    assert bt.lookup(m["results"][cal_row.bench], cal_row.key) == 40.0  # kept from the earlier run
    assert m["results"][cal_row.bench]["measured"]["calibration_s"] == 1e-5
    assert m["calibration"]["seconds"] == 3e-5  # the heading is the latest run's
    assert m["errors"] == {"graph.never_fixed": "RuntimeError: x"}  # the entry measured later is no error
    assert [r["entries"] for r in m["merged_from"]][1] == [other.bench]
    per_s = {"us": 1e6, "ms": 1e3, "s": 1.0}[cal_row.unit]
    assert bt.row(m, cal_row)["ratio"] == pytest.approx(40.0 * cal_row.scale / (1e-5 * per_s))
    text = doc.read_text()
    assert "Merged from 2 runs measured 2026-12-17T12:00:00+0000 to 2026-12-18T01:00:00+0000" in text
    assert "load average 1.00-7.50" in text

    # merging the merged report again with a third run keeps the two runs it came from (not one
    # run dated by its heading), and a run whose every entry was replaced drops out
    c = _report({(other.bench, other.key): 2.0}, calibration_s=2e-5)
    c["created"], c["machine"]["load_avg_1m"] = "2026-12-18T02:00:00+0000", 0.5
    pc, out2 = tmp_path / "c.json", tmp_path / "m2" / "report.json"
    pc.write_text(json.dumps(c))
    assert main(["bench", "--from-json", str(out), str(pc), "--out", str(out2), "--doc", str(doc)]) == 0
    m2 = json.loads(out2.read_text())
    assert [(r["created"], r["entries"]) for r in m2["merged_from"]] == [
        (a["created"], [cal_row.bench]), (c["created"], [other.bench])]
    assert "Merged from 2 runs measured 2026-12-17T12:00:00+0000 to 2026-12-18T02:00:00+0000" in doc.read_text()
    assert "load average 0.50-1.00" in doc.read_text()


def test_a_run_records_each_entrys_time_load_and_unit(tmp_path, monkeypatch):
    from mwcv_bringup import bench
    monkeypatch.setattr(bench, "collect", lambda: {"x.one": lambda ctx: {"v": 1.0}})
    rep = bench.run_benches(None, True, tmp_path / "r.json", log=lambda s: None)
    meas = rep["results"]["x.one"]["measured"]
    assert meas["calibration_s"] == rep["calibration"]["seconds"] > 0
    assert set(meas) == {"created", "load_avg_1m", "calibration_s"}
