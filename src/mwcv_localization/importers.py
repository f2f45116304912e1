"""Importers: the two real GNSS/IMU recordings of /work/shared/data -> rosbag2 (MCAP) bags.

``mwcv import walk --out BAG`` and ``mwcv import comma --out BAG`` write, by the contract
(:mod:`mwcv_msgs_py.contract`): ``/imu/data`` (sensor_msgs/Imu, rad/s and specific force in
m/s^2 including gravity; orientation_covariance[0] = -1: no orientation is provided),
``/gps/fix`` (NavSatFix,
ellipsoidal altitude, ENU covariance from the receiver's sigmas when given),
``/gps/vel`` (TwistWithCovarianceStamped, ENU linear velocity), for comma2k19 the wheel speed
on ``/vehicle/speed`` (TwistWithCovarianceStamped, base_link forward speed) and the reference
trajectory on ``/reference/fix`` (NavSatFix; never read by the fusion).

Decisions (each also in the bag's ``custom_data``):

* **Time scale.** Header stamps are sensor time on the **GPS time scale**: nanoseconds since
  1970-01-01 counted without leap seconds (= UTC + 18 s for both recordings). The bag receive
  time equals the header stamp, so a replay is in sensor-time order.
* **Walk IMU.** Rows that repeat the previous row's six values are the same 100 Hz sample
  logged again (the logger polls every ~6 ms) and are dropped; the kept sample is stamped at
  its first appearance. Cut first/last lines are skipped. Time = tag start + (tick - tick of
  the first complete row) / 1000, which reproduces the source's ``imu_1730_sf.csv`` ``t``
  column, including its clock-drift scaling (IMU counter vs the host clock of the tag: the IMU
  span is scaled to the host span, 1 + 1.4e-4 here). Units: g -> m/s^2 with g0 = 9.80665,
  deg/s -> rad/s. Axes stay the **sensor frame**
  (``imu_link``); the mounting goes into ``params/walk.yaml`` (``imu_mounting_rpy_deg``).
* **Walk GNSS.** ``gnss_1730_sf.pos`` is both ``/gps/fix`` (+ ``/gps/vel``, with its sigmas and
  correlations as covariance) and ``/reference/fix``: the walk only scores outage bridging.
  Its ``height`` column is the **orthometric** height, not ellipsoidal as the data README says
  (it equals the receiver's NAV-PVT ``hMSL``, 21.4 m above NAV-PVT ``height``); the geoid
  separation ``height - hMSL`` of the matching NAV-PVT epoch from ``gnss_1730.ubx`` is added
  back. Q=1/2 (RTK fixed/float) -> status GBAS_FIX.
* **IMU covariances** (sensor_msgs/Imu: all zeros = "covariance unknown", element 0 = -1 =
  "this field is not provided"; the gyro and accelerometer *are* provided, so never -1). Walk:
  the TDK ICM-45686's data-sheet white noise (gyro 0.0038 deg/s/sqrt(Hz), accelerometer
  70 ug/sqrt(Hz), low-noise mode; also quoted in ``params/walk.yaml``) over the noise bandwidth
  of the 100 Hz samples (Nyquist, 50 Hz): per-axis sigma = density x sqrt(50 Hz) = 4.7e-4 rad/s
  and 4.9e-3 m/s^2 (:data:`WALK_IMU_GYRO_VAR`, :data:`WALK_IMU_ACCEL_VAR`). comma2k19: the
  dataset does not name the device's IMU part (a phone-class IMU in the comma EON), so there is
  no data sheet to take a number from: all zeros, "unknown", and the fusion's configured noise
  applies (a guessed part's figures would look like knowledge).
* **comma2k19 IMU.** Forward-right-down device axes -> FLU (y and z negated); the gyro is the
  device's bias-corrected ``gyro``. Boot time -> GPS time with the offset of
  ``global_pose/frame_times`` vs ``frame_gps_times`` (a pure offset, residual < 1e-9 s).
* **comma2k19 GNSS.** ``live_gnss_ublox``: altitude is ellipsoidal (within ~1 m of the
  reference); no sigmas -> covariance type 0 (unknown, the fusion's defaults apply). Each fix
  arrives ~20 ms before the raw measurement epoch (RXM-RAWX, ``raw_gnss_ublox``) labelled
  0.098 s *after* the fix's UTC timestamp, every epoch: the fix belongs to that measurement
  epoch, so it is stamped at its UTC label + 18 s leap seconds + the median label-to-epoch
  offset (with the bare label the fix lags the reference by ~2 m along track). Speed and
  bearing -> ``/gps/vel`` with horizontal variance 0 (unknown) and vertical -1 (not measured).
* **comma2k19 reference.** ``global_pose/frame_positions`` (ECEF, 20 Hz) -> geodetic.
* **comma2k19 wheel speed.** ``processed_log/CAN/speed`` (the mean of the four
  ``wheel_speed`` values, exactly: the forward speed of the wheels' centre) -> ``/vehicle/speed``
  (TwistWithCovarianceStamped in base_link, linear.x, variance 0 = unknown, other axes -1),
  stamped with the same boot -> GPS offset as the IMU (CAN receive time on the device clock;
  against the GNSS speed the best alignment is within 0.05 s of it, not corrected). Every
  ``COMMA_SPEED_EVERY``-th sample (83 Hz -> 21 Hz: the fusion uses 10 Hz by default, and the
  shipped bag stays small). Not calibrated: its scale (0.9 % below the GNSS speed on this
  drive) is the fusion's to estimate.
"""
from __future__ import annotations

import calendar
import json
import math
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mwcv_msgs_py import contract as C
from mwcv_msgs_py.bag import BagWriter

from mwcv_msgs_py import codec
from mwcv_msgs_py.codec import bag_types as _T
from .core import earth

from mwcv_msgs_py.units import NS_PER_S as _NS
from mwcv_msgs_py.geodesy import GPS_EPOCH_UNIX_S  # noqa: E402
LEAP_SECONDS_GPS_UTC = 18  # GPS - UTC since 2017-01-01 (both recordings are later)
REPO_ROOT = Path(__file__).resolve().parents[2]
WALK_DIR = "rtklibexplorer_walk_0827"
COMMA_DIR = "comma2k19_example_segment"
COMMA_SPEED_EVERY = 4  # keep every 4th CAN speed sample (83 -> 21 Hz)
# sensor_msgs/NavSatStatus values (one definition: mwcv_msgs_py.codec)
NAVSAT_SERVICE_GPS, NAVSAT_SERVICE_GLONASS = codec.SERVICE_GPS, codec.SERVICE_GLONASS
NAVSAT_SERVICE_GALILEO = codec.SERVICE_GALILEO
STATUS_FIX, STATUS_SBAS, STATUS_GBAS = codec.STATUS_FIX, codec.STATUS_SBAS_FIX, codec.STATUS_GBAS_FIX
# ICM-45686 data sheet (low-noise mode) white-noise densities, per axis, and the 100 Hz walk
# samples' noise bandwidth (Nyquist): per-sample variance = density^2 x bandwidth (module doc)
ICM45686_GYRO_DENSITY_RADPS = math.radians(0.0038)  # [rad/s/sqrt(Hz)]
ICM45686_ACCEL_DENSITY_MPS2 = 70e-6 * earth.G0_MPS2  # [m/s^2/sqrt(Hz)]
WALK_IMU_BANDWIDTH_HZ = 50.0
WALK_IMU_GYRO_VAR = ICM45686_GYRO_DENSITY_RADPS ** 2 * WALK_IMU_BANDWIDTH_HZ   # [(rad/s)^2]
WALK_IMU_ACCEL_VAR = ICM45686_ACCEL_DENSITY_MPS2 ** 2 * WALK_IMU_BANDWIDTH_HZ  # [(m/s^2)^2]
COMMA_IMU_VAR = 0.0  # IMU part not documented by comma2k19: covariance unknown (all zeros)


def default_data_dir() -> Path:
    """``<repo>/../shared/data`` (CI clones the repo beside ``shared/``), else /work/shared/data."""
    cand = REPO_ROOT.parent / "shared" / "data"
    return cand if cand.is_dir() else Path("/work/shared/data")


@dataclass
class ImportReport:
    out: Path
    counts: dict
    notes: dict


# ============================================================================ walk
def read_walk_imu(path: Path, tag_path: Path):
    """Parse ``imu_1730.csv`` + its RTKLIB time tag.

    Returns
    -------
    t_s : ndarray (N,)
        GPS time [s since 1970, GPS scale] of each kept (de-duplicated) sample.
    omega_radps, accel_mps2 : ndarray (N, 3)
        Sensor-frame rates and specific force.
    stats : dict
        rows, malformed (cut) lines, repeated rows dropped.
    """
    tag = tag_path.read_bytes()
    if len(tag) < 76 or not tag.startswith(b"TIMETAG"):
        raise ValueError(f"{tag_path}: not an RTKLIB time tag file")
    _tick_f, time_s = struct.unpack_from("<II", tag, 60)
    (frac,) = struct.unpack_from("<d", tag, 68)
    rows, bad = [], 0
    for line in path.read_text().splitlines():
        parts = line.strip().split(",")
        if len(parts) != 7:
            bad += 1
            continue
        try:
            rows.append([float(x) for x in parts])
        except ValueError:
            bad += 1
    if not rows:
        raise ValueError(f"{path}: no complete IMU rows")
    a = np.array(rows)
    keep = np.r_[True, np.any(a[1:, :6] != a[:-1, :6], axis=1)]
    u = a[keep]
    # The IMU counter drifts against the logging host's clock (whose ms ticks the tag pairs
    # carry): scale the IMU span to the host span of the log, as the source's _sf.csv does
    # (1.4e-4 here, 19 ms over the walk).
    scale = 1.0
    span_imu_ms = a[-1, 6] - a[0, 6]
    if len(tag) >= 84 and span_imu_ms > 0:
        n_pairs = (len(tag) - 76) // 8  # (uint32 tick_ms, uint32 file_pos) after the header
        last_host_ms = struct.unpack_from("<I", tag, 76 + 8 * (n_pairs - 1))[0]
        if 0.99 < last_host_ms / span_imu_ms < 1.01:
            scale = last_host_ms / span_imu_ms
    t = time_s + frac + (u[:, 6] - a[0, 6]) * scale / 1000.0
    return (t, np.radians(u[:, 3:6]), u[:, 0:3] * earth.G0_MPS2,
            {"rows": len(a), "malformed_lines": bad, "repeated_rows_dropped": int((~keep).sum()),
             "imu_clock_scale": scale})


def parse_ubx_navpvt(path: Path) -> dict[int, dict]:
    """UBX NAV-PVT messages of a u-blox stream, keyed by iTOW [ms]."""
    b = path.read_bytes()
    out: dict[int, dict] = {}
    i = 0
    while True:
        i = b.find(b"\xb5\x62", i)
        if i < 0 or i + 8 > len(b):
            break
        cls, mid, ln = struct.unpack_from("<BBH", b, i + 2)
        end = i + 6 + ln
        if end + 2 > len(b):
            break
        ck_a = ck_b = 0
        for x in b[i + 2:end]:
            ck_a = (ck_a + x) & 0xFF
            ck_b = (ck_b + ck_a) & 0xFF
        if (ck_a, ck_b) != (b[end], b[end + 1]):
            i += 1
            continue
        if (cls, mid) == (0x01, 0x07) and ln >= 92:
            f = struct.unpack_from("<IHBBBBBBIiBBBBiiiiIIiiiiiIIH", b, i + 6)
            out[f[0]] = {"numSV": f[13], "height_m": f[16] / 1e3, "hMSL_m": f[17] / 1e3,
                         "hAcc_m": f[18] / 1e3, "vAcc_m": f[19] / 1e3, "fixType": f[10]}
        i = end + 2
    return out


def read_rtklib_pos(path: Path) -> dict[str, np.ndarray]:
    """RTKLIB .pos (``%`` comments, GPST calendar time, lat/lon/height, Q, ns, sigmas, vel)."""
    t, vals = [], []
    for line in path.read_text().splitlines():
        if not line.strip() or line.startswith("%"):
            continue
        p = line.split()
        date, tod = p[0], p[1]
        y, mo, d = (int(x) for x in date.split("/"))
        hh, mm, ss = tod.split(":")
        # calendar arithmetic without leap seconds: GPST calendar time -> GPS-scale seconds
        t.append(calendar.timegm((y, mo, d, int(hh), int(mm), 0)) + float(ss))
        vals.append([float(x) for x in p[2:25]])
    v = np.array(vals)
    names = ["lat", "lon", "height", "Q", "ns", "sdn", "sde", "sdu", "sdne", "sdeu", "sdun",
             "age", "ratio", "vn", "ve", "vu", "sdvn", "sdve", "sdvu", "sdvne", "sdveu", "sdvun"]
    out = {n: v[:, k] for k, n in enumerate(names)}
    out["t"] = np.array(t)
    return out


def _rtklib_cov_enu(sd_n, sd_e, sd_u, sd_ne, sd_eu, sd_un) -> np.ndarray:
    """RTKLIB sigmas (cross terms are signed square roots) -> 3x3 ENU covariance."""
    def c(x):
        return math.copysign(x * x, x)
    return np.array([[sd_e**2, c(sd_ne), c(sd_eu)],
                     [c(sd_ne), sd_n**2, c(sd_un)],
                     [c(sd_eu), c(sd_un), sd_u**2]])


def walk_reference(d: Path):
    """The RTK ``.pos`` with the ellipsoidal height (NAV-PVT geoid separation), as
    ``mwcv import walk`` writes ``/reference/fix``: (pos dict, h_ell, median N)."""
    pos = read_rtklib_pos(d / "gnss_1730_sf.pos")
    pvt = parse_ubx_navpvt(d / "gnss_1730.ubx")
    # geoid separation from NAV-PVT at the same epoch (iTOW = GPS time of week [ms])
    # (the .pos prints epochs to the ms, e.g. .749, NAV-PVT iTOW is the rounded .750)
    tow_ms = ((pos["t"] - GPS_EPOCH_UNIX_S) % 604800.0) * 1000.0
    itow = np.array(sorted(pvt), dtype=float)
    N = np.full(len(tow_ms), np.nan)
    if len(itow):
        j = np.clip(np.searchsorted(itow, tow_ms), 1, len(itow) - 1)
        j = np.where(np.abs(itow[j - 1] - tow_ms) < np.abs(itow[j] - tow_ms), j - 1, j)
        for k, (jj, tm) in enumerate(zip(j, tow_ms)):
            if abs(itow[jj] - tm) <= 5.0:
                e = pvt[int(itow[jj])]
                N[k] = e["height_m"] - e["hMSL_m"]
    if np.all(np.isnan(N)):
        raise ValueError("no NAV-PVT epoch matches the .pos epochs: cannot recover the "
                         "ellipsoidal height")
    N = np.where(np.isnan(N), np.nanmedian(N), N)
    return pos, pos["height"] + N, float(np.median(N))


def import_walk(data_dir: Path, out: Path, progress=None) -> ImportReport:
    """Convert the rtklibexplorer walk into a bag (see the module docstring)."""
    d = Path(data_dir) / WALK_DIR
    for f in ("imu_1730.csv", "imu_1730.csv.tag", "gnss_1730_sf.pos", "gnss_1730.ubx"):
        if not (d / f).exists():
            raise FileNotFoundError(f"walk recording incomplete: {d / f} missing (--data-dir?)")
    t_imu, w, a, st = read_walk_imu(d / "imu_1730.csv", d / "imu_1730.csv.tag")
    pos, h_ell, N_median = walk_reference(d)
    notes = {
        "source": f"{d} (rtklibexplorer/GNSS_IMU, BSD-3)",
        "time_scale": "GPS time, ns since 1970-01-01 without leap seconds (UTC + 18 s)",
        "imu_frame": "raw sensor axes (imu_link); mounting roll/pitch/yaw [180, 0, -90] deg "
                     "(source) is applied by the fusion, see params/walk.yaml",
        "imu": st,
        "imu_covariance": f"ICM-45686 data sheet white noise (gyro 0.0038 deg/s/sqrt(Hz), accel 70 ug/sqrt(Hz)) "
                          f"x sqrt(50 Hz): variances {WALK_IMU_GYRO_VAR:.3g} (rad/s)^2, {WALK_IMU_ACCEL_VAR:.3g} (m/s^2)^2",
        "gps_fix": "gnss_1730_sf.pos (RTK); height converted orthometric -> ellipsoidal with "
                   f"NAV-PVT geoid separation (median {N_median:.3f} m)",
        "reference": "same .pos solution as /gps/fix (the walk scores outage bridging only)",
    }
    with BagWriter(out, custom_data={"mwcv_import": json.dumps(notes)}) as bw:
        for topic in (C.IMU, C.GPS_FIX, C.GPS_VEL, C.REFERENCE_FIX):
            bw.add_topic(topic.name, topic.type, topic.qos)
        items = []
        for k in range(len(t_imu)):
            items.append((int(round(t_imu[k] * _NS)), 0, k))
        for k in range(len(pos["t"])):
            items.append((int(round(pos["t"][k] * _NS)), 1, k))
        items.sort()
        svc = NAVSAT_SERVICE_GPS | NAVSAT_SERVICE_GALILEO
        for n, (t_ns, kind, k) in enumerate(items):
            if kind == 0:
                bw.write(C.IMU.name, t_ns, codec.imu_msg(_T, t_ns, C.IMU.frame_id, w[k], a[k],
                                                         WALK_IMU_GYRO_VAR, WALK_IMU_ACCEL_VAR))
            else:
                q = int(pos["Q"][k])
                status = {1: STATUS_GBAS, 2: STATUS_GBAS, 3: STATUS_SBAS, 4: STATUS_GBAS}.get(
                    q, STATUS_FIX)
                cov = _rtklib_cov_enu(*(pos[x][k] for x in ("sdn", "sde", "sdu", "sdne", "sdeu",
                                                           "sdun")))
                fix = codec.navsatfix_msg(_T, t_ns, C.GPS_FIX.frame_id, pos["lat"][k],
                                          pos["lon"][k], h_ell[k], cov, 3, status, svc)
                bw.write(C.GPS_FIX.name, t_ns, fix)
                ref = codec.navsatfix_msg(_T, t_ns, C.REFERENCE_FIX.frame_id, pos["lat"][k],
                                          pos["lon"][k], h_ell[k], cov, 3, status, svc)
                bw.write(C.REFERENCE_FIX.name, t_ns, ref)
                v = (pos["ve"][k], pos["vn"][k], pos["vu"][k])
                var = (pos["sdve"][k] ** 2, pos["sdvn"][k] ** 2, pos["sdvu"][k] ** 2)
                bw.write(C.GPS_VEL.name, t_ns,
                         codec.velocity_msg(_T, t_ns, C.GPS_VEL.frame_id, v, var))
            if progress is not None and n % 500 == 0:
                progress(n, len(items))
        counts = dict(bw.counts)
    return ImportReport(out, counts, notes)


# ============================================================================ comma2k19
def _comma_segment(data_dir: Path) -> Path:
    base = Path(data_dir) / COMMA_DIR
    segs = sorted(p for p in base.glob("*") if (p / "processed_log").is_dir()) if base.is_dir() \
        else []
    if not segs:
        raise FileNotFoundError(f"no comma2k19 segment under {base} (--data-dir?)")
    return segs[0]


def comma_time_offset_s(seg: Path) -> tuple[float, float]:
    """Offset GPS-seconds-since-1970 minus boot time [s], and the fit residual [s]."""
    ft = np.load(seg / "global_pose" / "frame_times")
    fg = np.load(seg / "global_pose" / "frame_gps_times")
    gps_s = GPS_EPOCH_UNIX_S + fg[:, 0] * 604800.0 + fg[:, 1]
    off = gps_s - ft
    return float(np.median(off)), float(np.max(np.abs(off - np.median(off))))


def comma_fix_epoch_offset_s(seg: Path) -> float:
    """Median (raw measurement epoch - live fix UTC label) [s] (module docstring).

    Pairs each live u-blox fix with the first raw measurement epoch that arrives after it
    (they are output together per epoch) and compares their GPS times.
    """
    g = np.load(seg / "processed_log" / "GNSS" / "live_gnss_ublox" / "value")
    gt = np.load(seg / "processed_log" / "GNSS" / "live_gnss_ublox" / "t")
    r = np.load(seg / "processed_log" / "GNSS" / "raw_gnss_ublox" / "value")
    rt = np.load(seg / "processed_log" / "GNSS" / "raw_gnss_ublox" / "t")
    label = g[:, 3] / 1000.0 + LEAP_SECONDS_GPS_UTC  # GPS-scale seconds since 1970
    tow, idx = np.unique(r[:, 2], return_index=True)
    epoch = GPS_EPOCH_UNIX_S + r[idx, 1] * 604800.0 + tow
    arr = rt[idx]
    j = np.searchsorted(arr, gt)
    ok = j < len(arr)
    return float(np.median(epoch[j[ok]] - label[ok]))


def import_comma(data_dir: Path, out: Path, progress=None) -> ImportReport:
    """Convert the comma2k19 example segment into a bag (see the module docstring)."""
    seg = _comma_segment(data_dir)
    L = lambda *p: np.load(seg.joinpath(*p))  # noqa: E731
    off, resid = comma_time_offset_s(seg)
    if resid > 1e-3:
        raise ValueError(f"comma2k19 boot->GPS time is not a pure offset (residual {resid} s)")
    ta, acc = L("processed_log", "IMU", "accelerometer", "t"), L("processed_log", "IMU",
                                                                "accelerometer", "value")
    tg, gyr = L("processed_log", "IMU", "gyro", "t"), L("processed_log", "IMU", "gyro", "value")
    if len(tg) != len(ta) or np.max(np.abs(tg - ta)) > 1e-6:
        gyr = np.stack([np.interp(ta, tg, gyr[:, i]) for i in range(3)], axis=1)
    frd_to_flu = np.array([1.0, -1.0, -1.0])
    acc_flu, gyr_flu = acc * frd_to_flu, gyr * frd_to_flu
    t_imu = ta + off
    g = L("processed_log", "GNSS", "live_gnss_ublox", "value")
    epoch_off = comma_fix_epoch_offset_s(seg)
    t_fix = g[:, 3] / 1000.0 + LEAP_SECONDS_GPS_UTC + epoch_off
    fp = L("global_pose", "frame_positions")
    fg = L("global_pose", "frame_gps_times")
    t_ref = GPS_EPOCH_UNIX_S + fg[:, 0] * 604800.0 + fg[:, 1]
    rlat, rlon, rh = earth.ecef_to_geodetic(fp)
    t_spd = L("processed_log", "CAN", "speed", "t")[::COMMA_SPEED_EVERY] + off
    spd = L("processed_log", "CAN", "speed", "value").reshape(-1)[::COMMA_SPEED_EVERY]
    notes = {
        "source": f"{seg} (commaai/comma2k19, MIT)",
        "time_scale": "GPS time, ns since 1970-01-01 without leap seconds (UTC + 18 s)",
        "boot_to_gps_offset_s": off,
        "imu_covariance": "all zeros = unknown (the dataset does not name the IMU part)",
        "imu_frame": "forward-right-down device axes converted to FLU (y, z negated); "
                     "bias-corrected gyro",
        "gps_fix": "live_gnss_ublox, ellipsoidal altitude, covariance unknown (type 0); stamped "
                   f"at UTC label + {LEAP_SECONDS_GPS_UTC} s + measurement-epoch offset "
                   f"{epoch_off:.4f} s",
        "gps_vel": "speed + bearing, horizontal variance 0 = unknown, vertical -1 = not measured",
        "reference": "global_pose/frame_positions (ECEF) at frame_gps_times",
        "vehicle_speed": f"CAN/speed (mean of the four wheel speeds), every {COMMA_SPEED_EVERY}th "
                         "sample, boot time + the IMU's offset, variance 0 = unknown, scale not "
                         "calibrated",
    }
    with BagWriter(out, custom_data={"mwcv_import": json.dumps(notes)}) as bw:
        for topic in (C.IMU, C.GPS_FIX, C.GPS_VEL, C.REFERENCE_FIX, C.VEHICLE_SPEED):
            bw.add_topic(topic.name, topic.type, topic.qos)
        items = [(int(round(t * _NS)), 0, k) for k, t in enumerate(t_imu)]
        items += [(int(round(t * _NS)), 1, k) for k, t in enumerate(t_fix)]
        items += [(int(round(t * _NS)), 2, k) for k, t in enumerate(t_ref)]
        items += [(int(round(t * _NS)), 3, k) for k, t in enumerate(t_spd)]
        items.sort()
        svc = NAVSAT_SERVICE_GPS | NAVSAT_SERVICE_GLONASS
        for n, (t_ns, kind, k) in enumerate(items):
            if kind == 0:
                bw.write(C.IMU.name, t_ns, codec.imu_msg(_T, t_ns, C.IMU.frame_id, gyr_flu[k],
                                                         acc_flu[k], COMMA_IMU_VAR, COMMA_IMU_VAR))
            elif kind == 1:
                lat, lon, alt, speed, _, bearing = g[k, 0], g[k, 1], g[k, 4], g[k, 2], g[k, 3], \
                    g[k, 5]
                bw.write(C.GPS_FIX.name, t_ns, codec.navsatfix_msg(
                    _T, t_ns, C.GPS_FIX.frame_id, lat, lon, alt, None, 0, STATUS_FIX, svc))
                b = math.radians(bearing)
                v = (speed * math.sin(b), speed * math.cos(b), 0.0)
                bw.write(C.GPS_VEL.name, t_ns, codec.velocity_msg(_T, t_ns, C.GPS_VEL.frame_id, v,
                                                                   (0.0, 0.0, -1.0)))
            elif kind == 3:
                bw.write(C.VEHICLE_SPEED.name, t_ns, codec.speed_msg(
                    _T, t_ns, C.VEHICLE_SPEED.frame_id, spd[k], 0.0))
            else:
                bw.write(C.REFERENCE_FIX.name, t_ns, codec.navsatfix_msg(
                    _T, t_ns, C.REFERENCE_FIX.frame_id, math.degrees(rlat[k]),
                    math.degrees(rlon[k]), rh[k], None, 0, STATUS_GBAS, svc))
            if progress is not None and n % 500 == 0:
                progress(n, len(items))
        counts = dict(bw.counts)
    return ImportReport(out, counts, notes)
