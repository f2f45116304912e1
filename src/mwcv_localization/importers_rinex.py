"""``mwcv import walk-raw --out BAG``: the rtklibexplorer walk's raw GNSS observations
(RINEX 3, converted from the receiver's UBX stream by RTKLIB convbin) as ``/gnss/raw`` epochs,
with the IMU and the RTK reference, for the tightly coupled filter.

Bag topics (contract): ``/imu/data`` (as ``mwcv import walk``), ``/gnss/raw``
(``mwcv_msgs/msg/GnssRawEpoch``, one per RINEX epoch, 4 Hz) and ``/reference/fix`` (the RTK
``.pos`` solution, ellipsoidal height as ``mwcv import walk``). No ``/gps/fix``: fuse this bag
with ``mwcv fuse --mode loose_raw|tight|switching``.

Decisions (also in the bag's ``custom_data`` ``mwcv_import``):

* **Reader.** georinex (pinned) reads ``walk.obs`` / ``walk.nav``. Only GPS: the navigation
  file has ephemerides for G10, G23, G27, G32 alone (the real four-satellite case); other
  satellites of the observation file have no orbit and are left out.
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
import warnings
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


def _load_rinex(obs_path: Path, nav_path: Path):
    import georinex as gr

    with warnings.catch_warnings():  # georinex 1.16 vs xarray 2026: FutureWarnings only
        warnings.simplefilter("ignore", FutureWarning)
        obs = gr.load(obs_path, use="G", meas=["C1C", "D1C", "S1C", "C2L"])
        nav = gr.load(nav_path, use="G")
    return obs, nav


def ephemerides(nav) -> dict[int, list[SAT.Ephemeris]]:
    """All GPS records of a georinex navigation dataset, by PRN."""
    out: dict[int, list[SAT.Ephemeris]] = {}
    for sv in nav.sv.values:
        prn = int(str(sv)[1:])
        for ti, t in enumerate(nav.time.values):
            r = nav.sel(sv=sv).isel(time=ti)
            if not np.isfinite(float(r.sqrtA)):
                continue
            toc = float((np.datetime64(t, "us") - _GPS0) / np.timedelta64(1, "s"))
            out.setdefault(prn, []).append(SAT.Ephemeris(
                prn, int(r.GPSWeek), float(r.Toe), toc, float(r.SVclockBias),
                float(r.SVclockDrift), float(r.SVclockDriftRate), float(r.Crs),
                float(r.DeltaN), float(r.M0), float(r.Cuc), float(r.Eccentricity),
                float(r.Cus), float(r.sqrtA), float(r.Cic), float(r.Omega0), float(r.Cis),
                float(r.Io), float(r.Crc), float(r.omega), float(r.OmegaDot), float(r.IDOT),
                float(r.TGD), int(r.health), int(r.IODE), float(r.FitIntvl)))
    return out


def _pick(ephs: list[SAT.Ephemeris], t_gps_s: float) -> SAT.Ephemeris | None:
    ok = [e for e in ephs if e.health == 0
          and abs(t_gps_s - e.toe_gps_s) <= 0.5 * max(e.fit_interval_h, 4.0) * 3600.0 + 1.0]
    return min(ok, key=lambda e: abs(t_gps_s - e.toe_gps_s)) if ok else None


def raw_epochs_from_rinex(obs, nav, iono: str = "dual-frequency") -> tuple[list[RawEpoch], dict]:
    """Every observation epoch with at least one GPS satellite that has an ephemeris."""
    ephs = ephemerides(nav)
    t_gps = (obs.time.values.astype("datetime64[us]") - _GPS0) / np.timedelta64(1, "s")
    svs = [int(str(s)[1:]) for s in obs.sv.values]
    C1, D1, S1 = obs.C1C.values, obs.D1C.values, obs.S1C.values
    C2 = obs.C2L.values if "C2L" in obs else np.full_like(C1, np.nan)
    i_df = {}
    if iono == "dual-frequency":
        with np.errstate(all="ignore"):
            for k, prn in enumerate(svs):
                d = (C2[:, k] - C1[:, k]) / (SAT.GAMMA_L1L2 - 1.0)
                if np.sum(np.isfinite(d)) >= 10:
                    i_df[prn] = float(np.nanmedian(d))
    r_approx = np.asarray(obs.attrs.get("position", [0.0, 0.0, 0.0]), dtype=float)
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
    obs, nav = _load_rinex(d / "rinex_from_ubx" / "walk.obs", d / "rinex_from_ubx" / "walk.nav")
    epochs, rstats = raw_epochs_from_rinex(obs, nav, iono)
    notes = {
        "source": f"{d} (rtklibexplorer/GNSS_IMU, BSD-3)",
        "time_scale": "GPS time, ns since 1970-01-01 without leap seconds (UTC + 18 s)",
        "imu_frame": "raw sensor axes (imu_link), as mwcv import walk (params/walk.yaml)",
        "imu": st,
        "gnss_raw": "RINEX 3 walk.obs/.nav (georinex); GPS with broadcast ephemeris only; "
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
