"""Figures of the fusion on the shipped car recording for docs/fusion.md (docs/img/fusion_*.png).

    .venv/bin/python tools/fusion_figures.py [OUT_DIR]

Runs the offline fusion (the same core as the node) with 1 Hz fixes, without an outage and
with a 10 s and a 30 s outage starting 25 s into the recording, and plots the fused track
against the reference and the horizontal error over time.
"""
from __future__ import annotations

import math
import sys
import tempfile
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from mwcv_localization.core.params import load_params  # noqa: E402
from mwcv_localization.offline import fuse_bag  # noqa: E402
from mwcv_msgs_py.bag import read_messages  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
BAG = ROOT / "bags" / "comma2k19_seg40"
PARAMS = ROOT / "src" / "mwcv_localization" / "params" / "comma.yaml"
R_E = 6_378_137.0


def _fixes(bag: Path, topic: str) -> np.ndarray:
    rows = [(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m.latitude, m.longitude)
            for *_x, m in read_messages(bag, [topic]) if m.status.status >= 0]
    return np.array(rows)


def _enu(a: np.ndarray, lat0: float, lon0: float) -> np.ndarray:
    return np.column_stack([np.radians(a[:, 2] - lon0) * R_E * math.cos(math.radians(lat0)),
                            np.radians(a[:, 1] - lat0) * R_E])


def main(out_dir: str = "docs/img") -> int:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ref = _fixes(BAG, "/reference/fix")
    lat0, lon0 = ref[0, 1], ref[0, 2]
    ref_xy = _enu(ref, lat0, lon0)
    runs = {"1 Hz fixes": [], "10 s outage": [(25.0, 10.0)], "30 s outage": [(25.0, 30.0)]}
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(13, 5), constrained_layout=True)
    a1.plot(ref_xy[:, 0], ref_xy[:, 1], "k", lw=2, label="reference")
    t0 = ref[0, 0]
    with tempfile.TemporaryDirectory() as tmp:
        for i, (label, outages) in enumerate(runs.items()):
            fused = Path(tmp) / f"f{i}"
            fuse_bag(BAG, fused, load_params(PARAMS), outages=outages, gps_rate_hz=1.0, progress=False)
            f = _fixes(fused, "/gps/filtered")
            xy = _enu(f, lat0, lon0)
            rx = np.interp(f[:, 0], ref[:, 0], ref_xy[:, 0])
            ry = np.interp(f[:, 0], ref[:, 0], ref_xy[:, 1])
            e = np.hypot(xy[:, 0] - rx, xy[:, 1] - ry)
            a1.plot(xy[:, 0], xy[:, 1], lw=1, label=label)
            a2.plot(f[:, 0] - t0, e, lw=1, label=f"{label} (RMS {np.sqrt(np.mean(e ** 2)):.2f} m, max {e.max():.1f} m)")
            for s, ln in outages:
                a2.axvspan(s, s + ln, color=f"C{i}", alpha=0.08)
    a1.set(xlabel="east [m]", ylabel="north [m]", title="comma2k19 segment: fused track vs reference (axes not to scale)")
    a1.legend()
    a2.set(xlabel="time [s]", ylabel="horizontal error [m]", yscale="log", title="horizontal error (outages shaded)")
    a2.legend(fontsize=8)
    fig.savefig(out / "fusion_comma.png", dpi=90)
    print(f"wrote {out / 'fusion_comma.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:]))
