"""The rtklibexplorer walk scored on RTK epochs it was not fed:
``python -m mwcv_localization.testing.walk``.

The same IMU family as issue 15's unseen drive (TDK ICM45686) and an RTK solution
(``gnss_1730_sf.pos``, 4 Hz, 349 of 536 epochs fixed). Read with the walk importer's own
parsers (:func:`~..importers.read_walk_imu`, :func:`~..importers.walk_reference`: the same
samples, stamps and ellipsoidal heights as ``mwcv import walk``), then:

* ``/gps/fix``: the **fixed** (Q=1) epochs decimated to 1 Hz (the first fixed epoch of every
  GPS second), covariance from the file's sigmas and correlations (type 3, as the importer);
  float epochs are never fed;
* reference: every fixed epoch that was **not** fed (3 of 4 at 4 Hz, and all of them inside
  an outage);
* runs: every 1 Hz fix, and 10 s outages (as many as fit from 40 s after the first fix, 15 s
  of fixes between) through ``mwcv fuse``'s :class:`~..offline.GnssThinning`;
* scored by :mod:`.score` (convergence within 0.5 m from 30 s after the first output,
  horizontal RMS, RMS of the per-outage maxima, rate, finiteness).

Parameters: ``params/walk.yaml`` by default (the IMU mounting of this recording and no
ground-vehicle constraints: a pedestrian), or ``--params``. The IMU is in its sensor axes
(``imu_link``), as the importer writes it.
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

from . import score as S

from mwcv_msgs_py.units import NS_PER_S as _NS


def walk_inputs(data_dir: str | Path | None = None, fix_rate_hz: float = 1.0):
    """``(messages, reference, info)``: the fusion inputs (IMU + fed fixes, receive order) and
    the reference ``(stamps, lla)`` of the fixed epochs not fed."""
    from mwcv_msgs_py import contract as C

    from .. import msgconv as M
    from ..importers import (NAVSAT_SERVICE_GALILEO, NAVSAT_SERVICE_GPS, STATUS_GBAS, WALK_DIR,
                             _rtklib_cov_enu, default_data_dir, read_walk_imu, walk_reference)

    d = Path(data_dir) if data_dir else default_data_dir()
    d = d / WALK_DIR
    t_imu, w, a, _ = read_walk_imu(d / "imu_1730.csv", d / "imu_1730.csv.tag")
    pos, h_ell, _ = walk_reference(d)
    t_fix = np.round(pos["t"] * _NS).astype(np.int64)
    fixed = pos["Q"] == 1
    period = int(round(_NS / fix_rate_hz))
    bucket = t_fix // period
    fed = np.zeros(len(t_fix), dtype=bool)
    seen: set = set()
    for k in np.flatnonzero(fixed):
        if bucket[k] not in seen:
            seen.add(bucket[k])
            fed[k] = True
    ref = fixed & ~fed
    items = [(int(round(t * _NS)), 0, k) for k, t in enumerate(t_imu)]
    items += [(int(t_fix[k]), 1, int(k)) for k in np.flatnonzero(fed)]
    items.sort()
    svc = NAVSAT_SERVICE_GPS | NAVSAT_SERVICE_GALILEO
    msgs = []
    for t, kind, k in items:
        if kind == 0:
            msgs.append((C.IMU.name, t, M.imu_msg(t, C.IMU.frame_id, w[k], a[k])))
        else:
            cov = _rtklib_cov_enu(*(pos[x][k] for x in ("sdn", "sde", "sdu", "sdne", "sdeu",
                                                       "sdun")))
            msgs.append((C.GPS_FIX.name, t, M.navsatfix_msg(
                t, C.GPS_FIX.frame_id, pos["lat"][k], pos["lon"][k], h_ell[k], cov, 3,
                STATUS_GBAS, svc)))
    reference = (t_fix[ref], np.stack([pos["lat"][ref], pos["lon"][ref], h_ell[ref]], axis=1))
    info = {"data_dir": str(d), "epochs": int(len(t_fix)), "fixed": int(fixed.sum()),
            "fed": int(fed.sum()), "reference_epochs": int(ref.sum()),
            "sigma_h_median_m": float(np.median(np.hypot(pos["sdn"][fed], pos["sde"][fed])))}
    return msgs, reference, info


def run_walk(params=None, data_dir=None, n10: int = 11, fix_rate_hz: float = 1.0) -> dict:
    """Both runs (every 1 Hz fixed epoch; 10 s outages) scored on the withheld epochs."""
    import time

    from ..core.params import PARAMS_DIR, load_params
    from ..offline import GnssThinning, make_fusion, run_fusion
    from .matrix import n_outages

    params = params if params is not None else load_params(PARAMS_DIR / "walk.yaml")
    msgs, ref, info = walk_inputs(data_dir, fix_rate_hz)
    t0 = msgs[0][1]
    t_fix0 = next(t for topic, t, _ in msgs if topic == "/gps/fix")
    t_from = (t_fix0 - t0) / 1e9 + 40.0
    t_to = (msgs[-1][1] - t0) / 1e9 - 5.0
    n = n_outages(t_to - t_from, 10.0, n10)
    res = {"info": info, "runs": {}}
    for run, outages in (("fixes", []), ("outage_10s", S.outage_windows(t_from, t_to, n, 10.0)
                                         if n else [])):
        if run != "fixes" and not outages:
            continue
        thin = GnssThinning(t0, outages)
        fu = make_fusion(params)
        w0 = time.perf_counter()
        outs = list(run_fusion(msgs, fu, thin))
        wall = time.perf_counter() - w0
        r = S.score(S.track_from_outputs(outs), ref, thin.windows_ns)
        r.update(outages_s=[list(o) for o in outages], wall_s=wall,
                 counters={k: getattr(fu.counters, k) for k in ("fix_accepted", "fix_rejected",
                                                                "reanchor")})
        r["pass"] = S.check(r, run)
        res["runs"][run] = r
    return res


def main(argv=None) -> int:
    """``python -m mwcv_localization.testing.walk [--params YAML ...] [--data-dir D] [--json]``."""
    import argparse

    from ..core.params import PARAMS_DIR, load_params

    ap = argparse.ArgumentParser(prog="python -m mwcv_localization.testing.walk",
                                 description="The walk's fixed RTK epochs at 1 Hz as /gps/fix, "
                                             "scored on the fixed epochs not fed.")
    ap.add_argument("--params", action="append", default=None, metavar="YAML",
                    help="parameter files over the defaults (default: params/walk.yaml)")
    ap.add_argument("--data-dir", default=None)
    ap.add_argument("--fix-rate", type=float, default=1.0, metavar="HZ",
                    help="feed the fixed epochs at this rate (default 1 Hz; 4 = all of them, "
                         "then nothing is left to score but the outages)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    import logging

    logging.disable(logging.WARNING)
    params = load_params(*(a.params or [PARAMS_DIR / "walk.yaml"]))
    res = run_walk(params, a.data_dir, fix_rate_hz=a.fix_rate)
    if a.json:
        print(json.dumps(res, indent=2, default=float))
        return 0
    i = res["info"]
    print(f"walk: {i['fixed']} of {i['epochs']} RTK epochs fixed, {i['fed']} fed at 1 Hz, "
          f"scored on {i['reference_epochs']} withheld (params {a.params or 'walk.yaml'})")
    for run, r in res["runs"].items():
        line = (f"  {run}: converged {100 * r.get('convergence_share', 0):.1f} %, horizontal "
                f"RMS {r.get('horizontal_rms_m', math.nan):.3f} m, max "
                f"{r.get('horizontal_max_m', math.nan):.3f} m")
        if r.get("outages"):
            line += (f"; {len(r['outages'])} outages: RMS of max "
                     f"{r['rms_of_max_m']:.2f} m")
        print(line + f"; rate {r.get('rate_hz', 0):.1f} Hz, finite {r['all_finite']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
