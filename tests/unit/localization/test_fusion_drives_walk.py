"""The rtklibexplorer walk (same IMU family as issue 15's unseen drive, RTK solution): its fixed
epochs decimated to 1 Hz as /gps/fix, scored on the fixed epochs not fed
(mwcv_localization.testing.walk), with params/walk.yaml (mounting; no wheeled-vehicle
constraints for a pedestrian).

Bounds: every withheld epoch lies at most 0.75 s from a fed fix; over that prediction a
converged consumer-MEMS INS at walking dynamics adds less than ~0.1 m (velocity error 0.05 m/s x
0.75 s + 0.5 x 0.2 m/s^2 x 0.75^2 s^2 = 0.09 m), against RTK sigmas of 1-2 cm. So: from 30 s
after the first output, >= 95 % of the withheld epochs within 0.5 m and a horizontal RMS of at
most 0.10 m (the issue's RTK bound), outputs at >= 10 Hz and finite. Fails on today's core
(it locks out the centimetre fixes).
"""
from __future__ import annotations

import logging

import pytest

from mwcv_localization.importers import WALK_DIR, default_data_dir
from mwcv_localization.testing import score as S
from mwcv_localization.testing.walk import run_walk, walk_inputs

pytestmark = pytest.mark.skipif(not (default_data_dir() / WALK_DIR).is_dir(),
                                reason="the walk recording (shared/data) is not here")


def test_walk_inputs_feed_fixed_epochs_at_1hz_and_withhold_the_rest():
    msgs, ref, info = walk_inputs()
    fed = [t for topic, t, _ in msgs if topic == "/gps/fix"]
    assert len(fed) == info["fed"] and info["fed"] + info["reference_epochs"] == info["fixed"]
    assert len(set(t // 1_000_000_000 for t in fed)) == len(fed)  # one per second
    assert not set(fed) & set(int(t) for t in ref[0])  # scored only on epochs not fed
    assert all(a <= b for a, b in zip([t for _, t, _ in msgs], [t for _, t, _ in msgs][1:]))


def test_walk_holds_the_withheld_rtk_epochs():
    logging.disable(logging.WARNING)
    try:
        r = run_walk(n10=0)["runs"]["fixes"]
    finally:
        logging.disable(logging.NOTSET)
    v = S.check(r, "fixes")
    assert all(v.values()), (v, {k: r.get(k) for k in ("convergence_share", "horizontal_rms_m",
                                                        "counters")})
