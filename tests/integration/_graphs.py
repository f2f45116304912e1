"""Graphs used by the integration tests (built in code so each test states what it runs)."""
from __future__ import annotations


def heading_loop(steps=((0.0, 0.0), (1.0, 10.0)), rate: float = 2.0, ctrl_respawn=False, ctrl_required=True,
                 limit: float = 3.0, duration_s: float = 12.0, reference: bool = True, sensors: bool = False) -> dict:
    """Plant (clock source) + heading controllers (+ a step-profile reference), as graph YAML content."""
    nodes = [
        {"name": "plant", "node": "plant", "params_files": ["pkg://mwcv_sim/params/plant.yaml"],
         # no sensor emulation unless asked: this loop closes on the truth, the emulators only add load
         "parameters": {"publish_clock": True, "realtime_factor": rate, "actuator_limit": limit,
                        "imu_enabled": sensors, "compass_enabled": sensors, "gnss_enabled": sensors},
         "clock_source": True, "required": True, "ready_topic": "/ground_truth/odom"},
        {"name": "heading_ctrl", "node": "heading_ctrl",
         "params_files": ["pkg://mwcv_heading_ctrl/params/heading_ctrl.yaml"],
         "parameters": {"actuator_limit": limit},
         "remap": {"odometry/local": "ground_truth/odom"}, "required": ctrl_required,
         "respawn": ctrl_respawn, "respawn_delay_s": 0.5, "ready_topic": "/wheel_cmd"},
    ]
    if reference:
        nodes.append({"name": "heading_reference", "node": "heading_reference",
                      "parameters": {"step_times_s": [float(t) for t, _ in steps],
                                     "step_values_deg": [float(v) for _, v in steps]},
                      "required": True, "ready_topic": "/heading_ref"})
    return {"name": "test_heading_loop", "use_sim_time": True, "duration_s": duration_s,
            "progress": {"reference": "/heading_ref", "heading": "/ground_truth/odom"}, "nodes": nodes}


def yaw_deg(odom) -> float:
    from mwcv_msgs_py.conv import quaternion_to_yaw
    import math
    return math.degrees(quaternion_to_yaw(odom.pose.pose.orientation))


def bag_so_far(bag) -> dict[str, list[bytes]]:
    """The CDR messages per topic in a bag its recorder is still writing: its complete chunks (the
    recorder flushes every ``flush_period_s``, 0.5 s; ``mwcv_msgs_py.bag.read_unfinished``, read
    only). For tests that wait on what was recorded, not on a window."""
    from pathlib import Path

    from mwcv_msgs_py.bag import read_unfinished

    out: dict[str, list[bytes]] = {}
    if Path(bag).is_dir():
        for topic, _type, _t, raw in read_unfinished(bag):
            out.setdefault(topic, []).append(raw)
    return out
