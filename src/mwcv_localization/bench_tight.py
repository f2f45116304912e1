"""Benchmarks and figures of the raw-GNSS modes (issue 6): loosely-coupled-only (the GPS KF
fused loosely), tightly-coupled-only and the switching filter on the same seeded data.

* ``fig6_13``: thesis Fig. 6-13 - 8 satellites, 4 after 5 min, 3 after 6 min (10 min run).
* ``hard``: 8 satellites for 5 min, then 2 for a minute, then none for a minute.
* ``walk``: the real rtklibexplorer walk (``mwcv import walk-raw``): the four-satellite
  pseudorange case and with G27 withheld from 20 s on (three left), against the RTK reference.

``python -m mwcv_localization.bench_tight OUT_DIR [--quick]`` writes ``tight_*.png`` and
``tight_metrics.json`` (the docs/tight.md figures: ``OUT_DIR = docs/img``); ``mwcv bench --only
fusion.tight`` runs the same into the bench work directory.
"""
from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import numpy as np

MODES = ("loose_raw", "tight", "switching")
LABEL = {"loose_raw": "loosely coupled only (GPS KF fixes)",
         "tight": "tightly coupled only", "switching": "switching (thesis ch.6)"}
COLOR = {"loose_raw": "tab:red", "tight": "tab:blue", "switching": "tab:green"}
SCENARIOS = {
    "fig6_13": dict(times=(0.0, 300.0, 360.0), counts=(8, 4, 3), duration=600.0,
                    title="Thesis Fig. 6-13: 8 satellites, 4 after 5 min, 3 after 6 min"),
    "hard": dict(times=(0.0, 300.0, 360.0), counts=(8, 2, 0), duration=420.0,
                 title="Harder: 8 satellites, 2 after 5 min, none after 6 min"),
}
SEED = 7
WALK_EXCLUDE = "27@20"


def _phase_stats(t, e, edges):
    out = []
    for a, b in zip(edges[:-1], edges[1:]):
        m = (t >= a) & (t < b)
        if m.any():
            out.append({"from_s": a, "to_s": b, "rms_m": float(np.sqrt(np.mean(e[m] ** 2))),
                        "max_m": float(e[m].max()), "end_m": float(e[m][-1])})
    return out


def run_scenario(name: str, quick: bool = False, imu_rate_hz: float = 100.0) -> dict:
    from .testing import simulate_raw as SR
    from .core.params import FusionParams
    from .core.tight import TightFusion

    s = SCENARIOS[name]
    scale = 0.25 if quick else 1.0
    times = tuple(t * scale for t in s["times"])
    dur = s["duration"] * scale
    sc = SR.make_raw_scenario(SR.vehicle_route(), dur, seed=SEED, schedule_times_s=times,
                              schedule_counts=s["counts"], imu_rate_hz=imu_rate_hz)
    runs = {}
    edges = list(times[1:]) + [dur + 1.0]
    edges = [20.0 * scale] + edges
    res = {"scenario": name, "title": s["title"], "seed": SEED, "duration_s": dur,
           "schedule": [list(times), list(s["counts"])], "modes": {}}
    for mode in MODES:
        r = SR.run_fusion(TightFusion(FusionParams(mode=mode)), sc)
        runs[mode] = r
        f = r.fusion
        res["modes"][mode] = {
            "phases": _phase_stats(r.t_s, r.err_h_m, edges),
            "switch_log": [[(x[0] - sc.t0_ns) / 1e9, *x[1:]] for x in f.switch_log],
            "epochs": {"loose": f.raw_counters.loose_epochs, "tight": f.raw_counters.tight_epochs,
                       "none": f.raw_counters.no_update_epochs}}
    res["_plot"] = (sc, runs)
    return res


def plot_scenario(res: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sc, runs = res["_plot"]
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True,
                                  gridspec_kw={"height_ratios": [3, 1]})
    for mode in MODES:
        r = runs[mode]
        ok = r.t_s > 3.0
        ax.plot(r.t_s[ok] / 60.0, r.err_h_m[ok], color=COLOR[mode], label=LABEL[mode], lw=1.2)
    ax.set_ylabel("horizontal error [m]")
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="upper left")
    ax.set_title(res["title"] + f" (seed {res['seed']})")
    ax2.step(sc.gnss_t_s / 60.0, sc.n_tracked, where="post", color="k", label="satellites")
    r = runs["switching"]
    ax2b = ax2.twinx()
    ax2b.plot(r.t_s / 60.0, r.mode, color=COLOR["switching"], lw=1.0, label="switching mode")
    ax2b.set_yticks([1, 2, 3], ["LOOSE", "TIGHT", "DR"])
    ax2b.set_ylim(0.5, 3.5)
    ax2.set_ylabel("satellites")
    ax2.set_xlabel("time [min]")
    ax2.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_walk(work: Path) -> dict:
    """Import the walk's raw data, fuse it in the three modes with 4 and with 3 satellites."""
    from .core.params import PARAMS_DIR, load_params
    from .evaluate import evaluate
    from .importers import default_data_dir
    from .importers_rinex import import_walk_raw
    from .offline import fuse_bag

    work.mkdir(parents=True, exist_ok=True)
    bag = work / "walk_raw"
    shutil.rmtree(bag, ignore_errors=True)
    import_walk_raw(default_data_dir(), bag)
    out: dict = {"exclude": WALK_EXCLUDE, "cases": {}}
    series = {}
    for case, excl in (("4 satellites", ""), ("3 satellites (G27 withheld from 20 s)",
                                              WALK_EXCLUDE)):
        out["cases"][case] = {}
        for mode in MODES:
            o = work / f"walk_{mode}_{len(excl)}"
            shutil.rmtree(o, ignore_errors=True)
            p = load_params(PARAMS_DIR / "walk.yaml", PARAMS_DIR / "walk_raw.yaml", mode=mode,
                            raw_exclude_svids=excl)
            s = fuse_bag(bag, o, p, progress=False)
            r = evaluate(o, bag)
            out["cases"][case][mode] = {
                "horizontal_rms_m": r["overall"]["horizontal_rms_m"],
                "horizontal_max_m": r["overall"]["horizontal_max_m"],
                "switch_log": s["raw"]["switch_log"]}
            series[(case, mode)] = _walk_series(o, bag)
            shutil.rmtree(o, ignore_errors=True)
    out["_plot"] = series
    return out


def _walk_series(fused: Path, ref: Path):
    from mwcv_msgs_py.bag import read_messages

    from . import msgconv as M
    from .core import earth
    from .evaluate import interpolate

    def load(path, topic):
        t, x = [], []
        for _, _, _, m in read_messages(path, [topic]):
            t.append(M.stamp_ns(m.header))
            x.append((m.latitude, m.longitude, m.altitude))
        return np.array(t), np.radians(np.array(x)[:, :2]), np.array(x)[:, 2]

    tr, llr, hr = load(ref, "/reference/fix")
    tf, llf, hf = load(fused, "/gps/filtered")
    o = (llr[0, 0], llr[0, 1], hr[0])
    er = earth.geodetic_to_enu(llr[:, 0], llr[:, 1], hr, *o)
    ef = earth.geodetic_to_enu(llf[:, 0], llf[:, 1], hf, *o)
    ri, ok = interpolate(tr, er, tf, 1.0)
    return (tf[ok] - tr[0]) / 1e9, np.hypot(*(ef[ok, :2] - ri[ok, :2]).T)


def plot_walk(res: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = list(res["cases"])
    fig, axes = plt.subplots(len(cases), 1, figsize=(9, 6), sharex=True)
    for ax, case in zip(axes, cases):
        for mode in MODES:
            t, e = res["_plot"][(case, mode)]
            rms = res["cases"][case][mode]["horizontal_rms_m"]
            ax.plot(t, e, color=COLOR[mode], lw=1.1, label=f"{LABEL[mode]}: RMS {rms:.1f} m")
        ax.set_yscale("log")
        ax.set_ylabel("horizontal error [m]")
        ax.set_title(f"rtklibexplorer walk, pseudoranges of {case}, vs RTK")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(loc="upper left", fontsize=8)
    axes[-1].set_xlabel("time [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def figures(out_dir: Path, quick: bool = False, walk: bool = True,
            work: Path | None = None) -> dict:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    metrics = {}
    for name in SCENARIOS:
        r = run_scenario(name, quick, imu_rate_hz=50.0 if quick else 100.0)
        plot_scenario(r, out_dir / f"tight_{name}.png")
        r.pop("_plot")
        metrics[name] = r
    if walk:
        w = run_walk(Path(work) if work else out_dir / "_walk_work")
        plot_walk(w, out_dir / "tight_walk.png")
        w.pop("_plot")
        metrics["walk"] = w
        if not work:
            shutil.rmtree(out_dir / "_walk_work", ignore_errors=True)
    (out_dir / "tight_metrics.json").write_text(json.dumps(metrics, indent=1))
    return metrics


def bench(ctx) -> dict:
    """``mwcv bench`` entry: figures into the work dir; headline numbers returned."""
    out = Path(ctx.work_dir) / "tight"
    m = figures(out, quick=ctx.quick, walk=not ctx.quick, work=out / "walk_work")
    shutil.rmtree(out / "walk_work", ignore_errors=True)
    flat = {}
    for name in SCENARIOS:
        for mode in MODES:
            ph = m[name]["modes"][mode]["phases"]
            flat[f"{name}.{mode}.max_last_phase_m"] = ph[-1]["max_m"]
    if "walk" in m:
        for case, d in m["walk"]["cases"].items():
            for mode in MODES:
                flat[f"walk.{case.split()[0]}sat.{mode}.rms_m"] = d[mode]["horizontal_rms_m"]
    return flat


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    res = figures(Path(args[0] if args else "docs/img"), quick="--quick" in sys.argv,
                  walk="--no-walk" not in sys.argv)
    print(json.dumps(res, indent=1))
