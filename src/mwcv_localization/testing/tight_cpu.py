"""The fusion core's CPU per IMU message with the tight coupling's receiver clock appended (the
mission's ``mode: switching``): ``python -m mwcv_localization.testing.tight_cpu [--jit 0|1]``.

A simulated raw-GNSS drive (:func:`.simulate_raw.make_raw_scenario`, the vehicle route, 8 then
3 then 8 satellites: loose, tight and back) is fed to a :class:`~..core.tight.TightFusion` as the
node feeds it (``push_imu``/``push_raw_epoch``, then ``process_until`` after every message), twice
in one process: the first run loads (or compiles) the kernels, the second is timed
(``time.process_time``). Prints the CPU per IMU message of the second run and a digest of every
output (position, attitude, velocity, covariances: ``repr`` of the floats), so that two trees or
two kernel paths can be checked to give the same outputs (issue 18, sixth pass: the covariance
step with appended states compiled, ``ins.propagate_cov_blocks``). Absolute imports: it also runs
as a file against another tree (``PYTHONPATH=OTHER/src python .../tight_cpu.py``).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import logging
import time


def run(jit: bool, duration_s: float = 120.0, seed: int = 7) -> dict:
    from mwcv_localization.core.fusion import FusionOutput
    from mwcv_localization.core.params import FusionParams
    from mwcv_localization.core.tight import TightFusion
    from mwcv_localization.testing import simulate_raw as SR

    sc = SR.make_raw_scenario(SR.vehicle_route(), duration_s, seed=seed,
                              schedule_times_s=(0.0, 40.0, 80.0), schedule_counts=(8, 3, 8))
    events = sc.events()
    out = {}
    logging.disable(logging.WARNING)
    try:
        for rnd in ("load", "timed"):
            fu = TightFusion(FusionParams(mode="switching"), jit=jit)
            h = hashlib.sha256()
            n_imu = n_out = 0
            t0 = time.process_time()
            for stamp, kind, k in events:
                if kind == 0:
                    fu.push_imu(stamp, sc.omega_radps[k], sc.accel_mps2[k])
                    n_imu += 1
                else:
                    fu.push_raw_epoch(sc.epochs[k])
                for it in fu.process_until(stamp):
                    if isinstance(it, FusionOutput):
                        n_out += 1
                        h.update(repr([getattr(v, "tolist", lambda v=v: v)()
                                       for v in vars(it).values()]).encode())
            for it in fu.flush():
                pass
            cpu = time.process_time() - t0
            out[rnd] = {"cpu_s": cpu, "us_per_imu": 1e6 * cpu / n_imu, "imu": n_imu,
                        "outputs": n_out, "digest": h.hexdigest()[:16],
                        "blocks": [type(b).__name__ for b in fu.filter.blocks]}
    finally:
        logging.disable(logging.NOTSET)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--jit", type=int, choices=(0, 1), default=1)
    ap.add_argument("--duration", type=float, default=120.0)
    a = ap.parse_args(argv)
    print(json.dumps(run(bool(a.jit), a.duration)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
