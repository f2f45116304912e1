"""The plain IMU samples batched (issue 18 aim 2, sixth pass: core/batch.py ``imu_run``, fed in runs
by offline.run_fusion_runs) give the same outputs, bit for bit, as the one-sample-at-a-time loop
fed one ``process_until`` per message (offline.run_fusion_cdr), with the kernels as Python and
compiled.

On a drive generated here (a seed nobody tuned to: a standstill with engine vibration, urban
driving, IMU spikes, the constraints on, the default parameters) fed as ``mwcv fuse`` feeds a bag
(the messages' CDR bytes), twice: in order, and disorderly (the fixes delivered 0.25 s late
from 20 s on, so the latency window widens while the runs go on; an IMU message repeated; an IMU
sample 0.3 s late, refused; gaps of 0.2 s (sub-steps) and 0.6 s (warned); receive times a few ns off the stamps). Every output's
``/odometry/filtered`` and ``/gps/filtered`` bytes, every status, every counter, and at every
fix pushed the queue's horizon, the latency window and the loop's per-sample state must be
equal to the reference (the unbatched loop with the Python kernels) in four configurations:
batched and unbatched, Python and compiled; and the batched runs must have taken most samples
(else the comparison would show nothing).

Checked to fail (each planted, then restored; docs/fusion.md, the sixth pass): in ``imu_run``
the trapezoid's current rate of the wrong axis (``w1`` for ``w0``), the running IMU interval
not updated, the odometer's rate sum left out (``use`` False for it), ``s > t_stop`` for
``s >= t_stop`` (an event sample taken as plain); in ``FusionCore._commit_run`` the standstill
window's ``popleft`` dropped; in ``FusionCore.can_defer`` the latency window's settled test
dropped.
"""
from __future__ import annotations

import dataclasses
import logging

import pytest

from mwcv_localization import msgconv as M
from mwcv_localization.core.fusion import FusionOutput, FusionStatus, LooseFusion
from mwcv_localization.offline import run_fusion_cdr, run_fusion_runs
from mwcv_localization.testing.drive import DriveConfig, make_drive
from mwcv_msgs_py import contract as C
from mwcv_msgs_py.bag import typestore

_NS = 1_000_000_000


@pytest.fixture(scope="module")
def drives():
    # 5 Hz fixes: some pushed while the widened latency window still moves (0.5 s per s)
    d = make_drive(DriveConfig(seed=61_218, duration_s=70.0, standstill_s=12.0,
                               spike_rate=0.01, fix_rate_hz=5.0))
    ts = typestore()
    types = {C.IMU.name: C.IMU.type, C.GPS_FIX.name: C.GPS_FIX.type}
    inorder = [(topic, types[topic], t, bytes(ts.serialize_cdr(msg, types[topic])))
               for topic, t, msg in d.messages()]
    t0 = inorder[0][2]
    rows = []
    imu_k = 0
    for topic, ty, t, raw in inorder:
        rel = (t - t0) / _NS
        if topic == C.GPS_FIX.name and rel > 20.0:
            t += _NS // 4  # delivered 0.25 s late
        if topic == C.IMU.name:
            imu_k += 1
            if 30.0 < rel < 30.2 or 45.0 < rel < 45.6:
                continue  # gaps: 0.2 s (sub-steps), 0.6 s (above imu_max_gap_s)
            if imu_k == 3_000:
                rows.append((topic, ty, t, raw))  # repeated
            if imu_k == 4_000:
                t += 3 * _NS // 10  # one sample 0.3 s late: refused
            t += imu_k % 7  # receive times off the 10 ms grid (the window's halved steps round)
        rows.append((topic, ty, t, raw))
    rows.sort(key=lambda r: r[2])  # receive order (stable: equal times keep their order)
    return {"in order": inorder, "disorderly": rows}


def _loop_state(fu: LooseFusion) -> str:
    """The loop's per-sample state a batched run writes back (core/fusion.py ``_commit_run``)."""
    ss, win = fu.standstill, fu.standstill.window
    return repr((fu._t_ns, fu.dt_imu_s, fu.screen._run, ss._w_sum, ss._n, ss._k, len(win),
                 win[0][0] if win else None, fu.nhc._w_sum, fu.nhc._n, fu.nhc.active,
                 fu.odometer._w_sum, fu.odometer._n, fu.filter._T_acc, fu.filter._steps))


def _run(msgs, jit: bool, batch: bool):
    """Everything that comes out, in order, and at every fix pushed (after the outputs of the
    ``process_until`` calls before it, deferred or not) the loop's state: the queue and the state
    a pushed measurement meets must be those of the one-call-per-message loop too."""
    fu = LooseFusion(jit=jit, batch=batch)
    run = run_fusion_runs if batch else run_fusion_cdr
    events = []
    push_fix = fu.push_fix

    def pushed(*a, **k):
        events.append(("fix pushed", fu.queue.horizon_ns, fu.latency_ns, _loop_state(fu)))
        push_fix(*a, **k)

    fu.push_fix = pushed
    logging.disable(logging.WARNING)
    try:
        for it in run(msgs, fu):
            if isinstance(it, FusionOutput):
                events.append((M.odometry_cdr(it), M.filtered_fix_cdr(it)))
            else:
                assert isinstance(it, FusionStatus)
                events.append(repr(dataclasses.astuple(it)))  # repr: every float exactly (nan too)
    finally:
        logging.disable(logging.NOTSET)
    return events, dataclasses.asdict(fu.counters), fu.imu_batched


@pytest.fixture(scope="module")
def reference(drives):
    return {name: _run(msgs, jit=False, batch=False) for name, msgs in drives.items()}


@pytest.mark.parametrize("case", ["in order", "disorderly"])
@pytest.mark.parametrize("jit,batch", [(False, True), (True, True), (True, False)],
                         ids=["python-batched", "compiled-batched", "compiled-unbatched"])
def test_batched_runs_give_the_unbatched_outputs(drives, reference, case, jit, batch):
    if jit:
        pytest.importorskip("numba")
    ref, c_ref, _ = reference[case]
    outs, c, n_batched = _run(drives[case], jit=jit, batch=batch)
    n_out = sum(isinstance(o, tuple) and len(o) == 2 for o in ref)
    assert n_out > 1_000  # 20 Hz over the 55 s after the start
    assert c == c_ref
    if case == "disorderly":  # the disorder reached the filter
        assert c_ref["imu_duplicate"] >= 1 and c_ref["late"] >= 1
    assert len(outs) == len(ref)
    bad = [k for k, (a, b) in enumerate(zip(outs, ref)) if a != b]
    assert not bad, f"{len(bad)} of {len(ref)} outputs differ, the first at {bad[0]}"
    if batch:  # most samples went through imu_run (54 % in order: the 12 s start is not batched)
        assert n_batched > 0.4 * c["imu"]
    else:
        assert n_batched == 0
