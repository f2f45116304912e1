"""The Foxglove layout of the project, ``docs/foxglove/mwcv.json``, built with the SDK's
``foxglove.layouts`` (the app's layout format, not written by hand):
``python -m mwcv_bringup.nodes.foxglove_layout docs/foxglove/mwcv.json`` regenerates it (a unit test
checks the shipped file is this output).

Left: the 3D panel in ``map`` (planner markers, plan, estimated and true pose; with the TF tree,
the vehicle's frames) over the Map panel (``/gps/fix`` and ``/gps/filtered``). Right: plots of the
heading reference / driven (truth) / estimated in degrees, the four wheel commands against the
limit, the estimation error, the fusion mode over time, the diagnostics and the planner status.
The same layout works live (``mwcv up ... --foxglove``) and on a run's bag (``runs/*/bag/*.mcap``).

Two user scripts (TypeScript, run by the app) make what no single topic carries: the horizontal
estimation error |estimate - truth| [m] (latest truth at each estimate, as the console line does),
and the wheel limit as a series next to the commands (the heading controllers' ``actuator_limit``
default, read from their parameter file here, not copied).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import foxglove.layouts as fl
import yaml

from mwcv_msgs_py import contract as C

ERROR_TOPIC = "/studio_script/estimation_error"
LIMIT_TOPIC = "/studio_script/wheel_limit"


def _actuator_limit() -> float:
    import importlib.resources
    p = Path(str(importlib.resources.files("mwcv_heading_ctrl").joinpath("params", "heading_ctrl.yaml")))
    return float(yaml.safe_load(p.read_text())["/**"]["ros__parameters"]["actuator_limit"])


def _error_script() -> str:
    return f"""// horizontal estimation error [m]: |{C.ODOM_FILTERED.name} - latest {C.GROUND_TRUTH.name}|
import {{ Input }} from "./types.ts";
type Output = {{ error_m: number }};
export const inputs = ["{C.ODOM_FILTERED.name}", "{C.GROUND_TRUTH.name}"];
export const output = "{ERROR_TOPIC}";
let truth: {{ x: number; y: number }} | undefined;
export default function script(
  event: Input<"{C.ODOM_FILTERED.name}"> | Input<"{C.GROUND_TRUTH.name}">,
): Output | undefined {{
  const p = event.message.pose.pose.position;
  if (event.topic === "{C.GROUND_TRUTH.name}") {{
    truth = {{ x: p.x, y: p.y }};
    return undefined;
  }}
  if (truth === undefined) {{
    return undefined;
  }}
  return {{ error_m: Math.hypot(p.x - truth.x, p.y - truth.y) }};
}}
"""


def _limit_script(limit: float) -> str:
    return f"""// the per-wheel command limit (heading_ctrl actuator_limit default) next to each {C.WHEEL_CMD.name}
import {{ Input }} from "./types.ts";
type Output = {{ limit: number; minus_limit: number }};
export const inputs = ["{C.WHEEL_CMD.name}"];
export const output = "{LIMIT_TOPIC}";
export default function script(_event: Input<"{C.WHEEL_CMD.name}">): Output {{
  return {{ limit: {limit!r}, minus_limit: {-limit!r} }};
}}
"""


def _yaw_deg(topic: str) -> str:
    return f"{topic}.pose.pose.orientation.@rpy.yaw.@degrees"


def build_layout() -> fl.Layout:
    three_d = fl.ThreeDeePanel(title="3D (map)", config=fl.ThreeDeeConfig(
        follow_tf=C.FRAME_MAP,
        # the panel's "Publish pose" tool sets a goal (the bridge lets clients write only this and heading_ref)
        publish=fl.ThreeDeePublishSettings(type="pose", pose_topic=C.GOAL.name),
        topics={
            C.PLANNER_MARKERS.name: fl.BaseRendererRosMarkerTopicSettings(visible=True),
            C.PLAN.name: fl.BaseRendererPosesTopicSettings(visible=True, type="line", line_width=0.1),
            C.ODOM_FILTERED.name: fl.BaseRendererPoseTopicSettings(visible=True, type="arrow", color="#3388ff"),
            C.GROUND_TRUTH.name: fl.BaseRendererPoseTopicSettings(visible=True, type="arrow", color="#ff8800"),
        }))
    gps = fl.MapPanel(title="GNSS fix and fused position", config=fl.MapConfig(
        follow_topic=C.GPS_FILTERED.name,
        topic_colors={C.GPS_FIX.name: "#ff8800", C.GPS_FILTERED.name: "#3388ff", C.REFERENCE_FIX.name: "#22cc44"}))
    heading = fl.PlotPanel(title="heading [deg]: reference, driven (truth), estimated", config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=f"{C.HEADING_REF.name}.heading_rad.@degrees", label="reference"),
               fl.PlotSeries(value=_yaw_deg(C.GROUND_TRUTH.name), label="driven (truth)"),
               fl.PlotSeries(value=_yaw_deg(C.ODOM_FILTERED.name), label="estimated")],
        show_legend=True))
    wheels = fl.PlotPanel(title="wheel commands vs the limit [plant input unit]", config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=f"{C.WHEEL_CMD.name}.{w}", label=w.upper()) for w in C.WHEELS]
        + [fl.PlotSeries(value=f"{LIMIT_TOPIC}.limit", label="+limit", color="#cc0000", line_style="dashed"),
           fl.PlotSeries(value=f"{LIMIT_TOPIC}.minus_limit", label="-limit", color="#cc0000", line_style="dashed")],
        show_legend=True))
    error = fl.PlotPanel(title="estimation error [m] and horizontal std [m]", config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=f"{ERROR_TOPIC}.error_m", label="|estimate - truth|"),
               fl.PlotSeries(value=f"{C.LOC_STATUS.name}.horizontal_std_m", label="fusion 1-sigma")],
        min_y_value=0.0, show_legend=True))
    mode = fl.StateTransitionsPanel(title="fusion mode", config=fl.StateTransitionsConfig(
        paths=[fl.StateTransitionsSeries(value=f"{C.LOC_STATUS.name}.mode_name", label="mode"),
               fl.StateTransitionsSeries(value=f"{C.WHEEL_CMD.name}.status", label="wheel cmd status")]))
    diag = fl.DiagnosticsSummaryPanel(title="diagnostics", config=fl.DiagnosticsSummaryConfig(
        topic_to_render="/diagnostics"))
    planner = fl.RawMessagesPanel(title="planner status", config=fl.RawMessagesConfig(
        topic_path=f"{C.PLANNER_STATUS.name}"))

    left = fl.SplitContainer(direction="column", items=[fl.SplitItem(proportion=3, content=three_d),
                                                        fl.SplitItem(proportion=2, content=gps)])
    right = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(content=heading), fl.SplitItem(content=wheels), fl.SplitItem(content=error),
        fl.SplitItem(proportion=0.6, content=mode),
        fl.SplitItem(content=fl.SplitContainer(direction="row", items=[fl.SplitItem(content=diag),
                                                                       fl.SplitItem(content=planner)]))])
    return fl.Layout(
        content=fl.SplitContainer(direction="row", items=[fl.SplitItem(proportion=1.2, content=left),
                                                          fl.SplitItem(proportion=1, content=right)]),
        user_scripts={"estimation_error": fl.UserScript(name="estimation error", source_code=_error_script()),
                      "wheel_limit": fl.UserScript(name="wheel limit", source_code=_limit_script(_actuator_limit()))})


def layout_json() -> str:
    return json.dumps(json.loads(build_layout().to_json()), indent=2) + "\n"


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    out = Path(argv[0] if argv else "docs/foxglove/mwcv.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(layout_json())
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
