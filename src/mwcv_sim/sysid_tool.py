"""``mwcv sysid``: identify the heading model from a bag and write it in the plant's YAML form.

Reads ``/wheel_cmd`` (mwcv_msgs/WheelCommands) and the measured heading (``/compass/heading``
HeadingReference by default, or any nav_msgs/Odometry topic such as ``/ground_truth/odom``),
resamples both on a uniform grid (commands held: the value in force at each grid time;
heading: the latest sample at or before it, unwrapped, in degrees - the plant's output unit),
then runs :func:`mwcv_sim.core.sysid.identify` and writes the chosen MISO model.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from mwcv_msgs_py import contract as C
from mwcv_msgs_py.bag import BagError, read_messages
from mwcv_msgs_py.units import quaternion_to_yaw, stamp_to_ns

from .core.sysid import WHEEL_NAMES, Orders, identify, plant_yaml

KIND_NAMES = {"arx": "ARX", "armax": "ARMAX", "oe": "TF (OE)"}
CLI_KIND = {"tf": "oe", "arx": "arx", "armax": "armax"}


def _stamp_ns(msg) -> int:
    return stamp_to_ns(msg.header.stamp)


def load_series(bag: str | Path, heading_topic: str = C.COMPASS.name):
    """(t_cmd [s], U (n x 4), t_head [s], yaw [rad]) from a bag, in stamp order."""
    tc, U, th, yaw = [], [], [], []
    for topic, typ, _t, msg in read_messages(bag, [C.WHEEL_CMD.name, heading_topic]):
        if topic == C.WHEEL_CMD.name:
            tc.append(_stamp_ns(msg) * 1e-9)
            U.append([msg.r1, msg.r2, msg.l1, msg.l2])
        elif typ.endswith("HeadingReference"):
            th.append(_stamp_ns(msg) * 1e-9)
            yaw.append(msg.heading_rad)
        elif typ == "nav_msgs/msg/Odometry":
            q = msg.pose.pose.orientation
            th.append(_stamp_ns(msg) * 1e-9)
            yaw.append(quaternion_to_yaw(q))
        else:
            raise ValueError(f"heading topic {heading_topic} has type {typ}; need "
                             "mwcv_msgs/msg/HeadingReference or nav_msgs/msg/Odometry")
    if len(tc) < 2:
        raise ValueError(f"bag {bag}: no {C.WHEEL_CMD.name} messages (need the four wheel commands)")
    if len(th) < 2:
        raise ValueError(f"bag {bag}: no heading messages on {heading_topic}")
    ic, ih = np.argsort(tc, kind="stable"), np.argsort(th, kind="stable")
    return (np.asarray(tc)[ic], np.asarray(U, dtype=float)[ic], np.asarray(th)[ih],
            np.asarray(yaw, dtype=float)[ih])


def resample(tc, U, th, yaw, ts_s: float):
    """Uniform grid: y[k] = heading [deg] at t_k, U[k] = the command in force over [t_k, t_k+1)."""
    if not (math.isfinite(ts_s) and ts_s > 0.0):
        raise ValueError(f"--ts must be > 0 s, got {ts_s}")
    eps = 1e-6
    # the grid is anchored on the first command, so commands issued on a ts multiple change
    # exactly at grid times (the ZOH assumption of the discrete models)
    t0 = tc[0] + max(0.0, math.ceil((th[0] - tc[0]) / ts_s - eps)) * ts_s
    n = int(math.floor((th[-1] - t0) / ts_s + eps)) + 1
    t = t0 + np.arange(n) * ts_s
    ic = np.searchsorted(tc, t + eps, side="right") - 1
    ih = np.searchsorted(th, t + eps, side="right") - 1
    if np.any(ih < 0):
        raise ValueError("no heading sample before the first grid time")
    stale = t - th[ih]
    if np.max(stale) > 2.0 * ts_s + eps:
        k = int(np.argmax(stale))
        raise ValueError(f"heading gap of {stale[k]:.3f} s at t = {t[k]:.2f} s exceeds 2 * ts "
                         f"({2 * ts_s:g} s): choose a longer --ts")
    y = np.rad2deg(np.unwrap(yaw))[ih]
    Ug = np.where((ic >= 0)[:, None], U[np.clip(ic, 0, None)], 0.0)
    return t, y, Ug


def run_sysid(bag, out, ts_s=0.1, orders: Orders | None = None, split=0.5,
              heading_topic=C.COMPASS.name, model="tf") -> dict:
    """The whole ``mwcv sysid`` workflow; returns the report dict (also the --json output)."""
    if model not in CLI_KIND:
        raise ValueError(f"--model must be one of {sorted(CLI_KIND)}, got {model}")
    orders = orders or Orders()
    if orders.nk != 1:
        raise ValueError(f"the plant YAML needs continuous transfer functions: use nk = 1 (got {orders.nk})")
    tc, U, th, yaw = load_series(bag, heading_topic)
    t, y, Ug = resample(tc, U, th, yaw, ts_s)
    res = identify(y, Ug, ts_s, orders, split)
    kind = CLI_KIND[model]
    mdl = res.models[(kind, "miso")]
    header = (f"Identified by `mwcv sysid` from {bag} ({KIND_NAMES[kind]} MISO, Ts {ts_s:g} s, orders "
              f"{orders}).\nFit to the validation data: {res.fits[kind]['miso']:.2f} %. "
              "Heading [deg] per wheel command, descending powers of s.")
    text = plant_yaml(mdl, WHEEL_NAMES, header)
    Path(out).write_text(text)
    channels = {}
    for i, w in enumerate(WHEEL_NAMES):
        num, den = mdl.to_continuous(i)
        channels[w] = {"num": num.tolist(), "den": den.tolist(), "dc_gain_deg": float(num[-1] / den[-1]),
                       "poles": [[float(p.real), float(p.imag)] for p in np.roots(den)]}
    return {"bag": str(bag), "out": str(out), "ts_s": ts_s, "samples": int(y.size),
            "n_estimation": res.n_estimation, "n_validation": res.n_validation,
            "orders": orders.__dict__, "fits_percent": res.fits, "model": kind,
            "offset_deg": mdl.offset, "channels": channels}


def format_report(rep: dict) -> str:
    lines = [f"bag {rep['bag']}: {rep['samples']} samples at Ts {rep['ts_s']:g} s "
             f"({rep['n_estimation']} estimation, {rep['n_validation']} validation)",
             f"orders {rep['orders']}",
             "fit to validation data [%] (thesis Tables 7-1..7-3: SISO per wheel; MISO: all four)",
             f"  {'model':<9}" + "".join(f"{w.upper():>9}" for w in WHEEL_NAMES) + f"{'MISO':>9}"]
    for kind, f in rep["fits_percent"].items():
        lines.append(f"  {KIND_NAMES[kind]:<9}" + "".join(f"{f[w]:9.2f}" for w in WHEEL_NAMES)
                     + f"{f['miso']:9.2f}")
    lines.append(f"written {rep['out']} ({KIND_NAMES[rep['model']]} MISO, offset {rep['offset_deg']:.3f} deg):")
    for w, c in rep["channels"].items():
        num = " ".join(f"{v:+.4g}" for v in c["num"])
        den = " ".join(f"{v:+.4g}" for v in c["den"])
        lines.append(f"  G_{w.upper()}: num [{num}] den [{den}]  DC {c['dc_gain_deg']:+.3f} deg/unit")
    return "\n".join(lines)


def sysid_cmd(ns) -> int:
    import sys
    try:
        orders = Orders.parse(ns.orders)
        rep = run_sysid(ns.bag, ns.out, ns.ts, orders, ns.split, ns.heading_topic, ns.model)
    except (ValueError, BagError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(rep, indent=2) if ns.json else format_report(rep))
    return 0
