"""The time-ordered measurement buffer of the fusion core (module docstring of :mod:`.fusion`,
'Queue and late data').

Measurements wait in a heap ordered by ``(stamp, kind, arrival)``: at equal stamps the IMU
sample comes first (it brings the state to the stamp), then headings, GNSS velocities, fixes,
raw epochs and forward speeds, each kind in arrival order. :meth:`MeasurementQueue.pop_until`
hands out everything stamped ``<= limit`` and advances the *horizon* (everything at or before
it has been processed); a push at or before the horizon is refused (no state history is kept,
nothing is replayed) and the caller counts it.
"""
from __future__ import annotations

import heapq
from typing import Iterator

KIND_IMU, KIND_HEADING, KIND_VEL, KIND_FIX, KIND_RAW, KIND_ODOM = 0, 1, 2, 3, 4, 5


class MeasurementQueue:
    """Heap of ``(stamp_ns, kind, seq, payload)`` with the processed horizon.

    Examples
    --------
    >>> q = MeasurementQueue()
    >>> q.push(20, KIND_FIX, "fix"), q.push(20, KIND_IMU, "imu"), q.push(10, KIND_IMU, "imu0")
    (None, None, None)
    >>> [p for _, _, p in q.pop_until(20)]
    ['imu0', 'imu', 'fix']
    >>> q.push(15, KIND_FIX, "late")
    'late'
    """

    def __init__(self) -> None:
        self._heap: list = []
        self._seq = 0
        self.horizon_ns: int | None = None  # everything stamped <= this has been processed

    def __len__(self) -> int:
        return len(self._heap)

    def push(self, stamp_ns: int, kind: int, payload, last_imu_ns: int | None = None) -> str | None:
        """Queue one measurement; returns why it was refused (``"imu_duplicate"``: an IMU
        sample at the stamp of the last one processed; ``"late"``: older than the horizon), or
        None when queued."""
        h = self.horizon_ns
        if h is not None and stamp_ns <= h:
            if kind == KIND_IMU and stamp_ns == last_imu_ns:
                return "imu_duplicate"
            if stamp_ns < h:
                return "late"
        self._seq += 1
        heapq.heappush(self._heap, (stamp_ns, kind, self._seq, payload))
        return None

    def pop_until(self, limit_ns: int) -> Iterator[tuple[int, int, object]]:
        """``(stamp, kind, payload)`` of every measurement stamped ``<= limit_ns`` in order; the
        horizon follows each one and ends at ``limit_ns`` (iterate to the end)."""
        q = self._heap
        while q and q[0][0] <= limit_ns:
            stamp, kind, _, payload = heapq.heappop(q)
            self.horizon_ns = stamp if self.horizon_ns is None else max(self.horizon_ns, stamp)
            yield stamp, kind, payload
        if self.horizon_ns is None or limit_ns > self.horizon_ns:
            self.horizon_ns = limit_ns

    def last_stamp(self) -> int | None:
        """The newest stamp queued (None when empty)."""
        return max(s for s, *_ in self._heap) if self._heap else None
