"""Score a fused bag against a reference: ``mwcv eval-fusion OUT_BAG --reference REF_BAG``.

Reference: ``/reference/fix`` (NavSatFix, e.g. from the importers) or, if absent,
``/ground_truth/odom`` (simulator, map frame). The reference is interpolated linearly (in ENU
metres) at each fused output stamp; stamps outside the reference span, or between reference
samples more than ``max_gap_s`` apart, are skipped.

* NavSatFix reference: fused ``/gps/filtered`` (base_link lat/lon/alt) and the reference
  are both converted to ENU at the first reference point (exact, through ECEF).
* Odometry reference: fused ``/odometry/filtered`` positions are compared in the map frame
  directly (the fusion's datum must be the simulator's map origin: set ``datum``).

Statistics: horizontal (EN) and vertical error RMS, max and 95th percentile over all output
stamps, and for each GNSS outage window of the fused bag (read from its ``custom_data``
``mwcv_fuse``, written by ``mwcv fuse``): horizontal error at the window start, at its end,
the maximum inside, and the growth (end - start). If the reference bag also holds
``/gps/fix``, the raw fixes are scored the same way, for comparison.
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

from mwcv_msgs_py import contract as C
from mwcv_msgs_py.bag import BagError, custom_data, read_messages

from . import msgconv as M
from .core import earth


def _load_fixes(path, topic) -> tuple[np.ndarray, np.ndarray]:
    t, lla = [], []
    for _, _, _, msg in read_messages(path, [topic]):
        if msg.status.status < 0 or not all(map(math.isfinite, (msg.latitude, msg.longitude,
                                                                  msg.altitude))):
            continue
        t.append(M.stamp_ns(msg.header))
        lla.append((msg.latitude, msg.longitude, msg.altitude))
    return np.array(t, dtype=np.int64), np.array(lla, dtype=float).reshape(-1, 3)


def _load_odom(path, topic) -> tuple[np.ndarray, np.ndarray]:
    t, p = [], []
    for _, _, _, msg in read_messages(path, [topic]):
        t.append(M.stamp_ns(msg.header))
        q = msg.pose.pose.position
        p.append((q.x, q.y, q.z))
    return np.array(t, dtype=np.int64), np.array(p, dtype=float).reshape(-1, 3)


def velocity_direction(fused_bag: str | Path, min_speed_mps: float = 5.0) -> dict:
    """Median direction of the fused velocity in ``base_link`` (``/odometry/filtered`` twist)
    while faster than ``min_speed_mps``: ``pitch_deg = atan2(v_z, v_x)``,
    ``yaw_deg = atan2(v_y, v_x)``.

    For a wheeled vehicle both are ~0 when ``imu_mounting_rpy_deg`` is right (the vehicle moves
    along its x axis), so a run without constraints (``zupt_enabled``/``nhc_enabled`` false)
    calibrates the mounting: add ``pitch_deg`` to its pitch and subtract ``yaw_deg`` from its
    yaw (small angles).
    """
    v = np.array([(m.twist.twist.linear.x, m.twist.twist.linear.y, m.twist.twist.linear.z)
                  for _, _, _, m in read_messages(fused_bag, [C.ODOM_FILTERED.name])],
                 dtype=float).reshape(-1, 3)
    v = v[np.hypot(v[:, 0], v[:, 1]) > min_speed_mps]
    if not len(v):
        return {"n": 0}
    return {"n": int(len(v)), "min_speed_mps": min_speed_mps,
            "pitch_deg": float(np.degrees(np.median(np.arctan2(v[:, 2], v[:, 0])))),
            "yaw_deg": float(np.degrees(np.median(np.arctan2(v[:, 1], v[:, 0]))))}


def _to_enu(lla: np.ndarray, origin) -> np.ndarray:
    return earth.geodetic_to_enu(np.radians(lla[:, 0]), np.radians(lla[:, 1]), lla[:, 2],
                                 *origin)


def interpolate(t_ref: np.ndarray, x_ref: np.ndarray, t: np.ndarray, max_gap_s: float
                ) -> tuple[np.ndarray, np.ndarray]:
    """Linear interpolation of ``x_ref`` (N, 3) at ``t``; returns (values, valid mask)."""
    order = np.argsort(t_ref, kind="stable")
    t_ref, x_ref = t_ref[order], x_ref[order]
    j = np.searchsorted(t_ref, t, side="right")
    ok = (j > 0) & (j < len(t_ref))
    jj = np.clip(j, 1, len(t_ref) - 1)
    t0, t1 = t_ref[jj - 1], t_ref[jj]
    ok &= (t1 - t0) <= max_gap_s * 1e9
    ok |= np.isin(t, t_ref)
    w = np.where(t1 > t0, (t - t0) / np.maximum(t1 - t0, 1), 0.0)[:, None]
    x = x_ref[jj - 1] * (1 - w) + x_ref[jj] * w
    return x, ok


def error_stats(err_h: np.ndarray, err_v: np.ndarray) -> dict:
    if len(err_h) == 0:
        return {"n": 0}
    return {"n": int(len(err_h)),
            "horizontal_rms_m": float(np.sqrt(np.mean(err_h**2))),
            "horizontal_max_m": float(np.max(err_h)),
            "horizontal_p95_m": float(np.percentile(err_h, 95)),
            "vertical_rms_m": float(np.sqrt(np.mean(err_v**2))),
            "vertical_max_m": float(np.max(np.abs(err_v)))}


def outage_stats(t_ns: np.ndarray, eh: np.ndarray, ev: np.ndarray, windows_ns,
                 t0_ns: int | None = None) -> dict:
    """Per-outage statistics of horizontal/vertical errors ``eh``, ``ev`` at stamps ``t_ns``.

    For each window ``[a, b)``: the horizontal error at its start (last sample before it),
    at its end, the maximum and RMS inside and the growth (end - start). Also
    ``outside_outages_plus_10s``: the statistics away from the outages and the 10 s after each
    (the filter with fixes).
    """
    res: dict = {"outages": []}
    for a, b in windows_ns:
        inside = (t_ns >= a) & (t_ns < b)
        d = {"start_s": (a - (a if t0_ns is None else t0_ns)) / 1e9, "length_s": (b - a) / 1e9}
        if inside.any():
            k0 = int(np.flatnonzero(inside)[0])
            k1 = int(np.flatnonzero(inside)[-1])
            before = np.flatnonzero(t_ns < a)
            e0 = float(eh[before[-1]]) if len(before) else float(eh[k0])
            d.update({"n": int(inside.sum()), "horizontal_error_at_start_m": e0,
                      "horizontal_error_at_end_m": float(eh[k1]),
                      "horizontal_max_m": float(eh[inside].max()),
                      "horizontal_rms_m": float(np.sqrt(np.mean(eh[inside] ** 2))),
                      "horizontal_growth_m": float(eh[k1] - e0),
                      "vertical_max_m": float(np.abs(ev[inside]).max())})
        else:
            d["n"] = 0
        res["outages"].append(d)
    if len(windows_ns):
        outside = np.ones(len(t_ns), dtype=bool)
        for a, b in windows_ns:
            outside &= ~((t_ns >= a) & (t_ns < b + 10 * 10**9))
        res["outside_outages_plus_10s"] = error_stats(eh[outside], ev[outside])
    return res


def evaluate(fused_bag: str | Path, reference_bag: str | Path, max_gap_s: float = 1.0) -> dict:
    """Error statistics of a fused bag against a reference bag (module docstring)."""
    meta = custom_data(fused_bag).get("mwcv_fuse")
    fuse_info = json.loads(meta) if meta else {}
    t_ref, lla_ref = _load_fixes(reference_bag, C.REFERENCE_FIX.name)
    if len(t_ref):
        origin = (math.radians(lla_ref[0, 0]), math.radians(lla_ref[0, 1]), lla_ref[0, 2])
        x_ref = _to_enu(lla_ref, origin)
        t_f, lla_f = _load_fixes(fused_bag, C.GPS_FILTERED.name)
        x_f = _to_enu(lla_f, origin) if len(t_f) else np.zeros((0, 3))
        ref_name = C.REFERENCE_FIX.name
    else:
        t_ref, x_ref = _load_odom(reference_bag, C.GROUND_TRUTH.name)
        if not len(t_ref):
            raise BagError(f"{reference_bag}: neither {C.REFERENCE_FIX.name} nor "
                           f"{C.GROUND_TRUTH.name} found")
        t_f, x_f = _load_odom(fused_bag, C.ODOM_FILTERED.name)
        origin = None
        ref_name = C.GROUND_TRUTH.name
    if not len(t_f):
        raise BagError(f"{fused_bag}: no fused output ({C.GPS_FILTERED.name} / "
                       f"{C.ODOM_FILTERED.name})")
    xr, ok = interpolate(t_ref, x_ref, t_f, max_gap_s)
    e = x_f[ok] - xr[ok]
    t_ok = t_f[ok]
    eh = np.hypot(e[:, 0], e[:, 1])
    ev = e[:, 2]
    res = {"fused_bag": str(fused_bag), "reference_bag": str(reference_bag),
           "reference_topic": ref_name, "overall": error_stats(eh, ev)}
    res.update(outage_stats(t_ok, eh, ev, fuse_info.get("outages_ns", []),
                            fuse_info.get("bag_start_ns")))
    if origin is not None:
        t_g, lla_g = _load_fixes(reference_bag, C.GPS_FIX.name)
        if len(t_g):
            xg = _to_enu(lla_g, origin)
            xr2, ok2 = interpolate(t_ref, x_ref, t_g, max_gap_s)
            eg = xg[ok2] - xr2[ok2]
            res["gnss_fix"] = error_stats(np.hypot(eg[:, 0], eg[:, 1]), eg[:, 2])
    if origin is not None:
        res["velocity_direction_base_link"] = velocity_direction(fused_bag)
    if fuse_info:
        res["fuse"] = {k: fuse_info.get(k) for k in ("gps_rate_hz", "outages_s",
                                                     "realtime_factor", "final_mode")}
    return res


def eval_cmd(args) -> int:
    """`mwcv eval-fusion OUT_BAG --reference REF_BAG [--json]`."""
    try:
        r = evaluate(args.fused_bag, args.reference, args.max_gap)
    except (BagError, FileNotFoundError, ValueError) as exc:
        print(f"mwcv eval-fusion: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(r, indent=2))
        return 0
    o = r["overall"]
    print(f"{r['fused_bag']} vs {r['reference_topic']} of {r['reference_bag']}:")
    if o["n"] == 0:
        print("  no overlapping samples")
        return 1
    print(f"  horizontal RMS {o['horizontal_rms_m']:.3f} m, max {o['horizontal_max_m']:.3f} m, "
          f"p95 {o['horizontal_p95_m']:.3f} m; vertical RMS {o['vertical_rms_m']:.3f} m, max "
          f"{o['vertical_max_m']:.3f} m ({o['n']} samples)")
    if "gnss_fix" in r and r["gnss_fix"].get("n"):
        g = r["gnss_fix"]
        print(f"  (raw /gps/fix: horizontal RMS {g['horizontal_rms_m']:.3f} m, vertical RMS "
              f"{g['vertical_rms_m']:.3f} m)")
    vd = r.get("velocity_direction_base_link", {})
    if vd.get("n"):
        print(f"  velocity direction in base_link (median above {vd['min_speed_mps']:g} m/s): "
              f"pitch {vd['pitch_deg']:+.2f} deg, yaw {vd['yaw_deg']:+.2f} deg (for a wheeled "
              "vehicle without constraints: the IMU mounting error)")
    for d in r["outages"]:
        if d.get("n"):
            print(f"  outage {d['start_s']:.1f}+{d['length_s']:.1f} s: horizontal error "
                  f"{d['horizontal_error_at_start_m']:.2f} -> {d['horizontal_error_at_end_m']:.2f}"
                  f" m (max {d['horizontal_max_m']:.2f} m, growth "
                  f"{d['horizontal_growth_m']:+.2f} m)")
        else:
            print(f"  outage {d['start_s']:.1f}+{d['length_s']:.1f} s: no samples")
    return 0


# ============================================================================ outage study
#: Outage start times [s from the bag start] on the 60 s comma2k19 segment, per length [s]: every
#: 5 s from 10 s (the filter has converged) while the outage ends by 55 s (fixes after it).
COMMA_OUTAGES_S = {10.0: (10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0, 45.0),
                   30.0: (10.0, 15.0, 20.0, 25.0)}


def reference_enu(bag: str | Path):
    """``/reference/fix`` of a bag as (stamps [ns], ENU [m] at its first point, origin)."""
    t_ref, lla_ref = _load_fixes(bag, C.REFERENCE_FIX.name)
    if not len(t_ref):
        raise BagError(f"{bag}: no {C.REFERENCE_FIX.name}")
    origin = (math.radians(lla_ref[0, 0]), math.radians(lla_ref[0, 1]), lla_ref[0, 2])
    return t_ref, _to_enu(lla_ref, origin), origin


def score_outputs(outputs, reference, max_gap_s: float = 1.0):
    """Errors of in-memory :class:`~.core.fusion.FusionOutput` items against
    :func:`reference_enu`, where the reference interpolates (what :func:`evaluate` computes from
    a fused bag's ``/gps/filtered``).

    Returns
    -------
    t_ns, eh, ev, e_along, e_cross : ndarray
        Stamps, horizontal and vertical error [m], and the horizontal error split along and
        across the reference's direction of travel [m] (signed).
    """
    t_ref, x_ref, origin = reference
    t = np.array([o.stamp_ns for o in outputs], dtype=np.int64)
    lla = np.array([(o.lat_deg, o.lon_deg, o.alt_m) for o in outputs], dtype=float).reshape(-1, 3)
    if not len(t):
        z = np.zeros(0)
        return t, z, z, z, z
    xr, ok = interpolate(t_ref, x_ref, t, max_gap_s)
    e = _to_enu(lla, origin)[ok] - xr[ok]
    order = np.argsort(t_ref, kind="stable")
    v_ref = np.gradient(x_ref[order], t_ref[order] / 1e9, axis=0)
    vr, _ = interpolate(t_ref[order], v_ref, t[ok], max_gap_s)
    d = vr[:, :2] / np.maximum(np.hypot(vr[:, 0], vr[:, 1]), 1e-6)[:, None]
    along = e[:, 0] * d[:, 0] + e[:, 1] * d[:, 1]
    cross = d[:, 0] * e[:, 1] - d[:, 1] * e[:, 0]
    return t[ok], np.hypot(e[:, 0], e[:, 1]), e[:, 2], along, cross


SHIPPED = "loose + NHC + ZUPT + odometer (shipped)"
NO_ODOMETER = "loose + NHC + ZUPT, no odometer"


def outage_configs(params_file: str | Path | None = None) -> dict:
    """The filters compared by :func:`outage_study`, all from the shipped comma2k19 parameters:
    the loosely coupled filter alone (constraints and odometer off), with NHC + ZUPT but
    without the odometer (the issue-10 filter), as shipped (NHC + ZUPT + the CAN wheel speed
    with its scale-factor state), the odometer without NHC/ZUPT, the odometer without the
    scale state (its sigma as noise, as in the raw modes), the odometer row as a consider
    update of the vertical channel (``odom_consider_vertical``), the odometer point at the IMU
    (lever arm ignored), the shipped filter on a wheel speed
    scaled by 1.03 (an odometer 3 % off, beyond the 2 % prior: the scale state must find it)
    and yawed by 0.8 deg; then the NHC studies without odometer: each NHC row with the optimal
    gain instead of the along-track consider update, the NHC with the IMU mounting and lever
    arm ignored, and the NHC filter and the optimal lateral update with the IMU yawed by
    +-0.8 deg (what an uncalibrated mounting yaw costs).

    A value is a :class:`FusionParams`, or ``(params, speed_scale)``: every ``/vehicle/speed``
    sample multiplied by ``speed_scale`` before the fusion sees it."""
    from .core.params import PARAMS_DIR, load_params

    f = params_file or PARAMS_DIR / "comma.yaml"
    base = load_params(f)
    m = list(base.imu_mounting_rpy_deg)

    def yawed(d: float) -> list[float]:
        return [m[0], m[1], m[2] + d]

    def nodo(**kw):
        return load_params(f, odom_enabled=False, **kw)

    return {"loose, no constraints": nodo(zupt_enabled=False, nhc_enabled=False),
            NO_ODOMETER: nodo(),
            SHIPPED: base,
            "loose + odometer, no NHC/ZUPT": load_params(f, zupt_enabled=False,
                                                         nhc_enabled=False),
            "odometer without the scale state": load_params(f, odom_scale_state=False),
            "odometer, vertical channel as consider states": load_params(
                f, odom_consider_vertical=True),
            "odometer lever arm ignored": load_params(f, odom_point_m=[0.0, 0.0, 0.0]),
            "shipped, wheel speed x1.03": (base, 1.03),
            "shipped, mounting yaw +0.8 deg": load_params(f, imu_mounting_rpy_deg=yawed(0.8)),
            "no odometer: NHC lateral row with the optimal gain": nodo(
                nhc_lateral_consider_along_track=False),
            "no odometer: NHC vertical row with the optimal gain": nodo(
                nhc_vertical_consider_along_track=False),
            "no odometer: NHC, mounting and lever arm ignored": nodo(
                imu_mounting_rpy_deg=[0.0, 0.0, 0.0], nhc_point_m=[0.0, 0.0, 0.0]),
            "no odometer: mounting yaw +0.8 deg": nodo(imu_mounting_rpy_deg=yawed(0.8)),
            "no odometer: mounting yaw -0.8 deg": nodo(imu_mounting_rpy_deg=yawed(-0.8)),
            "no odometer: optimal lateral gain, yaw +0.8 deg": nodo(
                nhc_lateral_consider_along_track=False, imu_mounting_rpy_deg=yawed(0.8)),
            "no odometer: optimal lateral gain, yaw -0.8 deg": nodo(
                nhc_lateral_consider_along_track=False, imu_mounting_rpy_deg=yawed(-0.8))}


def _scaled_speed(msgs, scale: float):
    """The inputs with every ``/vehicle/speed`` linear.x multiplied by ``scale`` (copies)."""
    import copy

    out = []
    for topic, t, m in msgs:
        if topic == C.VEHICLE_SPEED.name:
            m = copy.deepcopy(m)
            m.twist.twist.linear.x = m.twist.twist.linear.x * scale
        out.append((topic, t, m))
    return out


def _rms(x) -> float:
    x = np.asarray(x, dtype=float)
    return float(np.sqrt(np.mean(x**2))) if len(x) else math.nan


def outage_study(bag: str | Path, configs: dict, outages_s: dict | None = None,
                 gps_rate_hz: float = 1.0, progress=None) -> dict:
    """GNSS outages on a real recording, for several filter configurations.

    For each configuration: one run with every fix (at ``gps_rate_hz``) and one run per
    outage (``{length_s: (start_s, ...)}``, default :data:`COMMA_OUTAGES_S`), in memory with
    exactly ``mwcv fuse``'s feeding, thinning and outage windows (:func:`~.offline.run_fusion`),
    scored against ``/reference/fix`` like ``mwcv eval-fusion``.

    Returns
    -------
    dict
        ``configs[name]``: ``with_fixes`` (error statistics of the run without outages),
        ``outages[length]`` (per-outage dicts of :func:`outage_stats`),
        ``rms_of_max_m[length]`` (RMS over the start times of the per-outage maximum
        horizontal error), ``mean_growth_m[length]`` (mean of maximum minus the error at
        the outage start), ``rms_of_max_parts_m[length]`` (the same RMS of the maxima of
        the along-track, cross-track and vertical errors), ``ratio_to_first[length]`` (the
        horizontal RMS over the first configuration's), the constraint counters of the run
        with fixes and ``trace`` (time [s], horizontal error [m]) of every run, for the plots.
    """
    from .core.fusion import FusionOutput, LooseFusion
    from .offline import GnssThinning, load_inputs, run_fusion

    outages_s = outages_s or COMMA_OUTAGES_S
    t0, msgs = load_inputs(bag)
    ref = reference_enu(bag)
    res = {"bag": str(bag), "gps_rate_hz": gps_rate_hz,
           "outages_s": {str(k): list(v) for k, v in outages_s.items()}, "configs": {}}
    jobs = [(None, None)] + [(ln, s0) for ln, starts in outages_s.items() for s0 in starts]
    for name, params in configs.items():
        c: dict = {"outages": {}, "trace": {}}
        inputs = msgs
        if isinstance(params, tuple):
            params, scale = params
            inputs = _scaled_speed(msgs, scale)
        for ln, s0 in jobs:
            thin = GnssThinning(t0, [] if ln is None else [(s0, ln)], gps_rate_hz)
            fu = LooseFusion(params)
            outs = [o for o in run_fusion(inputs, fu, thin) if isinstance(o, FusionOutput)]
            t, eh, ev, e_al, e_cr = score_outputs(outs, ref)
            key = "fixes" if ln is None else f"{ln:g}@{s0:g}"
            c["trace"][key] = ((t - t0) / 1e9, eh)
            if ln is not None:
                st = outage_stats(t, eh, ev, thin.windows_ns, t0)["outages"]
                a, b = thin.windows_ns[0]
                inside = (t >= a) & (t < b)
                if inside.any():
                    st[0]["along_track_max_m"] = float(np.abs(e_al[inside]).max())
                    st[0]["cross_track_max_m"] = float(np.abs(e_cr[inside]).max())
                c["outages"].setdefault(str(ln), []).extend(st)
            if ln is None:
                c["with_fixes"] = error_stats(eh, ev)
                cn = fu.counters
                c["counters"] = {k: getattr(cn, k) for k in (
                    "nhc", "nhc_rejected", "zupt", "zupt_rejected", "zaru", "heading_hold",
                    "standstill_vetoed", "fix_accepted", "fix_rejected", "odom",
                    "odom_rejected")}
                c["odom_scale"] = fu.odom_scale if fu._sf is not None else None
            if progress is not None:
                progress(name, key)
        c["rms_of_max_m"], c["mean_growth_m"], c["rms_of_max_parts_m"] = {}, {}, {}
        for ln, lst in c["outages"].items():
            ok = [d for d in lst if d.get("n")]
            mx = np.array([d["horizontal_max_m"] for d in ok])
            e0 = np.array([d["horizontal_error_at_start_m"] for d in ok])
            c["rms_of_max_m"][ln] = _rms(mx)
            c["mean_growth_m"][ln] = float(np.mean(mx - e0)) if len(mx) else math.nan
            c["rms_of_max_parts_m"][ln] = {
                k: _rms([d[f"{k}_max_m"] for d in ok]) for k in ("along_track", "cross_track",
                                                                  "vertical")}
        res["configs"][name] = c
    first = next(iter(res["configs"].values()))
    for c in res["configs"].values():
        c["ratio_to_first"] = {ln: v / first["rms_of_max_m"][ln]
                               for ln, v in c["rms_of_max_m"].items()}
    return res


def outage_table(res: dict) -> str:
    """The markdown table of an :func:`outage_study` result."""
    lens = list(next(iter(res["configs"].values()))["rms_of_max_m"])
    n = {ln: len(v) for ln, v in res["outages_s"].items()}
    head = ["filter", f"fixes at {res['gps_rate_hz']:g} Hz: horizontal RMS [m]"]
    for ln in lens:
        head.append(f"{float(ln):g} s outages (x{n[ln]}): RMS of max horizontal [m] (vs first)")
    ln_last = lens[-1]
    head += [f"{float(ln_last):g} s: along / cross-track / vertical [m]", "NHC updates",
             "ZUPT updates", "odometer updates (rejected)"]
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, c in res["configs"].items():
        cells = [name, f"{c['with_fixes']['horizontal_rms_m']:.2f}"]
        for ln in lens:
            cells.append(f"{c['rms_of_max_m'][ln]:.2f} (x{c['ratio_to_first'][ln]:.2f})")
        pt = c["rms_of_max_parts_m"][ln_last]
        cells += [f"{pt['along_track']:.1f} / {pt['cross_track']:.1f} / {pt['vertical']:.1f}",
                  str(c["counters"]["nhc"]), str(c["counters"]["zupt"]),
                  f"{c['counters']['odom']} ({c['counters']['odom_rejected']})"]
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows) + "\n"


def outage_plots(res: dict, img_dir: str | Path, prefix: str = "fusion_outages",
                 n_configs: int = 5) -> list[Path]:
    """``<prefix>_max.png`` (per-outage maximum horizontal error, every start time, the first
    ``n_configs`` filters) and ``<prefix>_trace.png`` (horizontal error against time for one
    10 s and one 30 s outage) in ``img_dir``."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    img_dir = Path(img_dir)
    img_dir.mkdir(parents=True, exist_ok=True)
    cfgs = dict(list(res["configs"].items())[:n_configs])
    lens = list(res["outages_s"])
    fig, axs = plt.subplots(1, len(lens), figsize=(6.0 * len(lens), 4.0))
    axs = np.atleast_1d(axs)
    w = 0.8 / len(cfgs)
    for ax, ln in zip(axs, lens):
        starts = res["outages_s"][ln]
        x = np.arange(len(starts))
        for k, (name, c) in enumerate(cfgs.items()):
            ax.bar(x + (k - (len(cfgs) - 1) / 2) * w,
                   [d.get("horizontal_max_m", np.nan) for d in c["outages"][ln]], w,
                   label=f"{name} (RMS {c['rms_of_max_m'][ln]:.1f} m)")
        ax.set_xticks(x, [f"{s:g}" for s in starts])
        ax.set_xlabel("outage start [s from the bag start]")
        ax.set_ylabel("max horizontal error in the outage [m]")
        ax.set_title(f"{float(ln):g} s GNSS outages, fixes at {res['gps_rate_hz']:g} Hz otherwise")
        ax.grid(axis="y", alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    p1 = img_dir / f"{prefix}_max.png"
    fig.savefig(p1, dpi=110)
    plt.close(fig)
    fig, axs = plt.subplots(1, len(lens), figsize=(6.0 * len(lens), 4.0))
    axs = np.atleast_1d(axs)
    for ax, ln in zip(axs, lens):
        starts = res["outages_s"][ln]
        s0 = starts[len(starts) // 2]
        key = f"{float(ln):g}@{s0:g}"
        for name, c in cfgs.items():
            t, eh = c["trace"][key]
            ax.plot(t, eh, lw=1.2, label=name)
        ax.axvspan(s0, s0 + float(ln), color="0.85", zorder=0, label="outage")
        ax.set_xlabel("time [s from the bag start]")
        ax.set_ylabel("horizontal error [m]")
        ax.set_title(f"{float(ln):g} s outage from {s0:g} s")
        ax.set_xlim(max(0.0, s0 - 5.0), min(s0 + float(ln) + 10.0, 60.0))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    p2 = img_dir / f"{prefix}_trace.png"
    fig.savefig(p2, dpi=110)
    plt.close(fig)
    return [p1, p2]


def outages_main(argv=None) -> int:
    """``python -m mwcv_localization.evaluate [--bag B] [--params YAML] [--md F] [--img-dir D]
    [--json]``: the GNSS-outage table of :func:`outage_study` on the comma2k19 recording
    (markdown on stdout or into ``--md``, PNG plots into ``--img-dir``)."""
    import argparse

    from mwcv_msgs_py.bag import BagError

    repo = Path(__file__).resolve().parents[2]
    ap = argparse.ArgumentParser(prog="python -m mwcv_localization.evaluate",
                                 description="GNSS outages with and without the ground-vehicle "
                                             "constraints on a real car recording.")
    ap.add_argument("--bag", default=str(repo / "bags" / "comma2k19_seg40"))
    ap.add_argument("--params", default=None, metavar="YAML",
                    help="base parameter file of every configuration (default params/comma.yaml)")
    ap.add_argument("--gps-rate", type=float, default=1.0, metavar="HZ")
    ap.add_argument("--md", default=None, metavar="FILE", help="write the markdown table here")
    ap.add_argument("--img-dir", default=None, metavar="DIR",
                    help="write fusion_outages_max.png / fusion_outages_trace.png here "
                         "(e.g. docs/img)")
    ap.add_argument("--json", action="store_true", help="print the numbers as JSON")
    args = ap.parse_args(argv)
    try:
        res = outage_study(args.bag, outage_configs(args.params), gps_rate_hz=args.gps_rate,
                           progress=lambda name, key: print(f"  {name}: {key}",
                                                             file=sys.stderr))
    except (BagError, FileNotFoundError, ValueError) as exc:
        print(f"outage study: error: {exc}", file=sys.stderr)
        return 2
    table = outage_table(res)
    if args.md:
        Path(args.md).write_text(table)
    if args.img_dir:
        for p in outage_plots(res, args.img_dir):
            print(f"wrote {p}", file=sys.stderr)
    if args.json:
        out = {k: v for k, v in res.items() if k != "configs"}
        out["configs"] = {n: {k: v for k, v in c.items() if k != "trace"}
                          for n, c in res["configs"].items()}
        print(json.dumps(out, indent=2))
    else:
        print(table, end="")
    return 0


if __name__ == "__main__":
    sys.exit(outages_main())
