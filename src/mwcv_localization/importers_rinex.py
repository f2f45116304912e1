"""``mwcv import walk-raw --out BAG``: the rtklibexplorer walk's raw GNSS observations
(RINEX 3, converted from the receiver's UBX stream by RTKLIB convbin) as ``/gnss/raw`` epochs,
with the IMU and the RTK reference, for the tightly coupled filter.

Bag topics (contract): ``/imu/data`` (as ``mwcv import walk``), ``/gnss/raw``
(``mwcv_msgs/msg/GnssRawEpoch``, one per RINEX epoch, 4 Hz) and ``/reference/fix`` (the RTK
``.pos`` solution, ellipsoidal height as ``mwcv import walk``). No ``/gps/fix``: fuse this bag
with ``mwcv fuse --mode loose_raw|tight|switching``.

Decisions (also in the bag's ``custom_data`` ``mwcv_import``):

* **Reader.** :func:`read_rinex3_obs` and :func:`read_rinex3_nav_gps` (below, issue 18: in
  place of georinex's ``load``, which the tests keep as the reference) read ``walk.obs`` and
  ``walk.nav``'s fixed-width records straight into arrays and ephemerides. Only GPS: the
  navigation file has ephemerides for G10, G23, G27, G32 alone (the real four-satellite case);
  other satellites of the observation file have no orbit and are left out.
* **Satellite states** from the broadcast ephemerides (:mod:`.core.satellite`, IS-GPS-200):
  transmit time from the time tag and the pseudorange, satellite clock with the relativistic
  term and T_GD (L1 C/A), position/velocity rotated into the receive-time ECEF frame with
  the travel time from the previous epoch's single-point solution (the header position first).
* **Observables.** ``C1C`` pseudorange, ``D1C`` Doppler -> rate ``-lambda_L1 D``, ``S1C``
  C/N0. No sigmas in RINEX: pseudorange sigma 0 (unknown: the fusion's elevation/C/N0 model
  applies), rate sigma a nominal 0.1 m/s (the fusion's model floors it).
* **Ionosphere.** The navigation file carries no Klobuchar coefficients. Where the
  satellite also has the L2C code (``C2L``, all four do), the L1 delay is the dual-frequency
  estimate ``(C2L - C1C) / (gamma - 1)`` (gamma = (f1/f2)^2), its median over the recording
  per satellite (134 s: the delay changes by centimetres; the code noise of one epoch would
  be metres). Inter-frequency biases (T_GD vs the L2C ISC, the receiver's L1/L2 bias) are
  neglected: the common part goes into the receiver clock. Satellites without L2 get
  Klobuchar with RTKLIB's default coefficients. Measured: the single-point solution is
  4.7 m horizontal RMS against the RTK reference with the dual-frequency delays, 8.5 m with
  the default Klobuchar model (``tests/unit/localization/test_importers_rinex.py``).
* **Troposphere.** Saastamoinen for a standard atmosphere at the receiver height (RTKLIB's
  ``tropmodel``, 70 % humidity).
* **Time.** Header stamp = the RINEX epoch (receiver time tag, GPS scale ns since 1970). The
  u-blox clock is not steered here: its offset is about -1.5 ms and drifts by -72 m/s; the
  tag is used as the receive time (1.5 ms at walking speed is 2 mm).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mwcv_msgs_py import contract as C
from mwcv_msgs_py.bag import BagWriter

from mwcv_msgs_py import codec
from mwcv_msgs_py.codec import bag_types as _T
from .core import earth
from .core import satellite as SAT
from .core.raw import RawEpoch, RawMeasurement, UsableSat, solve_ls
from .importers import (GPS_EPOCH_UNIX_S, NAVSAT_SERVICE_GPS, STATUS_GBAS, WALK_DIR,
                        WALK_IMU_ACCEL_VAR, WALK_IMU_GYRO_VAR, ImportReport, _rtklib_cov_enu,
                        read_walk_imu, walk_reference)
from .msgconv import raw_epoch_msg

from mwcv_msgs_py.units import NS_PER_S as _NS
RATE_SIGMA_MPS = 0.1
_GPS0 = np.datetime64("1980-01-06T00:00:00", "us")


#: the observables the importer reads (RINEX 3 codes: L1 C/A pseudorange, Doppler, C/N0; L2C
#: pseudorange for the dual-frequency ionosphere)
OBS_CODES = ("C1C", "D1C", "S1C", "C2L")


@dataclass(frozen=True)
class RinexObs:
    """A RINEX 3 observation file's records for one satellite system, as arrays.

    ``time``: (n,) ``datetime64[ns]``, the epochs' receiver time tags (the file's time system,
    GPS here); ``sv``: the satellites (``"G10"``), sorted; ``values``: code -> (n, len(sv))
    floats, NaN where the field is blank or the satellite is not in the epoch (a code absent
    from the header is absent here); ``position``: the header's ``APPROX POSITION XYZ`` [m,
    ECEF] or None."""

    time: np.ndarray
    sv: tuple[str, ...]
    values: dict[str, np.ndarray]
    position: np.ndarray | None


def _epoch_ns(ln: str) -> int:
    """An epoch record's time tag (``> yyyy mm dd hh mm ss.sssssss``) as ns since 1970, the
    seconds read digit by digit (F11.7: 100 ns)."""
    day = np.datetime64(f"{ln[2:6]}-{ln[7:9]}-{ln[10:12]}", "D").astype(np.int64)
    whole, _, frac = ln[18:29].strip().partition(".")
    return (((int(day) * 24 + int(ln[13:15])) * 60 + int(ln[16:18])) * 60 + int(whole)) \
        * _NS + int((frac + "000000000")[:9])


def read_rinex3_obs(path: Path, system: str = "G",
                    codes: tuple[str, ...] = OBS_CODES) -> RinexObs:
    """Read the ``codes`` of ``system``'s satellites from a RINEX 3 observation file.

    Decision (issue 18): the importer read the walk with georinex's ``load``, whose RINEX 3
    reader appends each epoch to its xarray Dataset with one ``concat`` (535 epochs: ~2/3 of
    the import's 6.6 CPU s, docs/testing.md "utest12"). The format is fixed-width (RINEX 3.04,
    A13): an epoch record (``>``, the time tag, the epoch flag, the number of satellite
    records), then one line per satellite, ``A3`` and 16 columns per observable (F14.3, the
    loss-of-lock and strength digits), in the order of the header's ``SYS / # / OBS TYPES``.
    Here each wanted field is sliced and converted once, and the arrays are built at the end.
    What georinex gives for the same file is what this gives (values, satellites and their
    order, NaN for blanks, epochs without a satellite of ``system`` left out: tested on the
    walk and on a generated file), with two differences, both georinex's: the seconds of a
    time tag are read exactly (georinex truncates them through a float: 39.998 s becomes
    39.997999 s), and an event record (epoch flag 2-6: header lines, comments or cycle-slip
    records follow, A13) is skipped, not read as observations."""
    lines = Path(path).read_text(encoding="ascii", errors="replace").splitlines()
    if not lines or not lines[0][:9].strip() or not 3.0 <= float(lines[0][:9]) < 4.0 \
            or lines[0][20:21] != "O":
        raise ValueError(f"{path}: not a RINEX 3 observation file")
    types: dict[str, list[str]] = {}
    position = None
    i = 1
    while True:
        if i >= len(lines):
            raise ValueError(f"{path}: no END OF HEADER")
        ln = lines[i]
        i += 1
        label = ln[60:].strip()
        if label == "END OF HEADER":
            break
        if label == "SYS / # / OBS TYPES":
            n, t = int(ln[3:6]), ln[6:60].split()
            while len(t) < n:  # 13 types a line, continued on the next
                t += lines[i][6:60].split()
                i += 1
            types[ln[0]] = t
        elif label == "APPROX POSITION XYZ" and position is None:
            position = np.array([float(ln[k:k + 14]) for k in (0, 14, 28)])
    cols = [(c, 3 + 16 * types.get(system, []).index(c)) for c in codes
            if c in types.get(system, [])]
    times: list[int] = []
    epochs: list[dict[str, list[float]]] = []
    nan = math.nan
    while i < len(lines):
        ln = lines[i]
        i += 1
        if not ln.strip():
            continue
        if not ln.startswith(">"):
            raise ValueError(f"{path}:{i}: an epoch record ('>') expected, got {ln[:40]!r}")
        n = int(ln[32:35])
        if ln[31:32].strip() not in ("", "0", "1"):  # an event: n special records follow
            i += n
            continue
        sats = {}
        for sl in lines[i:i + n]:
            if sl[:1] == system:
                sats[sl[:3].replace(" ", "0")] = [
                    float(f) if (f := sl[a:a + 14]).strip() else nan for _, a in cols]
        i += n
        if sats:  # as georinex: an epoch with no satellite of the system is not a row
            times.append(_epoch_ns(ln))
            epochs.append(sats)
    sv = tuple(sorted({s for e in epochs for s in e}))
    col = {s: k for k, s in enumerate(sv)}
    arr = np.full((len(cols), len(epochs), len(sv)), np.nan)
    for r, e in enumerate(epochs):
        for s, vals in e.items():
            arr[:, r, col[s]] = vals
    return RinexObs(np.array(times, dtype=np.int64).view("datetime64[ns]"), sv,
                    {c: arr[k] for k, (c, _) in enumerate(cols)}, position)


def _nav_float(field: str) -> float:
    """A navigation record's D19.12 field (``.344484578818D-03``); NaN when blank."""
    return float(field.replace("D", "E")) if field.strip() else math.nan


def read_rinex3_nav_gps(path: Path) -> dict[int, list[SAT.Ephemeris]]:
    """The GPS LNAV records of a RINEX 3 navigation file, by PRN, in time-of-clock order.

    Decision (issue 18, with :func:`read_rinex3_obs`): georinex's ``load`` of the walk's
    9 kB navigation file, the xarray/pandas import it needs and the per-field ``sel`` reads
    of its Dataset were the rest of the reader's cost. A record is fixed-width (RINEX 3.04,
    A23): the satellite, the time of clock and three D19.12 fields, then 7 lines of four
    (``R`` and ``S`` records: 3 lines; other systems' records are skipped by their length).
    Tested against georinex's Dataset read as the importer read it before (the same
    Ephemeris values bit for bit on the walk). Differences, both georinex's: two records of
    one satellite at the same time of clock are both kept under its PRN (georinex names the
    second ``G10_1``, which was read as PRN 101), and a missing fit interval is 4 h (RINEX:
    0 or blank means 4 h; georinex gave NaN, which no time passed)."""
    lines = Path(path).read_text(encoding="ascii", errors="replace").splitlines()
    if not lines or not lines[0][:9].strip() or not 3.0 <= float(lines[0][:9]) < 4.0 \
            or lines[0][20:21] != "N":
        raise ValueError(f"{path}: not a RINEX 3 navigation file")
    i = next((k + 1 for k, ln in enumerate(lines) if ln[60:].strip() == "END OF HEADER"), None)
    if i is None:
        raise ValueError(f"{path}: no END OF HEADER")
    out: dict[int, list[SAT.Ephemeris]] = {}
    while i < len(lines):
        ln = lines[i]
        if not ln.strip():
            i += 1
            continue
        rec = lines[i:i + (4 if ln[0] in "RS" else 8)]
        i += len(rec)
        if ln[0] != "G":
            continue
        if len(rec) < 8:
            raise ValueError(f"{path}: GPS record {ln[:23]!r} cut short")
        v = [_nav_float(ln[a:a + 19]) for a in (23, 42, 61)]
        for r in rec[1:]:
            v += [_nav_float(r[a:a + 19]) for a in (4, 23, 42, 61)]
        (af0, af1, af2, iode, crs, dn, m0, cuc, e, cus, sqrt_a, toe, cic, om0, cis, i0, crc,
         w, omd, idot, _l2, week, _l2p, _acc, health, tgd, _iodc, _tt, fit) = v[:29]
        if not math.isfinite(sqrt_a):
            continue
        toc = np.datetime64(f"{ln[4:8]}-{ln[9:11]}-{ln[12:14]}T{ln[15:17]}:{ln[18:20]}:"
                            f"{ln[21:23]}", "us")
        prn = int(ln[1:3])
        out.setdefault(prn, []).append(SAT.Ephemeris(
            prn, int(week), toe, float((toc - _GPS0) / np.timedelta64(1, "s")), af0, af1, af2,
            crs, dn, m0, cuc, e, cus, sqrt_a, cic, om0, cis, i0, crc, w, omd, idot, tgd,
            int(health), int(iode), fit if math.isfinite(fit) and fit > 0.0 else 4.0))
    for ephs in out.values():
        ephs.sort(key=lambda x: x.toc_gps_s)
    return out


def _pick(ephs: list[SAT.Ephemeris], t_gps_s: float) -> SAT.Ephemeris | None:
    ok = [e for e in ephs if e.health == 0
          and abs(t_gps_s - e.toe_gps_s) <= 0.5 * max(e.fit_interval_h, 4.0) * 3600.0 + 1.0]
    return min(ok, key=lambda e: abs(t_gps_s - e.toe_gps_s)) if ok else None


def raw_epochs_from_rinex(obs: RinexObs, ephs: dict[int, list[SAT.Ephemeris]],
                          iono: str = "dual-frequency") -> tuple[list[RawEpoch], dict]:
    """Every observation epoch with at least one GPS satellite that has an ephemeris."""
    t_gps = (obs.time.astype("datetime64[us]") - _GPS0) / np.timedelta64(1, "s")
    svs = [int(s[1:]) for s in obs.sv]
    C1, D1, S1 = obs.values["C1C"], obs.values["D1C"], obs.values["S1C"]
    C2 = obs.values["C2L"] if "C2L" in obs.values else np.full_like(C1, np.nan)
    i_df = {}
    if iono == "dual-frequency":
        with np.errstate(all="ignore"):
            for k, prn in enumerate(svs):
                d = (C2[:, k] - C1[:, k]) / (SAT.GAMMA_L1L2 - 1.0)
                if np.sum(np.isfinite(d)) >= 10:
                    i_df[prn] = float(np.nanmedian(d))
    r_approx = np.zeros(3) if obs.position is None else np.asarray(obs.position, dtype=float)
    x0 = None
    epochs: list[RawEpoch] = []
    lam1 = SAT.C_MPS / SAT.L1_HZ
    stats = {"epochs_in": len(t_gps), "no_ephemeris_sats": sorted(
        {p for p in svs if p not in ephs}), "iono": {}}
    for i, t in enumerate(t_gps):
        lat, lon, h = (float(v) for v in earth.ecef_to_geodetic(r_approx))
        C_en = earth.rot_ecef_to_enu(lat, lon)
        ms = []
        for k, prn in enumerate(svs):
            if prn not in ephs or not np.isfinite(C1[i, k]):
                continue
            eph = _pick(ephs[prn], t)
            if eph is None:
                continue
            st = SAT.transmit_state(eph, t, C1[i, k], r_approx)
            los = C_en @ (st["pos"] - r_approx)
            los /= np.linalg.norm(los)
            el, az = math.asin(los[2]), math.atan2(los[0], los[1])
            if prn in i_df:
                I = i_df[prn]
                stats["iono"][f"G{prn:02d}"] = "dual-frequency"
            else:
                I = SAT.klobuchar_delay_m(lat, lon, az, el, t % SAT.WEEK_S)
                stats["iono"].setdefault(f"G{prn:02d}", "klobuchar-default")
            T = SAT.tropo_delay_m(lat, h, el)
            rate = -lam1 * D1[i, k] if np.isfinite(D1[i, k]) else 0.0
            cn0 = float(S1[i, k]) if np.isfinite(S1[i, k]) else 0.0
            ms.append(RawMeasurement(0, prn, float(C1[i, k]), 0.0, float(rate),
                                     RATE_SIGMA_MPS if np.isfinite(D1[i, k]) else 0.0, cn0,
                                     st["pos"], st["vel"], st["clock_s"], st["drift_sps"],
                                     float(I), float(T)))
        if not ms:
            continue
        ls = solve_ls([UsableSat(m, 0.0, 1.0, None) for m in ms], x0)
        if ls is not None and ls.pdop < 100.0:  # better travel times for the next epoch
            r_approx, x0 = ls.r_ecef_m, np.append(ls.r_ecef_m, ls.clock_bias_m)
        week = int(t // SAT.WEEK_S)
        stamp = int(round((t + GPS_EPOCH_UNIX_S) * 1e6)) * 1000
        epochs.append(RawEpoch(stamp, ms, week, float(t - week * SAT.WEEK_S)))
    stats["epochs_out"] = len(epochs)
    return epochs, stats




def import_walk_raw(data_dir: Path, out: Path, progress=None,
                    iono: str = "dual-frequency") -> ImportReport:
    """Convert the walk's RINEX + IMU + RTK reference into a raw-GNSS bag."""
    d = Path(data_dir) / WALK_DIR
    need = ("imu_1730.csv", "imu_1730.csv.tag", "gnss_1730_sf.pos", "gnss_1730.ubx",
            "rinex_from_ubx/walk.obs", "rinex_from_ubx/walk.nav")
    for f in need:
        if not (d / f).exists():
            raise FileNotFoundError(f"walk recording incomplete: {d / f} missing (--data-dir?)")
    if Path(out).exists():
        raise FileExistsError(f"bag path {out} already exists; choose a new one")
    t_imu, w, a, st = read_walk_imu(d / "imu_1730.csv", d / "imu_1730.csv.tag")
    pos, h_ell, n_med = walk_reference(d)
    obs = read_rinex3_obs(d / "rinex_from_ubx" / "walk.obs", "G", OBS_CODES)
    ephs = read_rinex3_nav_gps(d / "rinex_from_ubx" / "walk.nav")
    epochs, rstats = raw_epochs_from_rinex(obs, ephs, iono)
    notes = {
        "source": f"{d} (rtklibexplorer/GNSS_IMU, BSD-3)",
        "time_scale": "GPS time, ns since 1970-01-01 without leap seconds (UTC + 18 s)",
        "imu_frame": "raw sensor axes (imu_link), as mwcv import walk (params/walk.yaml)",
        "imu": st,
        "gnss_raw": "RINEX 3 walk.obs/.nav (read_rinex3_obs, read_rinex3_nav_gps); GPS with "
                    "broadcast ephemeris only; "
                    "satellite states IS-GPS-200 at transmit time, Sagnac-rotated; C1C, "
                    f"-lambda*D1C, S1C; pr sigma 0 (unknown), rate sigma {RATE_SIGMA_MPS} m/s; "
                    f"iono {iono} (median (C2L-C1C)/(gamma-1) per satellite, else Klobuchar "
                    "with RTKLIB default coefficients); tropo Saastamoinen standard atmosphere",
        "gnss_raw_stats": rstats,
        "reference": "gnss_1730_sf.pos (RTK), height orthometric -> ellipsoidal with NAV-PVT "
                     f"geoid separation (median {n_med:.3f} m)",
    }
    with BagWriter(out, custom_data={"mwcv_import": json.dumps(notes)}) as bw:
        for topic in (C.IMU, C.GNSS_RAW, C.REFERENCE_FIX):
            bw.add_topic(topic.name, topic.type, topic.qos)
        items = [(int(round(t_imu[k] * _NS)), 0, k) for k in range(len(t_imu))]
        items += [(e.stamp_ns, 1, k) for k, e in enumerate(epochs)]
        items += [(int(round(pos["t"][k] * _NS)), 2, k) for k in range(len(pos["t"]))]
        items.sort()
        for n, (t_ns, kind, k) in enumerate(items):
            if kind == 0:
                bw.write(C.IMU.name, t_ns, codec.imu_msg(_T, t_ns, C.IMU.frame_id, w[k], a[k],
                                                         WALK_IMU_GYRO_VAR, WALK_IMU_ACCEL_VAR))
            elif kind == 1:
                bw.write(C.GNSS_RAW.name, t_ns, raw_epoch_msg(epochs[k]))
            else:
                cov = _rtklib_cov_enu(*(pos[x][k] for x in ("sdn", "sde", "sdu", "sdne", "sdeu",
                                                           "sdun")))
                bw.write(C.REFERENCE_FIX.name, t_ns, codec.navsatfix_msg(
                    _T, t_ns, C.REFERENCE_FIX.frame_id, pos["lat"][k], pos["lon"][k],
                    h_ell[k], cov, 3, STATUS_GBAS, NAVSAT_SERVICE_GPS))
            if progress is not None and n % 500 == 0:
                progress(n, len(items))
        counts = dict(bw.counts)
    return ImportReport(Path(out), counts, notes)
