"""Issue 15's acceptance matrix on short simulated drives (mwcv_localization.testing.matrix):
the fusion with its **default parameters**, fed exactly as ``mwcv fuse`` feeds a bag that holds
only ``/imu/data`` and ``/gps/fix``.

Drives of 150 s (the 40 s standstill with the engine running, then 110 s of urban driving;
the moving starts begin ~60 s in) instead of the bench's 10 minutes, so each run takes seconds.
The bounds are the issue's acceptance, unchanged (testing.score.ACCEPTANCE):

* from 30 s after the first output, >= 95 % of the 10 Hz reference epochs within 0.5 m;
* horizontal RMS over those epochs <= 0.10 m with the 1 Hz RTK fixes (the reference filter
  KF-GINS, given its initial state by hand, gets 0.115 m on the real drive);
* 10 s outages: RMS of the per-outage maximum horizontal error <= 3.0 m; 30 s: <= 43 m, on
  every case (on these drives one or two 10 s outages and one 30 s outage fit, after the
  convergence allowance);
* /gps/filtered at >= 10 Hz, every output finite.

The bounds are per-epoch error statistics, so they do not depend on the drive's length except
through the allowance. Today's core (before issue 15) fails all of them: that is the point.
The seeds are fixed here for reproducibility; ``python -m mwcv_localization.testing.matrix``
draws fresh ones.
"""
from __future__ import annotations

import functools
import logging

import pytest

from mwcv_localization.testing import matrix as X
from mwcv_localization.testing import score as S
from mwcv_localization.testing.drive import make_drive

DURATION_S = 150.0
SEED = 2718  # base seed of this file (case seed = SEED * 100 + case index); fresh in issue 15's
# third pass (the seeds before, 9151, were the ones the first version was developed with)


@functools.lru_cache(maxsize=None)
def _drive(case: str):
    i = list(X.CASES).index(case)
    d = make_drive(X.case_config(case, SEED * 100 + i, DURATION_S))
    return d, d.messages()


def _outages(d, kind: str):
    if kind == "outage_10s":
        return X.case_outages(d, 10.0, 11)
    if kind == "outage_30s":
        return X.case_outages(d, 30.0, 5)
    return None


@functools.lru_cache(maxsize=None)
def _prefix(case: str):
    """The case's fusion fed once up to the first message any of its three runs drops; each
    run continues a copy of it (X.SharedPrefix: the same inputs through the same code as
    X.run_drive, test_forked_runs_equal_the_straight_runs), instead of fusing the common first
    ~80 s three times (issue 18)."""
    from mwcv_localization.core.params import FusionParams

    d, msgs = _drive(case)
    params = FusionParams()
    opts = X.CASES[case][1]
    init = X.heading_error_init(d, opts["heading_error_deg"], params) \
        if "heading_error_deg" in opts else None
    sets = [_outages(d, k) for k in X.RUNS]
    logging.disable(logging.WARNING)  # the core warns on every rejected fix
    try:
        return X.SharedPrefix(d, params, sets, init, msgs)
    finally:
        logging.disable(logging.NOTSET)


def _same_worker(case: str):
    """The three runs of a case continue one cached prefix (:func:`_prefix`, a process-level
    cache): one xdist group per case puts them on one worker (tests/conftest.py), where one
    test at a time built a case's drive and prefix (4.3 + 5.1 CPU s over the seven cases) on
    each worker that ran one of its tests."""
    return pytest.mark.xdist_group(f"fusion_drives:{case}")


def _run(case: str, kind: str):
    d, _ = _drive(case)
    pre = _prefix(case)
    logging.disable(logging.WARNING)
    try:
        return pre.run(_outages(d, kind))
    finally:
        logging.disable(logging.NOTSET)


def _summary(r):
    keys = ("convergence_share", "horizontal_rms_m", "horizontal_max_m", "rms_of_max_m",
            "rate_hz", "all_finite", "missing_epochs", "final_mode", "counters")
    return {k: r.get(k) for k in keys if k in r}


@pytest.mark.parametrize("case", [pytest.param(c, marks=_same_worker(c)) for c in X.CASES])
def test_drive_converges_and_holds_the_rtk_track(case):
    r = _run(case, "fixes")
    v = S.check(r, "fixes")
    assert all(v.values()), (case, v, _summary(r))


def _outage_cases():
    for case in X.CASES:
        for kind in ("outage_10s", "outage_30s"):
            if case == "moving" and kind == "outage_30s":
                continue  # its 150 s drive, cut to a moving start, has no room for 30 s
            yield pytest.param(case, kind, id=f"{case}-{kind}", marks=_same_worker(case))


# The first 10 s outage starts 40 s after the car first moves. Until issue 15's fusion5 branch
# those of heading30 (5.71 m) and gyro_z_bias (2.43 and 4.29 m, RMS 3.49 m) failed here, as
# strict xfails: not the biases or the heading (within their sigmas at the outage start) but
# the pull-aways inside them, whose suspension squat the 10 Hz vertical NHC rows counted as
# white noise (1 deg of pitch, 0.5 m/s along track; LooseFusion._nhc_vertical_var). The marks
# went when they passed (XPASS(strict)); the bounds are the acceptance's, unchanged.


@pytest.mark.parametrize("case,kind", list(_outage_cases()))
def test_every_case_bridges_gnss_outages(case, kind):
    r = _run(case, kind)
    assert len(r["outages"]) >= 1
    v = S.check(r, kind)
    assert all(v.values()), (case, kind, v, _summary(r),
                             [o["horizontal_max_m"] for o in r["outages"]])


def test_forked_runs_equal_the_straight_runs():
    """X.SharedPrefix (what the tests above run) gives exactly what X.run_drive gives: the
    fixes run and an outage run forked mid-drive from one prefix, on a short drive of a fresh
    seed, every score figure equal to the bit (a copy that lost or shared state would not)."""
    from mwcv_localization.core.params import FusionParams

    d = make_drive(X.case_config("reverse_mid", 31, 90.0))
    msgs, params = d.messages(), FusionParams()
    sets = [None, [(62.0, 10.0)]]
    logging.disable(logging.WARNING)
    try:
        pre = X.SharedPrefix(d, params, sets, None, msgs)
        assert 0 < pre.cut < len(msgs) and len(pre.outs) > 0
        for o in sets:
            forked, straight = pre.run(o), X.run_drive(d, params, o, None, msgs)
            for r in (forked, straight):
                r.pop("wall_s"), r.pop("realtime_factor")
            assert forked == straight, o
    finally:
        logging.disable(logging.NOTSET)


def test_matrix_command_prints_the_table_and_writes_the_json(tmp_path, capsys):
    import json

    logging.disable(logging.WARNING)
    try:
        rc = X.main(["--seed", "7", "--duration", "100", "--case", "standing", "--runs", "fixes",
                     "--json", str(tmp_path / "m.json")])
    finally:
        logging.disable(logging.NOTSET)
    assert rc == 0
    out = capsys.readouterr()
    assert "| standing | 700 |" in out.out and "base seed 7" in out.err
    res = json.loads((tmp_path / "m.json").read_text())
    run = res["cases"]["standing"]["runs"]["fixes"]
    assert set(run["pass"]) == {"rate", "finite", "convergence", "rms"}
    assert run["rate_hz"] > 0 and run["epochs"] > 0
