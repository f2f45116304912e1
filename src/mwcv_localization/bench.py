"""Benchmarks of the GPS/INS fusion for ``mwcv bench`` (``BENCHES = {name: fn(ctx) -> dict}``).

* ``fusion.core_step``: cost of one IMU sample through :class:`LooseFusion` (push +
  process_until, with GNSS updates at their real share), on the comma2k19 bag's data decoded
  in advance; reported per sample, as a multiple of real time at the bag's 104 Hz, and against
  the harness's calibration unit.
* ``fusion.offline_comma``: ``mwcv fuse`` of the shipped comma2k19 bag with fixes at 1 Hz
  (bag I/O included): real-time factor (wall and CPU) and the horizontal RMS error.
* ``fusion.outage_constraints``: 10 s and 30 s GNSS outages on that bag with and without the
  ground-vehicle constraints (NHC, ZUPT) and the wheel odometer: the outage table of the
  package README.
"""
from __future__ import annotations

import shutil
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
COMMA_BAG = REPO / "bags" / "comma2k19_seg40"


def _core_step(ctx) -> dict:
    from mwcv_msgs_py.bag import read_messages

    from . import msgconv as M
    from .core.fusion import LooseFusion
    from .core.params import PARAMS_DIR, load_params

    msgs = [(topic, t, m) for topic, _, t, m in read_messages(COMMA_BAG)
            if topic in ("/imu/data", "/gps/fix", "/gps/vel")]
    if ctx.quick:
        msgs = msgs[: len(msgs) // 6]
    params = load_params(PARAMS_DIR / "comma.yaml")
    n_imu = sum(1 for m in msgs if m[0] == "/imu/data")
    span_s = (msgs[-1][1] - msgs[0][1]) / 1e9
    times, cpus = [], []
    for _ in range(2 if ctx.quick else 3):
        fu = LooseFusion(params)
        t0, c0 = time.perf_counter(), time.process_time()
        for topic, t, m in msgs:
            M.feed(fu, topic, m)
            fu.process_until(t)
        times.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    best = min(times)
    per = best / n_imu
    return {"imu_samples": n_imu, "seconds_per_imu_sample": per,
            "cpu_seconds_per_imu_sample": min(cpus) / n_imu,
            "realtime_factor": span_s / best, "realtime_factor_cpu": span_s / min(cpus),
            "calibration_ratio": ctx.ratio(per)}


def _offline_comma(ctx) -> dict:
    from .core.params import PARAMS_DIR, load_params
    from .evaluate import evaluate
    from .offline import fuse_bag

    out = Path(ctx.work_dir) / "fusion_offline_comma"
    shutil.rmtree(out, ignore_errors=True)
    out.parent.mkdir(parents=True, exist_ok=True)
    s = fuse_bag(COMMA_BAG, out, load_params(PARAMS_DIR / "comma.yaml"), gps_rate_hz=1.0,
                 progress=False)
    r = evaluate(out, COMMA_BAG)
    shutil.rmtree(out, ignore_errors=True)
    return {"data_s": s["duration_s"], "wall_s": s["wall_s"], "cpu_s": s["cpu_s"],
            "realtime_factor": s["realtime_factor"],
            "realtime_factor_cpu": s["realtime_factor_cpu"],
            "horizontal_rms_m": r["overall"]["horizontal_rms_m"]}


def _tight(ctx) -> dict:
    from .bench_tight import bench

    return bench(ctx)


BENCHES = {"fusion.core_step": _core_step, "fusion.offline_comma": _offline_comma,
           "fusion.tight": _tight}  # issue 6: loose/tight/switching on raw GNSS (bench_tight.py)


def _outage_constraints(ctx) -> dict:
    """``fusion.outage_constraints``: 10 s and 30 s GNSS outages on the comma2k19 drive (fixes
    at 1 Hz otherwise) with and without the ground-vehicle constraints: RMS over the start
    times of the per-outage maximum horizontal error (the table of the package README,
    :func:`~mwcv_localization.evaluate.outage_study`). ``--quick``: 3 + 2 outages, three
    filters (none, NHC + ZUPT, NHC + ZUPT + odometer).
    """
    from .evaluate import COMMA_OUTAGES_S, NO_ODOMETER, SHIPPED, outage_configs, outage_study

    cfgs = outage_configs()
    outages = COMMA_OUTAGES_S
    if ctx.quick:
        keep = ("loose, no constraints", NO_ODOMETER, SHIPPED)
        cfgs = {k: cfgs[k] for k in keep}
        outages = {10.0: (15.0, 30.0, 45.0), 30.0: (10.0, 25.0)}
    t0 = time.perf_counter()
    res = outage_study(COMMA_BAG, cfgs, outages)
    out: dict = {"wall_s": time.perf_counter() - t0}
    for name, c in res["configs"].items():
        out[name] = {"with_fixes_horizontal_rms_m": c["with_fixes"]["horizontal_rms_m"],
                     **{f"rms_of_max_{float(k):g}s_m": v for k, v in c["rms_of_max_m"].items()},
                     **{f"ratio_{float(k):g}s": v for k, v in c["ratio_to_first"].items()},
                     "nhc_updates": c["counters"]["nhc"], "zupt_updates": c["counters"]["zupt"],
                     "odometer_updates": c["counters"]["odom"],
                     "odometer_rejected": c["counters"]["odom_rejected"],
                     "odometer_scale": c.get("odom_scale")}
    return out


BENCHES["fusion.outage_constraints"] = _outage_constraints


def _sim_drive(ctx) -> dict:
    """``fusion.sim_drive``: issue 15's simulated 10-minute urban drive through ``mwcv fuse``
    with the defaults (testing/bench.py): offline speed and the acceptance metrics."""
    from .testing.bench import sim_drive_bench

    return sim_drive_bench(ctx)


BENCHES["fusion.sim_drive"] = _sim_drive
