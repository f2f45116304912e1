"""The acceptance metrics of issue 15, computed exactly as the issue states them.

Input: the fused track (``/gps/filtered`` of ``mwcv fuse``, or the in-memory
:class:`~..core.fusion.FusionOutput` items) and a reference track (stamps, lat/lon/alt of the
point ``/gps/filtered`` estimates). Both go to ENU metres at the first reference point (exact,
through ECEF); the fused track is interpolated linearly at each **reference epoch**
(:func:`~..evaluate.interpolate`, not across output gaps longer than ``max_gap_s``).

* ``rate_hz``: outputs per second over the output span ((n - 1) / span); must be >= 10 Hz.
* ``all_finite``: every output's latitude, longitude, altitude and position covariance finite
  (non-finite outputs are counted, and left out of the interpolation).
* ``convergence_share``: from ``convergence_delay_s`` (30 s) after the first output on, the
  share of the reference epochs whose horizontal error is at most ``convergence_radius_m``
  (0.5 m). Reference epochs without a fused position (before the first output, in an output
  gap) count as **not** converged: nothing is dropped from the denominator.
* ``horizontal_rms_m``: RMS of the horizontal error over the same epochs (those with a fused
  position; how many lack one is in ``missing_epochs``). With 1 Hz fixes this is the issue's
  "horizontal RMS at most 0.10 m".
* Outages (windows ``[start, start + len)`` [ns]): per window the maximum horizontal error
  over its reference epochs (:func:`~..evaluate.outage_stats`), and ``rms_of_max_m``, the RMS
  of these maxima over the windows (a window with no fused position inside scores inf).

:data:`ACCEPTANCE` holds the issue's bounds; :func:`check` compares a result with them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..core import earth
from ..evaluate import interpolate, outage_stats

#: The acceptance bounds of issue 15 ("Acceptance").
ACCEPTANCE = {
    "min_rate_hz": 10.0,
    "convergence_delay_s": 30.0,
    "convergence_radius_m": 0.5,
    "convergence_share": 0.95,
    "horizontal_rms_m": 0.10,  # 1 Hz RTK fixes
    "outage_10s_rms_of_max_m": 3.0,  # eleven 10 s outages
    "outage_30s_rms_of_max_m": 43.0,  # five 30 s outages
}


@dataclass
class Track:
    """A fused track: stamps [ns], lat/lon/alt (N, 3) [deg, deg, m], and whether each output
    (position and its covariance) was finite."""

    t_ns: np.ndarray
    lla: np.ndarray
    finite: np.ndarray


def track_from_outputs(outputs) -> Track:
    """:class:`Track` of :class:`~..core.fusion.FusionOutput` items (others are ignored)."""
    from ..core.fusion import FusionOutput

    outs = [o for o in outputs if isinstance(o, FusionOutput)]
    t = np.array([o.stamp_ns for o in outs], dtype=np.int64)
    lla = np.array([(o.lat_deg, o.lon_deg, o.alt_m) for o in outs], dtype=float).reshape(-1, 3)
    fin = np.array([bool(np.all(np.isfinite(np.asarray(o.position_covariance_enu_m2))))
                    for o in outs], dtype=bool)
    return Track(t, lla, fin & np.all(np.isfinite(lla), axis=1))


def track_from_bag(fused_bag) -> Track:
    """:class:`Track` of a fused bag's ``/gps/filtered`` (every message, whatever its status)."""
    from mwcv_msgs_py import contract as C
    from mwcv_msgs_py.bag import read_messages

    from ..msgconv import stamp_ns

    t, lla, fin = [], [], []
    for _, _, _, m in read_messages(fused_bag, [C.GPS_FILTERED.name]):
        t.append(stamp_ns(m.header))
        lla.append((m.latitude, m.longitude, m.altitude))
        fin.append(bool(np.all(np.isfinite(np.asarray(m.position_covariance, dtype=float)))))
    lla_a = np.array(lla, dtype=float).reshape(-1, 3)
    return Track(np.array(t, dtype=np.int64), lla_a,
                 np.array(fin, dtype=bool) & np.all(np.isfinite(lla_a), axis=1))


def reference_from_bag(bag, topic: str | None = None):
    """``(stamps [ns], lla (N, 3))`` of a bag's ``/reference/fix`` (valid, finite fixes)."""
    from mwcv_msgs_py import contract as C
    from mwcv_msgs_py.bag import read_messages

    from ..msgconv import stamp_ns

    t, lla = [], []
    for _, _, _, m in read_messages(bag, [topic or C.REFERENCE_FIX.name]):
        if m.status.status >= 0 and all(map(math.isfinite, (m.latitude, m.longitude,
                                                              m.altitude))):
            t.append(stamp_ns(m.header))
            lla.append((m.latitude, m.longitude, m.altitude))
    return np.array(t, dtype=np.int64), np.array(lla, dtype=float).reshape(-1, 3)


def _enu(lla, origin):
    return earth.geodetic_to_enu(np.radians(lla[:, 0]), np.radians(lla[:, 1]), lla[:, 2],
                                 *origin)


def horizontal_errors(track: Track, reference, max_gap_s: float = 0.5):
    """Horizontal and vertical error at each reference epoch: ``(t_ref, eh, ev, valid)``;
    ``eh``/``ev`` are nan where the fused track has no position (``valid`` False)."""
    t_ref, lla_ref = reference
    t_ref = np.asarray(t_ref, dtype=np.int64)
    n = len(t_ref)
    eh, ev = np.full(n, np.nan), np.full(n, np.nan)
    ok = track.finite
    if n == 0 or ok.sum() < 1:
        return t_ref, eh, ev, np.zeros(n, dtype=bool)
    lr = np.radians(lla_ref[0])
    origin = (float(lr[0]), float(lr[1]), float(lla_ref[0, 2]))
    x_ref = _enu(lla_ref, origin)
    tf, xf = track.t_ns[ok], _enu(track.lla[ok], origin)
    if len(tf) == 1:
        xi, valid = np.repeat(xf, n, axis=0), t_ref == tf[0]
    else:
        xi, valid = interpolate(tf, xf, t_ref, max_gap_s)
    e = xi - x_ref
    eh[valid] = np.hypot(e[valid, 0], e[valid, 1])
    ev[valid] = e[valid, 2]
    return t_ref, eh, ev, valid


def score(track: Track, reference, outages_ns=(), max_gap_s: float = 0.5,
          convergence_delay_s: float = ACCEPTANCE["convergence_delay_s"],
          convergence_radius_m: float = ACCEPTANCE["convergence_radius_m"]) -> dict:
    """The metrics of the module docstring for one run (``outages_ns``: its GNSS windows)."""
    n = len(track.t_ns)
    res: dict = {"outputs": int(n), "nonfinite_outputs": int((~track.finite).sum()),
                 "all_finite": bool(track.finite.all()) and n > 0}
    if n < 2:
        res.update(rate_hz=0.0, convergence_share=0.0, horizontal_rms_m=math.inf,
                   epochs=0, missing_epochs=0)
        res["outages"] = [{"n": 0, "horizontal_max_m": math.inf} for _ in outages_ns]
        res["rms_of_max_m"] = math.inf if len(outages_ns) else math.nan
        return res
    span = (track.t_ns[-1] - track.t_ns[0]) / 1e9
    res["rate_hz"] = (n - 1) / span if span > 0 else math.inf
    t_ref, eh, ev, valid = horizontal_errors(track, reference, max_gap_s)
    t_conv = int(track.t_ns[0]) + int(convergence_delay_s * 1e9)
    sel = t_ref >= t_conv
    good = sel & valid
    res["first_output_ns"] = int(track.t_ns[0])
    res["epochs"] = int(sel.sum())
    res["missing_epochs"] = int((sel & ~valid).sum())
    res["convergence_share"] = float((eh[good] <= convergence_radius_m).sum() / sel.sum()) \
        if sel.any() else 0.0
    res["horizontal_rms_m"] = float(np.sqrt(np.mean(eh[good] ** 2))) if good.any() else math.inf
    res["horizontal_max_m"] = float(np.max(eh[good])) if good.any() else math.inf
    res["horizontal_p95_m"] = float(np.percentile(eh[good], 95)) if good.any() else math.inf
    if len(outages_ns):
        # a window without reference epochs (e.g. only float RTK there) is not scored; one
        # whose reference epochs have no fused position scores inf
        st = outage_stats(t_ref[valid], eh[valid], ev[valid], list(outages_ns))["outages"]
        n_ref = [int(((t_ref >= a) & (t_ref < b)).sum()) for a, b in outages_ns]
        mx = [d.get("horizontal_max_m", math.inf) if d.get("n") else math.inf for d in st]
        res["outages"] = [{"start_ns": int(a), "length_s": (b - a) / 1e9, "n": d.get("n", 0),
                           "reference_epochs": nr, "horizontal_max_m": m}
                          for (a, b), d, m, nr in zip(outages_ns, st, mx, n_ref)]
        scored = [m for m, nr in zip(mx, n_ref) if nr]
        res["rms_of_max_m"] = float(np.sqrt(np.mean(np.square(scored)))) if scored else math.nan
    return res


def outage_windows(t_from_s: float, t_to_s: float, n: int, length_s: float):
    """``n`` windows of ``length_s`` spread evenly over ``[t_from_s, t_to_s]`` (each centred
    in its share of the span), as ``(start, length)`` pairs for ``mwcv fuse --outage``."""
    period = (t_to_s - t_from_s) / n
    if period < length_s + 5.0:
        raise ValueError(f"{n} outages of {length_s} s do not fit in "
                         f"[{t_from_s:.0f}, {t_to_s:.0f}] s with 5 s of fixes between")
    return [(t_from_s + k * period + 0.5 * (period - length_s), length_s) for k in range(n)]


def check(result: dict, kind: str) -> dict:
    """The acceptance verdicts of one run: ``kind`` 'fixes', 'outage_10s' or 'outage_30s'."""
    a = ACCEPTANCE
    v = {"rate": bool(result.get("rate_hz", 0.0) >= a["min_rate_hz"]),
         "finite": bool(result.get("all_finite"))}
    if kind == "fixes":
        v["convergence"] = bool(result.get("convergence_share", 0.0) >= a["convergence_share"])
        v["rms"] = bool(result.get("horizontal_rms_m", math.inf) <= a["horizontal_rms_m"])
    else:
        v["outages"] = bool(result.get("rms_of_max_m", math.inf) <= a[f"{kind}_rms_of_max_m"])
    return v


def score_bag(fused_bag, reference_bag, reference_rate_hz: float | None = 10.0) -> dict:
    """Score a ``mwcv fuse`` output bag against a reference bag's ``/reference/fix`` (e.g.
    the ``truth`` bag of :func:`~.drive.write_drive`); the outage windows come from the fused
    bag's ``custom_data`` (``mwcv_fuse``, what ``--outage`` dropped). ``reference_rate_hz``
    thins the reference to those epochs (None: every one)."""
    import json

    from mwcv_msgs_py.bag import custom_data

    meta = json.loads(custom_data(fused_bag).get("mwcv_fuse") or "{}")
    windows = [tuple(w) for w in meta.get("outages_ns", [])]
    t, lla = reference_from_bag(reference_bag)
    if reference_rate_hz and len(t) > 1:
        period = int(round(1e9 / reference_rate_hz))
        _, first = np.unique((t - t[0]) // period, return_index=True)
        t, lla = t[first], lla[first]
    r = score(track_from_bag(fused_bag), (t, lla), windows)
    lengths = {round((b - a) / 1e9) for a, b in windows}
    kind = "fixes" if not windows else f"outage_{lengths.pop()}s" if len(lengths) == 1 else None
    if kind in ("fixes", "outage_10s", "outage_30s"):
        r["kind"] = kind
        r["pass"] = check(r, kind)
    return r


def main(argv=None) -> int:
    """``python -m mwcv_localization.testing.score FUSED_BAG --reference BAG [--json]``."""
    import argparse
    import json
    import sys

    from mwcv_msgs_py.bag import BagError

    ap = argparse.ArgumentParser(prog="python -m mwcv_localization.testing.score",
                                 description="Issue 15's acceptance metrics of a mwcv fuse "
                                             "output against a reference track.")
    ap.add_argument("fused_bag")
    ap.add_argument("--reference", required=True,
                    help="bag with /reference/fix (e.g. OUT_DIR/truth of the drive generator)")
    ap.add_argument("--reference-rate", type=float, default=10.0, metavar="HZ",
                    help="score at this many reference epochs per second (0: all)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    try:
        r = score_bag(a.fused_bag, a.reference, a.reference_rate or None)
    except (BagError, FileNotFoundError, ValueError) as exc:
        print(f"score: error: {exc}", file=sys.stderr)
        return 2
    if a.json:
        print(json.dumps(r, indent=2, default=float))
        return 0
    print(f"{a.fused_bag}: {r['outputs']} outputs at {r['rate_hz']:.1f} Hz, finite "
          f"{r['all_finite']}; from 30 s after the first output: converged "
          f"{100 * r['convergence_share']:.1f} % (<= 0.5 m), horizontal RMS "
          f"{r['horizontal_rms_m']:.3f} m, max {r.get('horizontal_max_m', math.nan):.3f} m")
    if r.get("outages"):
        print(f"  {len(r['outages'])} outages: RMS of the per-outage maximum "
              f"{r['rms_of_max_m']:.2f} m")
    if "pass" in r:
        print(f"  acceptance ({r['kind']}): {r['pass']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
