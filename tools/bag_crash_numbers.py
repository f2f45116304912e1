"""Numbers for docs/bags.md: cost of crash-safe chunks and what a recovery keeps.

    PYTHONPATH=src python tools/bag_crash_numbers.py [BAG]   (default bags/comma2k19_seg40)

Rewrites BAG's messages (a) with 1 MiB chunks (no periodic flush) and (b) flushed every 0.5 s
of receive time (the recorder's default, as if recorded live), reports size and write time;
then cuts (b) at 10 random offsets and reports what `recover_bag` keeps vs the messages whose
chunk was complete before the cut. Timings are wall time on whatever load the machine has.
"""
from __future__ import annotations

import random
import shutil
import sys
import tempfile
import time
from pathlib import Path

from mwcv_msgs_py.bag import BagWriter, _open_reader, recover_bag


def rewrite(src: Path, dst: Path, period_ns: int | None) -> tuple[int, float]:
    r = _open_reader(src)
    t0 = time.perf_counter()
    n = 0
    with BagWriter(dst, flush_period_s=3600.0) as w:
        for c in r.connections:
            w.add_topic(c.topic, c.msgtype)
        last = None
        for c, t, raw in r.messages():
            w.write_raw(c.topic, t, raw)
            n += 1
            if period_ns is not None:
                last = t if last is None else last
                if t - last >= period_ns:
                    w.flush()
                    last = t
    r.close()
    return n, time.perf_counter() - t0


def main() -> None:
    src = Path(sys.argv[1] if len(sys.argv) > 1 else "bags/comma2k19_seg40")
    tmp = Path(tempfile.mkdtemp())
    n, t_big = rewrite(src, tmp / "big", None)
    _, t_half = rewrite(src, tmp / "half", 500_000_000)
    size = {k: sum(f.stat().st_size for f in (tmp / k).glob("*.mcap")) for k in ("big", "half")}
    print(f"{n} messages: 1 MiB chunks {size['big'] / 1e6:.2f} MB in {t_big:.2f} s; "
          f"0.5 s chunks {size['half'] / 1e6:.2f} MB in {t_half:.2f} s")
    mcap = next((tmp / "half").glob("*.mcap"))
    data = mcap.read_bytes()
    rng = random.Random(1)
    for _ in range(10):
        cut = tmp / "cut"
        shutil.rmtree(cut, ignore_errors=True)
        shutil.copytree(tmp / "half", cut)
        f = next(cut.glob("*.mcap"))
        off = rng.randrange(len(data))
        f.write_bytes(data[:off])
        t0 = time.perf_counter()
        rep = recover_bag(cut, fsync=False)
        print(f"cut at {off / len(data):5.1%}: kept {rep['message_count']:5d} of {n} messages, "
              f"{rep['files'][0]['dropped_bytes']} bytes of a partial chunk dropped, {time.perf_counter() - t0:.2f} s")
    shutil.rmtree(tmp)


if __name__ == "__main__":
    main()
