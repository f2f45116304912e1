"""WGS-84 geodesy and GPS time of the simulated world, against independent formulas."""
import math

import numpy as np
import pytest

from mwcv_msgs_py import geodesy as G

A, INV_F = 6378137.0, 298.257223563
B = A * (1 - 1 / INV_F)


def _surface_point(lat, lon):
    """Independent: point of the ellipse by the reduced latitude beta, tan(beta) = b/a tan(lat)."""
    beta = math.atan2(B * math.sin(lat), A * math.cos(lat))
    p, z = A * math.cos(beta), B * math.sin(beta)
    return np.array([p * math.cos(lon), p * math.sin(lon), z])


def _normal(r):
    """Independent: outward ellipsoid normal from the gradient of x^2/a^2 + y^2/a^2 + z^2/b^2."""
    n = np.array([r[0] / A**2, r[1] / A**2, r[2] / B**2])
    return n / np.linalg.norm(n)


def test_geodetic_to_ecef_matches_reduced_latitude_construction():
    assert np.allclose(G.geodetic_to_ecef(0.0, 0.0, 0.0), [A, 0, 0], atol=1e-9)
    assert np.allclose(G.geodetic_to_ecef(math.pi / 2, 0.3, 0.0), [0, 0, B], atol=1e-6)
    rng = np.random.default_rng(0)
    for _ in range(50):
        lat, lon, h = rng.uniform(-1.5, 1.5), rng.uniform(-math.pi, math.pi), rng.uniform(-500, 2e4)
        s = _surface_point(lat, lon)
        expect = s + h * _normal(s)
        assert np.allclose(G.geodetic_to_ecef(lat, lon, h), expect, atol=1e-6)


def test_ecef_to_geodetic_inverts_and_recovers_height_along_the_normal():
    rng = np.random.default_rng(1)
    for _ in range(200):
        lat, lon, h = rng.uniform(-1.57, 1.57), rng.uniform(-math.pi, math.pi), rng.uniform(-1000, 1e5)
        s = _surface_point(lat, lon)
        n = _normal(s)
        la, lo, hh = G.ecef_to_geodetic(s + h * n)
        assert abs(la - math.asin(n[2])) < 1e-11 and abs(math.remainder(lo - lon, 2 * math.pi)) < 1e-12
        assert abs(hh - h) < 1e-5


def test_ecef_to_geodetic_one_point_equals_the_array_path():
    """One point takes a math-only path (the simulated IMU's 100 Hz call); an array of points the
    numpy one: both give the same latitude, longitude and height, on the polar axis too."""
    rng = np.random.default_rng(2)
    pts = [s + h * _normal(s) for s, h in ((_surface_point(rng.uniform(-1.57, 1.57), rng.uniform(-math.pi, math.pi)),
                                            rng.uniform(-1000, 1e5)) for _ in range(100))]
    pts += [np.array([0.0, 0.0, B + 10.0]), np.array([0.0, 0.0, -B - 3.0]), np.array([A, 0.0, 0.0])]
    la, lo, hh = G.ecef_to_geodetic(np.array(pts))
    for i, r in enumerate(pts):
        one = G.ecef_to_geodetic(r)
        assert all(isinstance(v, np.float64) for v in one)
        assert abs(one[0] - la[i]) < 1e-13 and abs(one[1] - lo[i]) < 1e-13 and abs(one[2] - hh[i]) < 1e-7


def test_enu_rotation_rows_are_east_north_up():
    lat, lon = math.radians(43.9455), math.radians(-78.8964)
    R = G.rot_ecef_to_enu(lat, lon)
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-14) and np.isclose(np.linalg.det(R), 1.0)
    s = _surface_point(lat, lon)
    assert np.allclose(R[2], _normal(s), atol=1e-12)  # up = ellipsoid normal
    d = 1e-6  # east/north: directions of increasing longitude/latitude on the surface
    e = _surface_point(lat, lon + d) - _surface_point(lat, lon - d)
    nn = _surface_point(lat + d, lon) - _surface_point(lat - d, lon)
    assert np.allclose(R[0], e / np.linalg.norm(e), atol=1e-8)
    assert np.allclose(R[1], nn / np.linalg.norm(nn), atol=1e-8)


def test_normal_gravity_published_values_and_free_air_gradient():
    # WGS-84 (NIMA TR8350.2): equator and pole values; in between Somigliana's closed form
    # with the published k = 0.00193185265241 and e^2 = 0.00669437999013
    assert math.isclose(G.normal_gravity(0.0, 0.0), 9.7803253359, abs_tol=1e-10)
    assert math.isclose(G.normal_gravity(math.pi / 2, 0.0), 9.8321849378, abs_tol=1e-9)
    for lat in (0.3, math.pi / 4, 1.2):
        s2 = math.sin(lat) ** 2
        expect = 9.7803253359 * (1 + 0.00193185265241 * s2) / math.sqrt(1 - 0.00669437999013 * s2)
        assert math.isclose(G.normal_gravity(lat, 0.0), expect, abs_tol=1e-9)
    dg = G.normal_gravity(math.pi / 4, 1000.0) - G.normal_gravity(math.pi / 4, 0.0)
    assert -3.10e-3 < dg < -3.07e-3  # free-air gradient 0.3086 mGal/m


def test_map_is_the_tangent_plane_at_the_datum():
    d = G.Datum(43.9455, -78.8964, 84.0)
    assert np.allclose(d.map_to_ecef([0, 0, 0]), d.origin_ecef)
    p = np.array([12.3, -45.6, 7.8])
    assert np.allclose(d.ecef_to_map(d.map_to_ecef(p)), p, atol=1e-8)
    # 100 m north along the plane: latitude grows by 100 / (M + h), M the meridian radius
    lat, _, _ = G.ecef_to_geodetic(d.map_to_ecef([0.0, 100.0, 0.0]))
    e2 = (2 - 1 / INV_F) / INV_F
    M = A * (1 - e2) / (1 - e2 * math.sin(d.lat_rad) ** 2) ** 1.5
    assert abs((lat - d.lat_rad) * (M + d.alt_m) - 100.0) < 1e-4


def test_datum_and_gps_epoch_reject_out_of_range_values():
    with pytest.raises(ValueError, match="lat_deg"):
        G.Datum(91.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="lon_deg"):
        G.Datum(0.0, 181.0, 0.0)
    with pytest.raises(ValueError, match="tow_s"):
        G.GpsEpoch(1987, 604800.0)


def test_gps_time_rolls_over_the_week_and_differences_exactly():
    e = G.GpsEpoch(1987, 604799.5)
    assert e.week_tow(0.25) == (1987, 604799.75)
    w, tow = e.week_tow(1.0)
    assert w == 1988 and abs(tow - 0.5) < 1e-6
    assert e.since(1987, 589824.0, 10.0) == pytest.approx(604799.5 - 589824.0 + 10.0, abs=1e-12)
    assert G.GpsEpoch(1988, 1.0).since(1987, 604799.0) == pytest.approx(2.0, abs=1e-12)
