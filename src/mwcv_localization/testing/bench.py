"""``fusion.sim_drive`` of ``mwcv bench``: the simulated 10-minute urban drive of issue 15.

The drive (:mod:`.drive`, seed :data:`SEED`, default :class:`~.drive.DriveConfig`) is written
once as a bag under the bench work directory (kept: it is deterministic) and fused with
``mwcv fuse``'s :func:`~..offline.fuse_bag` and the **default parameters**, bag I/O included:
the offline speed (x real time, wall and CPU) and the acceptance metrics of :mod:`.score` for
the 1 Hz fixes and, through ``fuse_bag``'s outages, eleven 10 s and five 30 s GNSS outages
(:func:`~.matrix.case_outages`). ``--quick``: a 150 s drive, fixes only.
"""
from __future__ import annotations

import logging
import shutil
from pathlib import Path

SEED = 20260  # fixed for comparable reports; the matrix command draws fresh seeds


def sim_drive_bench(ctx) -> dict:
    from ..offline import fuse_bag
    from . import score as S
    from .drive import DriveConfig, make_drive, write_drive
    from .matrix import case_outages

    duration = 150.0 if ctx.quick else 600.0
    cfg = DriveConfig(seed=SEED, duration_s=duration)
    base = Path(ctx.work_dir) / f"sim_drive_{SEED}_{duration:g}s"
    drive = make_drive(cfg)
    if not (base / "drive" / "metadata.yaml").is_file():
        shutil.rmtree(base, ignore_errors=True)
        write_drive(drive, base)
    ref = S.reference_from_bag(base / "truth")
    t_ref, lla = ref
    step = max(1, int(round(cfg.imu_rate_hz / 10.0)))  # score at 10 Hz reference epochs
    ref = (t_ref[::step], lla[::step])
    runs = {"fixes": []}
    if not ctx.quick:
        runs["outage_10s"] = case_outages(drive, 10.0, 11)
        runs["outage_30s"] = case_outages(drive, 30.0, 5)
    out: dict = {"data_s": duration, "seed": SEED}
    logging.disable(logging.WARNING)
    try:
        for name, outages in runs.items():
            fused = base / f"fused_{name}"
            shutil.rmtree(fused, ignore_errors=True)
            s = fuse_bag(base / "drive", fused, outages=outages, progress=False)
            r = S.score(S.track_from_bag(fused), ref, s["outages_ns"])
            shutil.rmtree(fused, ignore_errors=True)
            keys = ("convergence_share", "horizontal_rms_m", "horizontal_max_m") \
                if name == "fixes" else ("rms_of_max_m",)
            out[name] = {"realtime_factor": s["realtime_factor"],
                         "realtime_factor_cpu": s["realtime_factor_cpu"],
                         "rate_hz": r["rate_hz"], "all_finite": r["all_finite"],
                         "fix_accepted": s["counters"].get("fix_accepted"),
                         "fix_rejected": s["counters"].get("fix_rejected"),
                         **{k: r.get(k) for k in keys},
                         "pass": all(S.check(r, name).values())}
    finally:
        logging.disable(logging.NOTSET)
    out["realtime_factor"] = out["fixes"]["realtime_factor"]
    return out
