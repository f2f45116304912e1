"""The acceptance matrix of issue 15: ``python -m mwcv_localization.testing.matrix``.

Each case is a fresh simulated drive (:mod:`.drive`, seed ``base_seed * 100 + case index``;
the default base seed is random and printed, so a run is reproducible with ``--seed``) fused
three times with the **default parameters** (or ``--params``), exactly as ``mwcv fuse`` feeds
a bag (:func:`~..offline.run_fusion`, in memory, no bag I/O), and scored by :mod:`.score`:

1. every 1 Hz fix: convergence share and horizontal RMS;
2. eleven 10 s outages and 3. five 30 s outages (``mwcv fuse --outage`` windows,
   :class:`~..offline.GnssThinning`), spread evenly from 40 s after the car first moves (30 s
   of convergence + 10 s) to 5 s before the end; fewer when a short drive has no room
   (:func:`n_outages`): RMS over the outages of the per-outage maximum horizontal error.

Cases (:data:`CASES`):

* ``standing``: the default drive (40 s standstill, engine running, then the urban drive).
* ``moving``: the recording starts while driving (the first time after 60 s the car is at
  3 m/s or more), as the issue's bag "cut to start 60 s in".
* ``heading30``: the moving start with a 30 deg initial heading error. **How:** the core is
  started through its ``initialize(stamp_ns, nav, P0)`` at the first IMU sample with the true
  position, velocity, roll and pitch, zero biases and the yaw 30 deg off (+30 deg), and an
  honest covariance (:func:`heading_error_init`: yaw sigma 30 deg, position 0.1 m, velocity
  0.1 m/s, roll/pitch 2 deg, biases at the defaults' turn-on sigmas). This skips the
  self-initialisation; a core whose own alignment can be told a heading would use that.
* ``gyro_z_bias``: the standing start with the z gyro turn-on bias exactly +0.003 rad/s.
* ``spikes``: the standing start with 5 rad/s gyro spikes (random axis and sign) on 5 % of
  the IMU samples.
* ``reverse``: the standing start, then backing out of a parking space (reversing with a
  turn) before driving forward: the first GNSS course is 180 deg off the body heading.
* ``reverse_mid``: the standing start with the reverse manoeuvre forced at the first moment
  after 70 s (stop, back into a space with a turn, stop, pull away): a converged filter
  reversing and driving off again (on a fresh 10-minute drive the core of issue 15's first
  version lost up to 15 m pulling away after such a manoeuvre).
"""
from __future__ import annotations

import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from . import score as S
from .drive import Drive, DriveConfig, drive_rngs, make_drive, plan_route, route_trajectory

#: name -> (DriveConfig changes, run options)
CASES: dict = {
    "standing": ({}, {}),
    "moving": ({"moving": True}, {}),
    "heading30": ({"moving": True}, {"heading_error_deg": 30.0}),
    "gyro_z_bias": ({"imu": {"gyro_z_turn_on_radps": 0.003}}, {}),
    "spikes": ({"spike_rate": 0.05, "gyro_spike_radps": 5.0}, {}),
    "reverse": ({"reverse_first": True}, {}),
    "reverse_mid": ({"reverse_after_s": 70.0}, {}),
}
RUNS = ("fixes", "outage_10s", "outage_30s")
from mwcv_msgs_py.units import NS_PER_S as _NS


def moving_start_s(cfg: DriveConfig, after_s: float = 60.0, min_speed_mps: float = 3.0
                   ) -> float:
    """First time at or after ``after_s`` the drive of ``cfg`` is at ``min_speed_mps`` or more
    (the route depends on the seed only, not on ``start_s``)."""
    route = plan_route(cfg, drive_rngs(cfg.seed)[0])
    traj = route_trajectory(cfg, route)
    t = np.arange(after_s, cfg.duration_s - 10.0, 0.1)
    v = traj.vel(t)
    k = np.flatnonzero(np.hypot(v[:, 0], v[:, 1]) >= min_speed_mps)
    if not len(k):
        raise ValueError(f"the drive (seed {cfg.seed}) never reaches {min_speed_mps} m/s after "
                         f"{after_s} s")
    return float(np.round(t[k[0]] * cfg.imu_rate_hz) / cfg.imu_rate_hz)


def case_config(name: str, seed: int, duration_s: float = 600.0, **extra) -> DriveConfig:
    """The :class:`DriveConfig` of a matrix case."""
    changes = dict(CASES[name][0])
    moving = changes.pop("moving", False)
    cfg = DriveConfig(seed=seed, duration_s=duration_s).with_(**changes, **extra)
    if moving:
        cfg = cfg.with_(start_s=moving_start_s(cfg))
    return cfg


def heading_error_init(drive: Drive, error_deg: float, params):
    """``(stamp_ns, NavState, P0)`` for ``initialize()``: the truth at the first IMU sample with
    the yaw ``error_deg`` off, zero biases, and the honest covariance of the module docstring."""
    from ..core.ins import ATT, BA, BG, POS, VEL, NavState
    from ..core.rotation import rpy_to_dcm

    r, p, y = drive.truth_rpy_rad[0]
    nav = NavState(math.radians(drive.truth_lat_deg[0]), math.radians(drive.truth_lon_deg[0]),
                   float(drive.truth_h_m[0]), drive.truth_v_enu_mps[0].copy(),
                   rpy_to_dcm(r, p, y + math.radians(error_deg)))
    P0 = np.zeros((15, 15))
    P0[POS, POS] = np.eye(3) * 0.1**2
    P0[VEL, VEL] = np.eye(3) * 0.1**2
    P0[ATT, ATT] = np.diag([math.radians(2.0) ** 2, math.radians(2.0) ** 2,
                            math.radians(max(abs(error_deg), 1.0)) ** 2])
    P0[BA, BA] = np.eye(3) * params.accel_bias_init_std**2
    P0[BG, BG] = np.eye(3) * params.gyro_bias_init_std**2
    return int(drive.stamp_ns(drive.t_s[0])), nav, P0


def n_outages(span_s: float, length_s: float, n_max: int) -> int:
    """At most ``n_max`` outages of ``length_s`` with at least 15 s of fixes between them."""
    return max(0, min(n_max, int(span_s // (length_s + 15.0))))


def case_outages(drive: Drive, length_s: float, n_max: int):
    """The outage windows ``[(start_s, len_s)]`` (from the bag start) of a run (module doc)."""
    t_bag0 = float(drive.t_s[0])
    t_from = max(drive.motion_start_s(), t_bag0) - t_bag0 + 40.0
    t_to = float(drive.t_s[-1]) - t_bag0 - 5.0
    n = n_outages(t_to - t_from, length_s, n_max)
    return S.outage_windows(t_from, t_to, n, length_s) if n else []


def run_drive(drive: Drive, params=None, outages=None, init=None, messages=None) -> dict:
    """Fuse a drive once as ``mwcv fuse`` would (outages from the bag start) and score it."""
    from ..core.params import FusionParams
    from ..offline import GnssThinning, make_fusion, run_fusion

    params = params if params is not None else FusionParams()
    msgs = messages if messages is not None else drive.messages()
    thin = GnssThinning(msgs[0][1], outages or [])
    fu = make_fusion(params)
    if init is not None:
        fu.initialize(*init)
    wall0 = time.perf_counter()
    outs = list(run_fusion(msgs, fu, thin))
    return _score_run(drive, msgs, fu, outs, thin, outages, time.perf_counter() - wall0)


def _score_run(drive: Drive, msgs, fu, outs, thin, outages, wall: float) -> dict:
    t0 = msgs[0][1]
    track = S.track_from_outputs(outs)
    res = S.score(track, drive.reference(10.0), thin.windows_ns)
    span = (msgs[-1][1] - t0) / 1e9
    c = fu.counters
    res.update(outages_s=[list(w) for w in (outages or [])], wall_s=wall,
               realtime_factor=span / wall if wall > 0 else math.inf,
               final_mode=fu.mode.name,
               counters={k: getattr(c, k) for k in ("fix_accepted", "fix_rejected", "reanchor",
                                                      "imu_invalid") if hasattr(c, k)})
    return res


def fork_point(messages, outage_sets) -> int:
    """Index of the first input message that any of ``outage_sets`` (lists of outage windows,
    as :func:`run_drive` takes them) would drop: before it every run of those sets feeds the
    fusion exactly the same messages in the same order (no decimation here), so their states
    are identical up to it (:class:`SharedPrefix`)."""
    from ..offline import GnssThinning

    t0 = messages[0][1]
    thins = [GnssThinning(t0, o or []) for o in outage_sets]
    for i, (topic, _, msg) in enumerate(messages):
        if not all(th.keep(topic, msg) for th in thins):
            return i
    return len(messages)


class SharedPrefix:
    """The fusion of a drive fed up to the :func:`fork_point` of several outage sets, once;
    :meth:`run` continues a deep copy of it with one set's thinning, and gives what
    :func:`run_drive` of that set gives (the same inputs in the same order through the same
    code; the matrix tests fork their fixes and outage runs of a case from one prefix instead of
    fusing the common first half three times, issue 18; ``tests/unit/localization/
    test_fusion_drives.py::test_forked_runs_equal_the_straight_runs`` checks the equality)."""

    def __init__(self, drive: Drive, params, outage_sets, init=None, messages=None) -> None:
        from ..core.params import FusionParams
        from ..offline import make_fusion

        self.drive, self.params = drive, params if params is not None else FusionParams()
        self.msgs = messages if messages is not None else drive.messages()
        self.cut = fork_point(self.msgs, outage_sets)
        fu = make_fusion(self.params)
        if init is not None:
            fu.initialize(*init)
        wall0 = time.perf_counter()
        outs = list(_feed(self.msgs[:self.cut], fu))  # the fusion mid-stream, not flushed
        self.wall = time.perf_counter() - wall0
        self.fu, self.outs = fu, outs

    def run(self, outages=None) -> dict:
        import copy

        from ..offline import GnssThinning, run_fusion

        thin = GnssThinning(self.msgs[0][1], outages or [])
        fu = copy.deepcopy(self.fu)
        wall0 = time.perf_counter()
        outs = self.outs + list(run_fusion(self.msgs[self.cut:], fu, thin))
        wall = self.wall + time.perf_counter() - wall0
        return _score_run(self.drive, self.msgs, fu, outs, thin, outages, wall)


def _feed(messages, fu):
    """:func:`~..offline.run_fusion` without its thinning and final ``flush()``."""
    from .. import msgconv as M

    for topic, t_rx, msg in messages:
        M.feed(fu, topic, msg)
        yield from fu.process_until(t_rx)


def run_case(name: str, seed: int, duration_s: float = 600.0, params=None,
             runs=RUNS, n10: int = 11, n30: int = 5) -> dict:
    """Every run of one case on the drive of ``seed`` (module docstring)."""
    from ..core.params import FusionParams

    params = params if params is not None else FusionParams()
    cfg = case_config(name, seed, duration_s)
    drive = make_drive(cfg)
    msgs = drive.messages()
    opts = CASES[name][1]
    out = {"case": name, "seed": seed, "duration_s": duration_s, "start_s": cfg.start_s,
           "runs": {}}
    for run in runs:
        init = heading_error_init(drive, opts["heading_error_deg"], params) \
            if "heading_error_deg" in opts else None
        outages = None
        if run == "outage_10s":
            outages = case_outages(drive, 10.0, n10)
        elif run == "outage_30s":
            outages = case_outages(drive, 30.0, n30)
        if run != "fixes" and not outages:
            continue
        r = run_drive(drive, params, outages, init, msgs)
        r["pass"] = S.check(r, run)
        out["runs"][run] = r
    return out


def run_matrix(base_seed: int, duration_s: float = 600.0, cases=None, params=None,
               runs=RUNS, n10: int = 11, n30: int = 5, progress=None) -> dict:
    names = list(cases or CASES)
    res = {"base_seed": base_seed, "duration_s": duration_s, "acceptance": S.ACCEPTANCE,
           "cases": {}}
    for i, name in enumerate(CASES):
        if name not in names:
            continue
        res["cases"][name] = run_case(name, base_seed * 100 + i, duration_s, params, runs,
                                      n10, n30)
        if progress:
            progress(name, res["cases"][name])
    return res


def _f(x, fmt):
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, fmt)


def table(res: dict) -> str:
    """Markdown table of :func:`run_matrix` (pass/fail against :data:`~.score.ACCEPTANCE`)."""
    a = S.ACCEPTANCE
    head = ["case", "seed", f"converged (>= {a['convergence_share']:.0%})",
            f"RMS 1 Hz fixes [m] (<= {a['horizontal_rms_m']:g})",
            f"10 s outages: RMS of max [m] (<= {a['outage_10s_rms_of_max_m']:g})",
            f"30 s outages: RMS of max [m] (<= {a['outage_30s_rms_of_max_m']:g})",
            "rate [Hz]", "finite", "fixes accepted / rejected", "x real time", "pass"]
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, c in res["cases"].items():
        r = c["runs"]
        fx = r.get("fixes", {})
        o10, o30 = r.get("outage_10s", {}), r.get("outage_30s", {})
        ok = all(all(v["pass"].values()) for v in r.values())
        cn = fx.get("counters", {})
        rows.append("| " + " | ".join([
            name, str(c["seed"]), _f(100 * fx.get("convergence_share", math.nan), ".1f") + " %",
            _f(fx.get("horizontal_rms_m"), ".3f"),
            f"{_f(o10.get('rms_of_max_m'), '.2f')} (x{len(o10.get('outages', []))})",
            f"{_f(o30.get('rms_of_max_m'), '.2f')} (x{len(o30.get('outages', []))})",
            _f(min((v.get("rate_hz", 0.0) for v in r.values()), default=math.nan), ".1f"),
            str(all(v.get("all_finite", False) for v in r.values())),
            f"{cn.get('fix_accepted', '-')} / {cn.get('fix_rejected', '-')}",
            _f(fx.get("realtime_factor"), ".1f"), "yes" if ok else "NO"]) + " |")
    return "\n".join(rows) + "\n"


def main(argv=None) -> int:
    """``python -m mwcv_localization.testing.matrix [--seed N] [--duration S] [--case C ...]
    [--params YAML ...] [--json FILE]``: run the matrix, print the table (and the JSON)."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m mwcv_localization.testing.matrix",
                                 description="Issue 15's acceptance matrix on fresh simulated "
                                             "drives, default parameters.")
    ap.add_argument("--seed", type=int, default=None,
                    help="base seed (default: random, printed)")
    ap.add_argument("--duration", type=float, default=600.0, metavar="S",
                    help="drive length including the 40 s standstill [s]")
    ap.add_argument("--case", action="append", choices=list(CASES), default=None)
    ap.add_argument("--runs", default=",".join(RUNS),
                    help=f"comma-separated subset of {','.join(RUNS)}")
    ap.add_argument("--params", action="append", default=None, metavar="YAML",
                    help="parameter files over the defaults (default: none, defaults only)")
    ap.add_argument("--json", default=None, metavar="FILE", help="write the results here "
                                                                 "('-': stdout)")
    a = ap.parse_args(argv)
    from ..core.params import load_params

    seed = a.seed if a.seed is not None else int.from_bytes(os.urandom(2), "little")
    params = load_params(*(a.params or ()))
    runs = tuple(x for x in a.runs.split(",") if x)
    print(f"matrix: base seed {seed}, {a.duration:g} s drives, "
          f"params {a.params or 'defaults'}", file=sys.stderr)
    res = run_matrix(seed, a.duration, a.case, params, runs,
                     progress=lambda n, c: print(f"  {n} done: " + json.dumps(
                         {k: {m: v.get(m) for m in ("convergence_share", "horizontal_rms_m",
                                                    "rms_of_max_m", "realtime_factor")}
                          for k, v in c["runs"].items()}, default=float), file=sys.stderr,
                         flush=True))
    print(table(res), end="")
    if a.json:
        txt = json.dumps(res, indent=2, default=float)
        if a.json == "-":
            print(txt)
        else:
            Path(a.json).write_text(txt)
    return 0


if __name__ == "__main__":
    sys.exit(main())
