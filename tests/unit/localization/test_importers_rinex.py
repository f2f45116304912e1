"""Broadcast ephemerides (IS-GPS-200) against the simulator's independent almanac propagation;
the walk's RINEX -> /gnss/raw importer end to end: its single-point solution against the RTK
reference, and the real three-satellite case (loose-only dead-reckons, switching does not)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from mwcv_localization.core import earth
from mwcv_localization.core import satellite as SAT
from mwcv_localization.core.raw import UsableSat, solve_ls
from mwcv_localization.importers import default_data_dir


def test_ephemeris_matches_the_simulators_almanac_orbits():
    """With no harmonic corrections, delta_n, IDOT and T_GD, a broadcast ephemeris is the
    almanac model: positions to 1 mm, velocities to 1 mm/s, clocks to 1e-12 s."""
    from mwcv_sim.core.gnss import Almanac, sat_states

    alm = Almanac.load().healthy()
    for j in range(0, len(alm), 5):
        eph = SAT.Ephemeris(int(alm.prn[j]), alm.week, alm.toa_s, alm.week * SAT.WEEK_S
                            + alm.toa_s, float(alm.af0[j]), float(alm.af1[j]), 0.0, 0.0, 0.0,
                            float(alm.m0[j]), 0.0, float(alm.e[j]), 0.0, float(alm.sqrt_a[j]),
                            0.0, float(alm.omega0[j]), 0.0, float(alm.i0[j]), 0.0,
                            float(alm.w[j]), float(alm.omega_dot[j]), 0.0, 0.0)
        for tk in (-5000.0, 0.0, 1234.5, 7000.0):
            ref = sat_states(alm.select(np.arange(len(alm)) == j), tk)
            p, v, clk, drift = SAT.sat_state(eph, eph.toe_gps_s + tk)
            assert np.allclose(p, ref.pos_m[0], atol=1e-3)
            assert np.allclose(v, ref.vel_mps[0], atol=1e-3)
            assert clk == pytest.approx(float(ref.clock_bias_s[0]), abs=1e-12)
            assert drift == pytest.approx(float(ref.clock_drift_sps[0]), abs=1e-13)


def test_transmit_state_is_consistent_with_the_light_time():
    """The returned travel time closes the light-time equation for the rotated position."""
    from mwcv_sim.core.gnss import Almanac

    alm = Almanac.load().healthy()
    j = 0
    eph = SAT.Ephemeris(int(alm.prn[j]), alm.week, alm.toa_s, alm.week * SAT.WEEK_S + alm.toa_s,
                        0.0, 0.0, 0.0, 0.0, 0.0, float(alm.m0[j]), 0.0, float(alm.e[j]), 0.0,
                        float(alm.sqrt_a[j]), 0.0, float(alm.omega0[j]), 0.0, float(alm.i0[j]),
                        0.0, float(alm.w[j]), float(alm.omega_dot[j]), 0.0, 0.0)
    r = earth.geodetic_to_ecef(math.radians(40.0), math.radians(-105.0), 1600.0)
    t_rx = eph.toe_gps_s + 100.0
    p0, _, _, _ = SAT.sat_state(eph, t_rx - 0.07)
    pr = float(np.linalg.norm(p0 - r))
    st = SAT.transmit_state(eph, t_rx, pr, r)
    assert float(np.linalg.norm(st["pos"] - r)) / SAT.C_MPS == pytest.approx(st["tau_s"],
                                                                            abs=1e-12)
    assert st["t_tx"] == pytest.approx(t_rx - pr / SAT.C_MPS, abs=1e-12)  # zero sat clock


WALK = default_data_dir() / "rtklibexplorer_walk_0827"
needs_walk = pytest.mark.skipif(not (WALK / "rinex_from_ubx" / "walk.obs").is_file(),
                                reason="walk recording not in ../shared/data")


@pytest.fixture(scope="module")
def walk_raw_bag(tmp_path_factory):
    from mwcv_localization.importers_rinex import import_walk_raw

    out = tmp_path_factory.mktemp("walkraw") / "bag"
    rep = import_walk_raw(default_data_dir(), out)
    return out, rep


@needs_walk
def test_walk_raw_import_single_point_solution_against_rtk(walk_raw_bag):
    """Epochs read back from the bag (message round trip): four GPS satellites (three in a
    few epochs), and the
    least-squares solution from the written satellite states and corrections within 7 m
    horizontal RMS of the RTK reference (the data README's RTKLIB single point: ~8 m; a
    missing Sagnac rotation, relativistic clock term or satellite clock would be tens of m)."""
    from mwcv_msgs_py.bag import read_messages

    from mwcv_localization.msgconv import raw_epoch_from_msg  # RawEpoch (the fusion core type)

    bag, rep = walk_raw_bag
    assert rep.counts["/gnss/raw"] == 536 and rep.counts["/reference/fix"] == 536
    ref = {}
    for _, _, _, m in read_messages(bag, ["/reference/fix"]):
        ref[m.header.stamp.sec * 10**9 + m.header.stamp.nanosec] = (
            math.radians(m.latitude), math.radians(m.longitude), m.altitude)
    rt = np.array(sorted(ref))
    errs, x0, n4 = [], None, 0
    for _, _, _, m in read_messages(bag, ["/gnss/raw"]):
        ep = raw_epoch_from_msg(m)
        svs = {x.svid for x in ep.measurements}
        assert svs <= {10, 23, 27, 32} and len(svs) >= 3  # G23 is lost in 8 epochs
        n4 += len(svs) == 4
        if len(svs) < 4:
            continue
        ls = solve_ls([UsableSat(x, 0.0, 1.0, None) for x in ep.measurements], x0)
        x0 = np.append(ls.r_ecef_m, ls.clock_bias_m)
        k = rt[np.argmin(np.abs(rt - ep.stamp_ns))]
        assert abs(k - ep.stamp_ns) < 5_000_000  # same epoch (1 ms label difference)
        e = earth.geodetic_to_enu(*earth.ecef_to_geodetic(ls.r_ecef_m), *ref[k])
        errs.append(math.hypot(e[0], e[1]))
    assert n4 >= 520
    assert np.sqrt(np.mean(np.square(errs))) < 7.0


@needs_walk
def test_walk_three_satellites_switching_bounded_loose_only_drifts(walk_raw_bag, tmp_path):
    """G27 withheld from 20 s on: loose-only has no GPS KF fix and dead-reckons a hand-carried
    IMU; the switching filter keeps the three pseudoranges and stays within 10 m RMS."""
    from mwcv_localization.core.params import PARAMS_DIR, load_params
    from mwcv_localization.evaluate import evaluate
    from mwcv_localization.offline import fuse_bag

    bag, _ = walk_raw_bag
    rms = {}
    for mode in ("loose_raw", "switching"):
        p = load_params(PARAMS_DIR / "walk.yaml", PARAMS_DIR / "walk_raw.yaml", mode=mode,
                        raw_exclude_svids="27@20")
        s = fuse_bag(bag, tmp_path / mode, p, progress=False)
        rms[mode] = evaluate(tmp_path / mode, bag)["overall"]["horizontal_rms_m"]
        if mode == "switching":
            assert [x[1:3] for x in s["raw"]["switch_log"]][:1] == [["LOOSE", "TIGHT"]]
            assert s["raw"]["tight_epochs"] > 400
    assert rms["switching"] < 10.0
    assert rms["loose_raw"] > 3.0 * rms["switching"], rms


# --- the RINEX 3 observation reader (issue 18: read_rinex3_obs in place of georinex's) -------

def _georinex_obs(path):
    """georinex's reading of ``path`` (the reader the importer used before), as the fields
    read_rinex3_obs gives: times, satellites, each code's (epoch, satellite) array."""
    import warnings

    import georinex as gr

    from mwcv_localization.importers_rinex import OBS_CODES

    with warnings.catch_warnings():  # georinex 1.16 vs xarray 2026: FutureWarnings only
        warnings.simplefilter("ignore", FutureWarning)
        ds = gr.load(path, use="G", meas=list(OBS_CODES))
    return (ds.time.values, tuple(str(s) for s in ds.sv.values),
            {c: ds[c].values for c in OBS_CODES if c in ds}, ds.attrs.get("position"))


def _assert_same_as_georinex(ours, theirs):
    """Same satellites in the same order, the same values bit for bit (NaN where blank), the
    same header position; the time tags within georinex's truncation of the seconds (through
    a float to whole microseconds: up to 1 us early), never after the exact tag."""
    t, sv, vals, pos = theirs
    assert ours.sv == sv
    assert sorted(ours.values) == sorted(vals)
    for c, v in vals.items():
        np.testing.assert_array_equal(ours.values[c], v, err_msg=c)
    dt = (ours.time - t.astype("datetime64[ns]")).astype(np.int64)
    assert len(dt) == len(t) and np.all((dt >= 0) & (dt <= 1000)), dt
    np.testing.assert_array_equal(ours.position, pos)


@needs_walk
def test_rinex_reader_gives_georinex_values_on_the_walk(tmp_path):
    """The shipped walk.obs read by read_rinex3_obs and by georinex. georinex's reader costs
    ~8 ms an epoch (one xarray concat each), so it reads a valid RINEX file made of the walk's
    header and a subset of its epoch records, which read_rinex3_obs reads too: every epoch
    whose GPS satellites differ from the epoch before (a satellite lost or back: the columns
    and NaNs that change) and every 25th (the rest is records of the same shape: each record
    is parsed on its own, so more of them compares nothing new). The full file's rows of those
    epochs must then equal the subset's: the whole walk as georinex would give it."""
    from mwcv_localization.importers_rinex import read_rinex3_obs

    path = WALK / "rinex_from_ubx" / "walk.obs"
    lines = path.read_text().splitlines(keepends=True)
    end = next(i for i, ln in enumerate(lines) if ln[60:].strip() == "END OF HEADER") + 1
    records, i = [], end
    while i < len(lines):
        n = int(lines[i][32:35])
        records.append(lines[i:i + 1 + n])
        i += 1 + n
    gps = [frozenset(ln[:3] for ln in r[1:] if ln.startswith("G")) for r in records]
    keep = [k for k in range(len(records)) if k % 25 == 0 or gps[k] != gps[k - 1]]
    assert len(records) == 536 and 30 < len(keep) < 80, len(keep)  # a few changes, not all
    sub = tmp_path / "walk_subset.obs"
    sub.write_text("".join(lines[:end] + [ln for k in keep for ln in records[k]]))
    part = read_rinex3_obs(sub)
    _assert_same_as_georinex(part, _georinex_obs(sub))
    full = read_rinex3_obs(path)
    assert len(full.time) == 536 and full.sv == part.sv
    np.testing.assert_array_equal(full.time[keep], part.time)
    for c in part.values:
        np.testing.assert_array_equal(full.values[c][keep], part.values[c])


def _rinex_line(sv, fields):
    """A RINEX 3 observation line: A3, then per observable F14.3 + the loss-of-lock and
    strength digits (blank for None; the loss-of-lock digit set on every other field, so a
    field sliced a column off reads another number); trailing blanks cut as receivers write
    them."""
    return (sv + "".join("".ljust(16) if v is None else f"{v:14.3f}{' 1'[k % 2]}7"
                         for k, v in enumerate(fields))).rstrip()


def _generated_rinex(path, with_event: bool):
    """A generated RINEX 3.04 file and the values a reader must give for it (code -> {(epoch
    index, sv): value}); three systems interleaved, 14 GPS types (a continuation line),
    satellites appearing and leaving, blank fields inside and at the end of a line, a PRN
    written with a blank (``G 5``), a line cut after its first field, an epoch with no GPS satellite (no row), and, if
    ``with_event``, an event record (flag 4, two comment lines) that is not an epoch."""
    g = "C1C L1C D1C S1C C2L L2L D2L S2L C5Q L5Q D5Q S5Q C1W L1W".split()
    hdr = [f"{'3.04':>9}{'':11}{'OBSERVATION DATA':20}{'M: Mixed':20}RINEX VERSION / TYPE",
           f"{'generated':60}COMMENT",
           f"{1111.5:14.4f}{-2222.25:14.4f}{3333.125:14.4f}{'':18}APPROX POSITION XYZ",
           f"G{len(g):5d} " + " ".join(g[:13]) + "  SYS / # / OBS TYPES",
           f"{'':7}{' '.join(g[13:]):53}SYS / # / OBS TYPES",
           f"E{4:5d} {'C1C L1C D1C S1C':53}SYS / # / OBS TYPES",
           f"S{2:5d} {'C1C S1C':53}SYS / # / OBS TYPES",
           f"{'  2026    12    18    10    20   39.9980000     GPS':60}TIME OF FIRST OBS",
           f"{'':60}END OF HEADER"]
    rng = np.random.default_rng(3)
    epochs = [  # (time tag seconds, [(sv, {code: value or None})])
        ("39.9980000", [("G10", dict(C1C=2.1e7, D1C=-1234.5, S1C=45.0, C2L=2.1e7 + 3.2)),
                        ("E07", {}), ("G 5", dict(C1C=2.2e7, D1C=800.25, S1C=40.0)),
                        ("S33", {})]),
        ("40.2480000", [("G10", dict(C1C=None, D1C=-1233.0, S1C=44.0, C2L=2.0e7)),
                        ("G 5", dict(C1C=2.2e7 + 1.5, D1C=None, S1C=41.0, C2L=None)),
                        ("G12", dict(C1C=2.3e7, D1C=12.0, S1C=30.0, C2L=2.3e7 + 2.0))]),
        ("40.4980000", [("E07", {}), ("S33", {})]),
        ("41.0000001", [("G12", dict(C1C=2.3e7 - 0.125, _cut=1)), ("E07", {})]),
    ]
    body, truth, row = [], {c: {} for c in ("C1C", "D1C", "S1C", "C2L")}, 0
    for k, (sec, sats) in enumerate(epochs):
        if with_event and k == 1:
            body += [f"> 2026 12 18 10 20 40.0000000  4  2",
                     f"{'a comment, not a satellite':60}COMMENT",
                     f"{'G10  20000000.000':60}COMMENT"]
        body.append(f"> 2026 12 18 10 20 {sec:>10}  0{len(sats):3d}")
        for sv, vals in sats:
            if sv[0] == "G":
                full = [vals.get(c) if c in truth else rng.uniform(1e3, 1e8) for c in g]
                body.append(_rinex_line(sv, full[:vals.get("_cut", len(g))]))  # a short line
                for c in truth:
                    truth[c][(row, sv.replace(" ", "0"))] = vals.get(c)
            else:
                body.append(_rinex_line(sv, list(rng.uniform(1e3, 1e8, 4 if sv[0] == "E"
                                                             else 2))))
        row += any(sv[0] == "G" for sv, _ in sats)
    path.write_text("\n".join(hdr + body) + "\n")
    return truth


def test_rinex_reader_on_a_generated_file(tmp_path):
    """read_rinex3_obs gives the values written, NaN for blanks and absent satellites, the
    exact time tags, and skips the event record; georinex gives the same for the file without
    the event (georinex reads an event's lines as satellites)."""
    from mwcv_localization.importers_rinex import read_rinex3_obs

    for with_event in (True, False):
        path = tmp_path / f"gen{int(with_event)}.obs"
        truth = _generated_rinex(path, with_event)
        obs = read_rinex3_obs(path, "G", ("C1C", "D1C", "S1C", "C2L", "C7Q"))
        assert obs.sv == ("G05", "G10", "G12") and sorted(obs.values) == ["C1C", "C2L",
                                                                           "D1C", "S1C"]
        ns = np.array(["2026-12-18T10:20:39.998", "2026-12-18T10:20:40.248",
                       "2026-12-18T10:20:41.0000001"], dtype="datetime64[ns]")
        np.testing.assert_array_equal(obs.time, ns)  # epoch 3 (no GPS) is no row
        np.testing.assert_array_equal(obs.position, [1111.5, -2222.25, 3333.125])
        for c, cells in truth.items():
            want = np.full((3, 3), np.nan)
            for (r, sv), v in cells.items():
                want[r, obs.sv.index(sv)] = np.nan if v is None else v
            np.testing.assert_array_equal(obs.values[c], want, err_msg=c)
        if not with_event:
            _assert_same_as_georinex(obs, _georinex_obs(path))


def _georinex_ephemerides(path):
    """georinex's reading of a navigation file, made into Ephemeris records as the importer
    did before read_rinex3_nav_gps (the reference)."""
    import warnings

    import georinex as gr

    with warnings.catch_warnings():  # georinex 1.16 vs xarray 2026: FutureWarnings only
        warnings.simplefilter("ignore", FutureWarning)
        nav = gr.load(path, use="G")
    gps0 = np.datetime64("1980-01-06T00:00:00", "us")
    out = {}
    for sv in nav.sv.values:
        prn = int(str(sv)[1:])
        for ti, t in enumerate(nav.time.values):
            r = nav.sel(sv=sv).isel(time=ti)
            if not np.isfinite(float(r.sqrtA)):
                continue
            toc = float((np.datetime64(t, "us") - gps0) / np.timedelta64(1, "s"))
            out.setdefault(prn, []).append(SAT.Ephemeris(
                prn, int(r.GPSWeek), float(r.Toe), toc, float(r.SVclockBias),
                float(r.SVclockDrift), float(r.SVclockDriftRate), float(r.Crs),
                float(r.DeltaN), float(r.M0), float(r.Cuc), float(r.Eccentricity),
                float(r.Cus), float(r.sqrtA), float(r.Cic), float(r.Omega0), float(r.Cis),
                float(r.Io), float(r.Crc), float(r.omega), float(r.OmegaDot), float(r.IDOT),
                float(r.TGD), int(r.health), int(r.IODE), float(r.FitIntvl)))
    return out


@needs_walk
def test_rinex_nav_reader_gives_georinex_ephemerides_on_the_walk():
    """The walk's four GPS ephemerides (G10, G23, G27, G32; its BeiDou and other records
    skipped by their length) equal georinex's, field for field."""
    from mwcv_localization.importers_rinex import read_rinex3_nav_gps

    path = WALK / "rinex_from_ubx" / "walk.nav"
    ours = read_rinex3_nav_gps(path)
    assert sorted(ours) == [10, 23, 27, 32]
    assert ours == _georinex_ephemerides(path)


@needs_walk
def test_rinex_nav_reader_skips_other_systems_records_by_their_length(tmp_path):
    """walk.nav with its records in reverse order (its 3-line SBAS and 7-line BeiDou records
    now ahead of the GPS ones): the same four ephemerides."""
    from mwcv_localization.importers_rinex import read_rinex3_nav_gps

    path = WALK / "rinex_from_ubx" / "walk.nav"
    lines = path.read_text().splitlines(keepends=True)
    end = next(i for i, ln in enumerate(lines) if ln[60:].strip() == "END OF HEADER") + 1
    starts = [i for i in range(end, len(lines)) if lines[i][:1] != " "]
    records = [lines[a:b] for a, b in zip(starts, starts[1:] + [len(lines)])]
    assert {r[0][0] for r in records} >= {"G", "C", "S"} and records[-1][0][0] != "G"
    flipped = tmp_path / "flipped.nav"
    flipped.write_text("".join(lines[:end] + [ln for r in reversed(records) for ln in r]))
    assert read_rinex3_nav_gps(flipped) == read_rinex3_nav_gps(path)
