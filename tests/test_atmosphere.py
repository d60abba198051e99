"""Exponential atmosphere (Vallado 2013, Table 8-4) and co-rotating drag, against the table and
hand arithmetic."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from formfly.constants import MU_EARTH, R_EARTH
from formfly.core.atmosphere import (
    OMEGA_EARTH,
    VALLADO_EXPONENTIAL_TABLE,
    drag_acceleration,
    exponential_density,
)

# Vallado (2013) Table 8-4, typed again from the book: h0 (km), ρ0 (kg/m³), H (km).
TABLE_8_4 = [
    (0, 1.225, 7.249),
    (25, 3.899e-2, 6.349),
    (30, 1.774e-2, 6.682),
    (40, 3.972e-3, 7.554),
    (50, 1.057e-3, 8.382),
    (60, 3.206e-4, 7.714),
    (70, 8.770e-5, 6.549),
    (80, 1.905e-5, 5.799),
    (90, 3.396e-6, 5.382),
    (100, 5.297e-7, 5.877),
    (110, 9.661e-8, 7.263),
    (120, 2.438e-8, 9.473),
    (130, 8.484e-9, 12.636),
    (140, 3.845e-9, 16.149),
    (150, 2.070e-9, 22.523),
    (180, 5.464e-10, 29.740),
    (200, 2.789e-10, 37.105),
    (250, 7.248e-11, 45.546),
    (300, 2.418e-11, 53.628),
    (350, 9.518e-12, 53.298),
    (400, 3.725e-12, 58.515),
    (450, 1.585e-12, 60.828),
    (500, 6.967e-13, 63.822),
    (600, 1.454e-13, 71.835),
    (700, 3.614e-14, 88.667),
    (800, 1.170e-14, 124.64),
    (900, 5.245e-15, 181.05),
    (1000, 3.019e-15, 268.00),
]
BASE_M = np.array([row[0] for row in TABLE_8_4]) * 1e3


def test_table_is_vallado_table_8_4():
    assert np.array_equal(VALLADO_EXPONENTIAL_TABLE, np.array(TABLE_8_4, dtype=float))


def test_density_equals_table_at_base_altitudes():
    assert np.array_equal(exponential_density(BASE_M), [row[1] for row in TABLE_8_4])


def test_density_follows_each_layer_exponential():
    """Mid-layer: ρ0 exp(−(h − h0)/H) of that layer; above 1000 km the 1000-km row."""
    for (h0, rho0, H), h1 in zip(TABLE_8_4, [*BASE_M[1:] / 1e3, 1500.0], strict=True):
        h = 0.5 * (h0 + h1)
        # (the same exponential, its argument |x| ≤ 1.9 formed in metres there, in km here: x ·
        # 3u and an exp's ulp or two, ~1e-15; a wrong layer's row is off by percents)
        assert exponential_density(h * 1e3) == pytest.approx(rho0 * np.exp(-(h - h0) / H), 1e-14)
    assert exponential_density(1500e3) == pytest.approx(3.019e-15 * np.exp(-500 / 268.0), 1e-14)


def test_density_is_nearly_continuous_at_base_altitudes():
    """The layer below, run up to the next base altitude, lands on that row's ρ0: within 0.14 %
    at 25 km and 0.01 % at every other base altitude."""
    below = exponential_density(BASE_M[1:] - 1e-6)  # 1 µm below: the lower layer
    at = exponential_density(BASE_M[1:])
    jump = np.abs(below / at - 1.0)
    assert jump[0] < 1.4e-3  # 25 km: measured 1.36e-3
    assert np.max(jump[1:]) < 1.0e-4  # measured 9.6e-5 (at 80 km)


def test_density_decreases_monotonically():
    h = np.linspace(0.0, 1500e3, 150_001)  # 10-m steps, across every layer boundary
    assert np.all(np.diff(exponential_density(h)) < 0.0)


@given(st.floats(0.0, 2000e3), st.floats(1.0, 10e3))
def test_density_decreases_between_any_two_altitudes(h, dh):
    assert exponential_density(h + dh) < exponential_density(h)


def test_density_broadcasts():
    h = np.array([[100e3, 500e3, 800e3], [0.0, 25e3, 1000e3]])
    rho = exponential_density(h)
    assert rho.shape == (2, 3)
    assert rho[0, 1] == 6.967e-13 and rho[1, 2] == 3.019e-15


def circular_state(altitude_m, inclination, u):
    """ECI state on a circular orbit of the given inclination (RAAN 0), argument of latitude u."""
    a = R_EARTH + altitude_m
    v = np.sqrt(MU_EARTH / a)
    p = np.array([np.cos(u), np.cos(inclination) * np.sin(u), np.sin(inclination) * np.sin(u)])
    q = np.array([-np.sin(u), np.cos(inclination) * np.cos(u), np.sin(inclination) * np.cos(u)])
    return a * p, v * q


def test_drag_at_500_km_has_the_textbook_magnitude():
    """Equatorial prograde circular orbit at 500 km, B = 0.01 m²/kg: |a| = ½ ρ B v_rel² with
    ρ = 6.967e-13 kg/m³, v = √(μ/r) = 7612.60 m/s and v_rel = v − ω r = 7111.04 m/s, so
    |a| = 0.5 · 6.967e-13 · 0.01 · 7111.04² = 1.7615e-7 m/s² (2.0187e-7 without co-rotation)."""
    r, v = circular_state(500e3, 0.0, 0.3)
    a = drag_acceleration(r, v, 0.01)
    assert np.linalg.norm(a) == pytest.approx(1.7615e-7, rel=1e-4)
    a_still = drag_acceleration(r, v, 0.01, omega_earth=0.0)
    assert np.linalg.norm(a_still) == pytest.approx(2.0187e-7, rel=1e-4)
    # the order of magnitude, independent of the details: ρ v² B / 2 ~ 2e-7 m/s²
    assert 1e-7 < np.linalg.norm(a) < 3e-7


def test_drag_hand_computed_value():
    """r = (R_E + 400 km) x̂ = 6 778 137 m x̂, v = (100, 7000, 200) m/s, B = 0.02 m²/kg, by hand:
    ω × r = (0, 7.292115e-5 · 6 778 137, 0) = (0, 494.2695, 0) m/s,
    v_rel = (100, 6505.7305, 200) m/s, |v_rel| = 6509.5721 m/s, ρ(400 km) = 3.725e-12 kg/m³,
    a = −½ ρ B |v_rel| v_rel = −2.42482e-10 · (100, 6505.7305, 200)
      = (−2.42482e-8, −1.577520e-6, −4.84963e-8) m/s²."""
    a = drag_acceleration([R_EARTH + 400e3, 0.0, 0.0], [100.0, 7000.0, 200.0], 0.02)
    np.testing.assert_allclose(a, [-2.42482e-8, -1.577520e-6, -4.84963e-8], rtol=1e-5)


@given(
    st.floats(150e3, 1000e3),
    st.floats(0.0, np.pi),
    st.floats(0.0, 2.0 * np.pi),
    st.floats(1e-3, 0.1),
)
def test_drag_opposes_the_velocity_relative_to_the_atmosphere(h, inc, u, b):
    r, v = circular_state(h, inc, u)
    a = drag_acceleration(r, v, b)
    v_rel = v - np.cross([0.0, 0.0, OMEGA_EARTH], r)
    cos = a @ v_rel / (np.linalg.norm(a) * np.linalg.norm(v_rel))
    assert cos == pytest.approx(-1.0, abs=1e-12)  # (a is −c v_rel: a few eps off −1)
    # rel 2e-4: an altitude on a base altitude may round into the layer below (see the
    # continuity test); elsewhere the agreement is to round-off
    rho = exponential_density(np.linalg.norm(r) - R_EARTH)
    assert np.linalg.norm(a) == pytest.approx(0.5 * rho * b * (v_rel @ v_rel), rel=2e-4)


def test_corotation_vanishes_over_the_pole():
    """At the pole ω × r = 0: the relative velocity is the inertial one, so the drag equals that
    of an atmosphere at rest."""
    r = np.array([0.0, 0.0, R_EARTH + 500e3])  # over the north pole, polar orbit
    v = np.array([-7612.6, 30.0, 0.0])
    a = drag_acceleration(r, v, 0.01)
    np.testing.assert_array_equal(a, drag_acceleration(r, v, 0.01, omega_earth=0.0))
    # (ω × r = 0 exactly there, the base altitude's ρ0 exactly: four roundings of one product)
    np.testing.assert_allclose(a, -0.5 * 6.967e-13 * 0.01 * np.linalg.norm(v) * v, rtol=1e-14)


def test_corotation_on_the_equator_reduces_prograde_and_increases_retrograde_drag():
    r, v = circular_state(500e3, 0.0, 1.0)
    prograde = np.linalg.norm(drag_acceleration(r, v, 0.01))
    retrograde = np.linalg.norm(drag_acceleration(r, -v, 0.01))
    still = np.linalg.norm(drag_acceleration(r, v, 0.01, omega_earth=0.0))
    w_r = OMEGA_EARTH * np.linalg.norm(r)
    v_n = np.linalg.norm(v)
    # (a ratio of norms of the same formula: a few eps; co-rotation ignored is 13 % off)
    assert prograde / still == pytest.approx(((v_n - w_r) / v_n) ** 2, rel=1e-12)
    assert retrograde / still == pytest.approx(((v_n + w_r) / v_n) ** 2, rel=1e-12)


def test_drag_broadcasts_over_leading_dimensions():
    states = [circular_state(h, 1.0, u) for h in (300e3, 500e3, 700e3) for u in (0.0, 2.0)]
    r = np.array([s[0] for s in states]).reshape(3, 2, 3)
    v = np.array([s[1] for s in states]).reshape(3, 2, 3)
    b = np.array([0.01, 0.02])  # broadcasts against (3, 2)
    a = drag_acceleration(r, v, b)
    assert a.shape == (3, 2, 3)
    # one state takes the plant's scalar path (math.exp, math.sqrt) and the batch numpy's
    # (np.exp is SIMD on AVX-512: 1 ulp off math.exp on 5 % of arguments here): each side's
    # ulp or two in exp and sqrt and four products, 16 eps in all; a wrong B or state is O(1)
    for i in range(3):
        for j in range(2):
            one = drag_acceleration(r[i, j], v[i, j], b[j])
            np.testing.assert_allclose(a[i, j], one, rtol=16 * np.finfo(float).eps, atol=0)
