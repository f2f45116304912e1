"""Heading controllers over DDS: plant, heading_ctrl and ctrl_scenario as processes, started by
the launcher (``mwcv ctrl-eval --dds``, ``mwcv ctrl-report``, tests/integration/test_ctrl_graph).

It lives in the launcher, not in ``mwcv_heading_ctrl.eval``, so that the controller package never
imports the package above it (issue 19); the graph content and the metrics stay in the package.
"""
from __future__ import annotations

import tempfile
import time
from pathlib import Path

from mwcv_heading_ctrl.core import metrics, scenarios
from mwcv_heading_ctrl.eval import Result, dds_graph, series_from_npz

from mwcv_bringup.graph import load_graph
from mwcv_bringup.launch.orchestrator import Orchestrator, pick_domain_id


def run_dds(controller: str, scenario: str, rate_hz: float = 100.0, limit: float | None = 3.0,
            realtime_factor: float = 1.0, quantum_deg: float = 0.0, quantum_cmd: float = 0.0,
            domain_id: int | None = None, run_dir: Path | None = None, echo: bool = False,
            timeout_s: float | None = None, ctrl_params: dict | None = None,
            scenario_params: dict | None = None, plant_params: dict | None = None) -> Result:
    """Plant, heading_ctrl and ctrl_scenario as processes over DDS; metrics from the driver's record."""
    import yaml

    sc = scenarios.get(scenario)
    run_dir = Path(run_dir) if run_dir else Path(tempfile.mkdtemp(prefix=f"ctrl_eval_{controller}_{scenario}_"))
    run_dir.mkdir(parents=True, exist_ok=True)
    out = run_dir / "scenario.npz"
    gpath = run_dir / "graph.yaml"
    gpath.write_text(yaml.safe_dump(dds_graph(controller, scenario, rate_hz, limit, out, realtime_factor,
                                              quantum_deg, quantum_cmd, ctrl_params, scenario_params,
                                              plant_params),
                                    sort_keys=False))
    g = load_graph(gpath)
    domain = pick_domain_id() if domain_id is None else int(domain_id)
    orch = Orchestrator(g, run_dir / "run", domain, echo=echo, print_fn=None if echo else (lambda _s: None))
    deadline = time.monotonic() + (timeout_s or 60.0 + 3.0 * sc.duration_s / realtime_factor)

    def done(o) -> str:
        if out.exists():
            o.request_stop("scenario complete")
        elif time.monotonic() > deadline:
            o.failed = True
            o.request_stop(f"timeout: scenario not complete after {timeout_s or 'the expected'} s")
        return ""

    try:
        orch.start()
        reason = orch.wait(duration_s=0.0, progress_period_s=0.2, progress=done)
    finally:
        exits = orch.shutdown()
    if orch.failed or not out.exists():
        tails = orch._log_tails(list(orch.procs))
        raise RuntimeError(f"DDS run of {controller}/{scenario} failed: {reason}; exit codes {exits}{tails}")
    s = series_from_npz(out)
    keep = s["t"] <= sc.duration_s + 1e-9
    m = metrics.compute(sc, s["t"][keep], s["r"][keep], s["y"][keep], s["u"][keep])
    info = {"domain_id": domain, "run_dir": str(run_dir), "exit_codes": exits,
            "heading_samples": int(keep.sum()), "commands": int(len(s["cmd_t"])),
            "realtime_factor": realtime_factor}
    return Result(controller, scenario, "dds", rate_hz, limit, None, m, s["t"][keep], s["r"][keep], s["y"][keep],
                  s["u"][keep], info)
