"""Offline fusion of a bag, without DDS: ``mwcv fuse IN_BAG --out OUT_BAG``.

The same :class:`~.core.fusion.LooseFusion` the ROS node runs, fed message by message in
the bag's receive-time order, with ``process_until(receive_time)`` after each message, exactly
as a node timer would see them. Deterministic: no wall clock enters the results.

Writes ``/odometry/filtered`` (nav_msgs/Odometry, map = ENU at the datum, child base_link),
``/gps/filtered`` (NavSatFix of base_link) at ``output_rate_hz`` and ``/localization/status``
at ``status_rate_hz``. Inputs: ``/imu/data``, ``/gps/fix``, ``/gps/vel``, ``/compass/heading``
and the wheel odometer ``/vehicle/speed`` (raw modes: ``/gnss/raw`` instead of the fixes). GNSS outages (``--outage START:LEN``, seconds from the bag start) drop
``/gps/fix`` and ``/gps/vel`` inside the windows; ``--gps-rate HZ`` keeps the first fix (and
velocity) of every 1/HZ interval. The windows, the decimation, the parameters, the counters
and the timing go into the output bag's ``custom_data`` key ``mwcv_fuse`` (JSON), which
``mwcv eval-fusion`` reads.
"""
from __future__ import annotations

import json
import sys
import time

from tqdm import tqdm
from dataclasses import asdict
from pathlib import Path

from mwcv_msgs_py import codec
from mwcv_msgs_py import contract as C
from mwcv_msgs_py.bag import BagWriter, bag_info, read_messages
from mwcv_msgs_py.units import NS_PER_S as _NS

from . import msgconv as M
from .core.factory import INPUT_TOPICS, RAW_INPUT_TOPICS, input_topics, make_fusion  # noqa: F401 (the tools' API)
from .core.fusion import FusionOutput, FusionStatus, LooseFusion
from .core.jit import wanted as jit_wanted
from .core.params import FusionParams

#: ``mwcv fuse`` runs the compiled kernels (core/jit.py) only for inputs of at least this many IMU
#: samples (``MWCV_FUSION_JIT=0``/``1`` overrides). Decision (2026-12-18, fourth pass, quiet
#: machine): loading numba and the cached kernels costs ~0.45-0.55 s of CPU per command, and the
#: compiled kernels then saved ~15 us per IMU sample against the same kernels run as Python, so
#: they paid from ~30,000 samples; the 60 s comma2k19 segment took 2.22 s of CPU with them off
#: and 2.75 s on. Fifth pass (the output, the NHC rows, the standstill tests and the covariance
#: step compiled too): ~30-40 us saved per sample, so 15,000 (2.5 min at 100 Hz): the 150 s
#: bench drive (15,001 samples) took 1.74 / 2.37 s of CPU as Python and 1.65 / 2.08 s compiled
#: (two rounds, load 7-9).
JIT_MIN_IMU_SAMPLES = 15_000


def parse_outage(text: str) -> tuple[float, float]:
    """``"START:LEN"`` [s, s] -> (start, length); ValueError with the expected form."""
    try:
        a, b = text.split(":")
        start, length = float(a), float(b)
    except ValueError:
        raise ValueError(f"outage must be START:LEN in seconds from the bag start, got {text!r}") \
            from None
    if not (start >= 0.0 and length > 0.0):
        raise ValueError(f"outage START must be >= 0 and LEN > 0 s, got {text!r}")
    return start, length


class GnssThinning:
    """The GNSS outages and decimation of ``mwcv fuse``: which /gps/fix, /gps/vel to keep.

    Outage windows ``[start, start + len)`` s from ``t0_ns`` (by header stamp) drop both
    topics; ``gps_rate_hz`` keeps the first message of each topic in every 1/HZ interval.
    Counts what it dropped in :attr:`dropped`.
    """

    def __init__(self, t0_ns: int, outages: list[tuple[float, float]] | None = None,
                 gps_rate_hz: float | None = None) -> None:
        if gps_rate_hz is not None and not gps_rate_hz > 0.0:
            raise ValueError(f"--gps-rate must be > 0 Hz, got {gps_rate_hz}")
        self.t0_ns = int(t0_ns)
        self.windows_ns = [(self.t0_ns + int(s * _NS), self.t0_ns + int((s + ln) * _NS))
                           for s, ln in (outages or [])]
        self.period_ns = int(round(_NS / gps_rate_hz)) if gps_rate_hz else None
        self._last_bucket: dict[str, int] = {}
        self.dropped = {"outage": 0, "decimated": 0}

    def keep(self, topic: str, msg) -> bool:
        if topic not in (C.GPS_FIX.name, C.GPS_VEL.name):
            return True
        return self.keep_stamp(topic, codec.stamp_ns(msg.header))

    def keep_stamp(self, topic: str, ts: int) -> bool:
        """:meth:`keep` of a /gps/fix or /gps/vel message stamped ``ts`` [ns]."""
        if any(a <= ts < b for a, b in self.windows_ns):
            self.dropped["outage"] += 1
            return False
        if self.period_ns:
            bucket = (ts - self.t0_ns) // self.period_ns
            if self._last_bucket.get(topic) == bucket:
                self.dropped["decimated"] += 1
                return False
            self._last_bucket[topic] = bucket
        return True


def run_fusion(messages, fusion: LooseFusion, thinning: GnssThinning | None = None):
    """Feed ``(topic, t_rx_ns, msg)`` in receive order into ``fusion`` exactly as ``mwcv fuse``
    does (``process_until(t_rx)`` after each message, ``flush()`` at the end); yields every
    :class:`FusionOutput` / :class:`FusionStatus` that comes out, in time order."""
    for topic, t_rx, msg in messages:
        if thinning is not None and not thinning.keep(topic, msg):
            continue
        M.feed(fusion, topic, msg)
        yield from fusion.process_until(t_rx)
    yield from fusion.flush()


def run_fusion_cdr(messages, fusion: LooseFusion, thinning: GnssThinning | None = None):
    """:func:`run_fusion` of ``(topic, msgtype, t_rx_ns, cdr_bytes)`` (``read_messages(...,
    decode=False)``): the messages are read from their bytes (:func:`.msgconv.feed_cdr`), the
    same inputs, the same outputs, without rosbags' message objects (issue 18)."""
    gnss = (C.GPS_FIX.name, C.GPS_VEL.name)
    for topic, msgtype, t_rx, raw in messages:
        if thinning is not None and topic in gnss and \
                not thinning.keep_stamp(topic, codec.stamp_from_cdr(raw)):
            continue
        M.feed_cdr(fusion, topic, msgtype, raw)
        yield from fusion.process_until(t_rx)
    yield from fusion.flush()


def run_fusion_runs(messages, fusion: LooseFusion, thinning: GnssThinning | None = None):
    """:func:`run_fusion_cdr` with the IMU samples fed in runs (``mwcv fuse`` with the compiled
    kernels, issue 18 sixth pass): ``process_until`` after an IMU message is left to the next
    message's call while :meth:`~.core.fusion.FusionCore.can_defer` says the skipped call could
    change nothing the next push sees, so the queue hands the core up to a second of IMU at once
    and :attr:`~.core.fusion.FusionCore.batch` takes its plain samples in one kernel call per
    run. The same pushes in the same order against the same queue state, the same popped
    sequence: the same outputs (tests/unit/localization/test_fusion_batch.py)."""
    gnss = (C.GPS_FIX.name, C.GPS_VEL.name)
    imu, imu_type = C.IMU.name, C.IMU.type
    pending = None  # the t_rx of a process_until left to a later call
    for topic, msgtype, t_rx, raw in messages:
        if topic == imu and msgtype == imu_type and raw[1] == 1:
            t, w, f, gyro_cov, accel_cov = codec.imu_from_cdr(raw)
            if pending is not None and not (t_rx >= pending and fusion.can_defer(pending, t)):
                yield from fusion.process_until(pending)
                pending = None
            fusion.push_imu(t, w, f, gyro_cov, accel_cov)
            if fusion.can_defer(t_rx):
                pending = t_rx
            else:
                pending = None
                yield from fusion.process_until(t_rx)
            continue
        if pending is not None:
            yield from fusion.process_until(pending)
            pending = None
        if thinning is not None and topic in gnss and \
                not thinning.keep_stamp(topic, codec.stamp_from_cdr(raw)):
            continue
        M.feed_cdr(fusion, topic, msgtype, raw)
        yield from fusion.process_until(t_rx)
    if pending is not None:
        yield from fusion.process_until(pending)
    yield from fusion.flush()


def load_inputs(in_bag: str | Path) -> tuple[int, list]:
    """Bag start [ns] and its fusion inputs ``(topic, t_rx_ns, msg)`` decoded once (for
    repeated in-memory runs, :func:`run_fusion`)."""
    t0, _ = _bag_start_and_counts(in_bag)
    return t0, [(topic, t, m) for topic, _, t, m in read_messages(in_bag, INPUT_TOPICS)]


def _bag_start_and_counts(path) -> tuple[int, dict[str, int]]:
    """Start time [ns] and per-topic counts from metadata.yaml (cheap; no reader opened)."""
    import yaml

    from mwcv_msgs_py.bag import BagError

    meta = Path(path) / "metadata.yaml"
    if not meta.is_file():
        info = bag_info(path, verify=False)  # raises BagError with the reason
        return info["start_ns"], {t: d["count"] for t, d in info["topics"].items()}
    try:
        m = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
        start = int(m["starting_time"]["nanoseconds_since_epoch"])
        counts = {t["topic_metadata"]["name"]: int(t["message_count"])
                  for t in m["topics_with_message_count"]}
    except Exception as exc:
        raise BagError(f"bag {path}: metadata.yaml unreadable: {exc}") from exc
    return start, counts


def fuse_bag(in_bag: str | Path, out_bag: str | Path, params: FusionParams | None = None,
             outages: list[tuple[float, float]] | None = None, gps_rate_hz: float | None = None,
             progress: bool = True) -> dict:
    """Run the fusion over ``in_bag`` and write ``out_bag``; returns a summary dict.

    Raises
    ------
    FileExistsError
        ``out_bag`` exists.
    mwcv_msgs_py.bag.BagError
        ``in_bag`` missing, truncated or corrupt.
    ValueError
        Bad outage or rate, or no IMU data in the bag.
    """
    params = params if params is not None else FusionParams()
    if gps_rate_hz is not None and not gps_rate_hz > 0.0:
        raise ValueError(f"--gps-rate must be > 0 Hz, got {gps_rate_hz}")
    out_bag = Path(out_bag)
    if out_bag.exists():
        raise FileExistsError(f"output bag {out_bag} already exists; choose a new path")
    t0, counts = _bag_start_and_counts(in_bag)
    if counts.get(C.IMU.name, 0) == 0:
        raise ValueError(f"{in_bag}: no {C.IMU.name} messages: nothing to fuse")
    topics = input_topics(params)
    if params.mode != "loose" and counts.get(C.GNSS_RAW.name, 0) == 0:
        raise ValueError(f"{in_bag}: mode {params.mode} needs {C.GNSS_RAW.name} messages "
                         "(e.g. mwcv import walk-raw); none in the bag")
    total = sum(n for t, n in counts.items() if t in topics)
    thin = GnssThinning(t0, outages, gps_rate_hz)
    windows_ns = thin.windows_ns
    fusion = make_fusion(params, jit=jit_wanted(counts[C.IMU.name] >= JIT_MIN_IMU_SAMPLES))
    dropped = thin.dropped
    n_out = {C.ODOM_FILTERED.name: 0, C.GPS_FILTERED.name: 0, C.LOC_STATUS.name: 0}
    # tqdm draws on stderr only when it is a terminal (disable=None): no carriage returns in CI logs
    bar = tqdm(total=total, desc=f"fuse {Path(in_bag).name}", unit="msg", unit_scale=True,
               disable=None) if progress else None
    wall0 = time.perf_counter()
    cpu0 = time.process_time()
    t_first = t_last = None
    # fsync=False: the output is derived from the input bag and is closed (metadata, summary)
    # at the end like any bag; the recorder's power-cut durability cost ~70 fsyncs of wall
    # time on the 10-minute bench drive (issue 18)
    with BagWriter(out_bag, fsync=False) as bw:
        for topic in (C.ODOM_FILTERED, C.GPS_FILTERED, C.LOC_STATUS):
            bw.add_topic(topic.name, topic.type, topic.qos)

        def write(items) -> None:
            for it in items:
                if isinstance(it, FusionOutput):  # the 20 Hz outputs as CDR bytes (issue 18)
                    bw.write_raw(C.ODOM_FILTERED.name, it.stamp_ns, M.odometry_cdr(it))
                    bw.write_raw(C.GPS_FILTERED.name, it.stamp_ns, M.filtered_fix_cdr(it))
                    n_out[C.ODOM_FILTERED.name] += 1
                    n_out[C.GPS_FILTERED.name] += 1
                elif isinstance(it, FusionStatus):
                    bw.write(C.LOC_STATUS.name, it.stamp_ns, M.status_msg(it))
                    n_out[C.LOC_STATUS.name] += 1

        n = 0

        def inputs():
            nonlocal n, t_first, t_last
            for topic, msgtype, t_rx, raw in read_messages(in_bag, topics, decode=False):
                n += 1
                t_first = t_rx if t_first is None else t_first
                t_last = t_rx
                if bar is not None and n % 1000 == 0:
                    bar.update(n - bar.n)
                yield topic, msgtype, t_rx, raw

        run = run_fusion_runs if fusion.batch else run_fusion_cdr
        write(run(inputs(), fusion, thin))
        wall = time.perf_counter() - wall0
        cpu = time.process_time() - cpu0
        span = (t_last - t_first) / 1e9 if t_first is not None else 0.0
        summary = {
            "input": str(in_bag), "output": str(out_bag), "messages_in": n,
            "messages_out": n_out, "dropped_gnss": dropped,
            "outages_s": [list(w) for w in (outages or [])], "outages_ns": windows_ns,
            "bag_start_ns": t0, "gps_rate_hz": gps_rate_hz, "duration_s": span,
            "wall_s": wall, "realtime_factor": span / wall if wall > 0 else float("inf"),
            "cpu_s": cpu, "realtime_factor_cpu": span / cpu if cpu > 0 else float("inf"),
            "counters": asdict(fusion.counters), "final_mode": fusion.mode.name, "mode": params.mode,
            "raw": fusion.raw_summary() if hasattr(fusion, "raw_summary") else None,
            "odom_scale": fusion.odom_scale if fusion._sf is not None else None,
            "params": params.as_dict(),
        }
        bw.set_custom_data("mwcv_fuse", json.dumps(summary))
    if bar is not None:
        bar.update(total - bar.n)
        bar.close()
    return summary


def fuse_cmd(args) -> int:
    """``mwcv fuse IN_BAG --out OUT [--params YAML] [--json] [--outage S:L] [--gps-rate HZ]``."""
    from mwcv_msgs_py.bag import BagError

    from .core.params import load_params

    try:
        over = {k: v for k, v in (("mode", getattr(args, "mode", None)),
                                  ("raw_exclude_svids", getattr(args, "exclude_sv", None)))
                if v is not None}
        params = load_params(*(args.params or ()), **over)
        outages = [parse_outage(o) for o in (args.outage or [])]
        s = fuse_bag(args.in_bag, args.out, params, outages, args.gps_rate,
                     progress=not args.quiet)
    except (ValueError, FileExistsError, FileNotFoundError, BagError) as exc:
        print(f"mwcv fuse: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        s = dict(s)
        s.pop("params")
        print(json.dumps(s, indent=2))
    else:
        c = s["counters"]
        print(f"fused {s['messages_in']} messages ({s['duration_s']:.1f} s of data) in "
              f"{s['wall_s']:.2f} s = {s['realtime_factor']:.1f}x real time ({s['cpu_s']:.2f} s "
              f"CPU = {s['realtime_factor_cpu']:.1f}x) -> {s['output']}")
        print(f"  outputs: {s['messages_out']}; GNSS dropped: {s['dropped_gnss']}")
        print(f"  fixes accepted {c['fix_accepted']} rejected {c['fix_rejected']}, velocities "
              f"accepted {c['vel_accepted']} rejected {c['vel_rejected']}, final mode "
              f"{s['final_mode']}")
        if c["odom_speeds"]:
            sc = s["odom_scale"]
            print(f"  odometer: {c['odom_speeds']} speeds, {c['odom']} updates, "
                  f"{c['odom_rejected']} rejected" + (f", scale {100 * sc:+.2f} %" if sc is not None
                                                     else ""))
        r = s.get("raw")
        if r:
            print(f"  mode {s['mode']}: raw epochs {r['epochs']} (loose {r['loose_epochs']}, tight "
                  f"{r['tight_epochs']}, no update {r['no_update_epochs']}); pseudoranges accepted "
                  f"{r['pr_accepted']} rejected {r['pr_rejected']}; {len(r['switch_log'])} switches")
    return 0
