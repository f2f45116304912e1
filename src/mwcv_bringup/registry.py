"""The node executables `mwcv node NAME` can start: name -> "module:function"."""
from __future__ import annotations

import importlib

NODES: dict[str, str] = {
    "plant": "mwcv_sim.plant_node:main",
    "heading_ctrl": "mwcv_heading_ctrl.node:main",
    "heading_reference": "mwcv_heading_ctrl.reference_node:main",
    "ctrl_scenario": "mwcv_heading_ctrl.scenario_node:main",
    "recorder": "mwcv_bringup.nodes.recorder:main",
    "player": "mwcv_bringup.nodes.player:main",
    "fusion": "mwcv_localization.node:main",
    "planner": "mwcv_planner.node:main",
    "fault_injector": "mwcv_bringup.nodes.fault_node:main",
    "foxglove": "mwcv_bringup.nodes.foxglove_node:main",
}


def resolve(name: str):
    """The ``main(args) -> int`` of a registered node; KeyError with the known names otherwise."""
    try:
        target = NODES[name]
    except KeyError:
        raise KeyError(f"unknown node '{name}'; known nodes: {', '.join(sorted(NODES))}") from None
    module, func = target.split(":")
    return getattr(importlib.import_module(module), func)
