"""Orbit geometry against Basilisk's orbitalMotion and against its own inverses
(docs/guide.md, "Conventions")."""

import numpy as np
from Basilisk.utilities import orbitalMotion
from hypothesis import given
from hypothesis import strategies as st

from formfly.constants import MU_EARTH, R_EARTH
from formfly.core import orbit

angle = st.floats(0.0, 2.0 * np.pi, allow_nan=False)


@st.composite
def elliptic_elements(draw):
    """Elliptic orbits with perigee above the Earth's surface, LEO to beyond GEO."""
    e = draw(st.floats(0.0, 0.9))
    rp = draw(st.floats(R_EARTH + 150e3, 45_000e3))
    return rp / (1.0 - e), e, draw(st.floats(0.0, np.pi)), draw(angle), draw(angle), draw(angle)


@given(elliptic_elements())
def test_elements_to_rv_matches_basilisk(el):
    a, e, i, raan, argp, nu = el
    oe = orbitalMotion.ClassicElements()
    oe.a, oe.e, oe.i, oe.Omega, oe.omega, oe.f = a, e, i, raan, argp, nu
    r_ref, v_ref = orbitalMotion.elem2rv(MU_EARTH, oe)
    r, v = orbit.elements_to_rv(MU_EARTH, a, e, i, raan, argp, nu)
    assert np.max(np.abs(r - np.asarray(r_ref))) < 1e-3  # 1 mm
    assert np.max(np.abs(v - np.asarray(v_ref))) < 1e-6  # 1 µm/s


@given(elliptic_elements())
def test_rv_elements_round_trip_closes(el):
    r, v = orbit.elements_to_rv(MU_EARTH, *el)
    back = orbit.rv_to_elements(MU_EARTH, r, v)
    r2, v2 = orbit.elements_to_rv(MU_EARTH, *back)
    assert np.max(np.abs(r2 - r)) < 1e-3
    assert np.max(np.abs(v2 - v)) < 1e-6
    assert abs(back[0] - el[0]) < 1e-6 * el[0]
    # (e from v × h / μ − r̂, terms of order one: a few eps; a wrong element is O(e) off)
    assert abs(back[1] - el[1]) < 1e-9


@given(elliptic_elements())
def test_rv_to_elements_matches_basilisk(el):
    r, v = orbit.elements_to_rv(MU_EARTH, *el)
    ref = orbitalMotion.rv2elem(MU_EARTH, r, v)
    a, e, i, *_ = orbit.rv_to_elements(MU_EARTH, r, v)
    assert abs(a - ref.a) < 1e-6 * a
    assert abs(e - ref.e) < 1e-9  # (two codes of one formula: a few eps of order-one terms)
    assert abs(i - ref.i) < 1e-9


@given(st.floats(-50.0, 50.0), st.floats(0.0, 0.95))
def test_kepler_equation_solved(m, e):
    E = orbit.mean_to_eccentric(m, e)
    # (|E| ≤ 51: the residual itself rounds to ~4 eps × 51 ≈ 5e-14; an unconverged Newton
    # step leaves 1e-6 and up)
    assert abs(E - e * np.sin(E) - m) < 1e-12
    nu = orbit.mean_to_true(m, e)
    # (round trip through ν: dν/dM ≤ 125 at e = 0.95 amplifies ν's rounding, then dM/dν undoes
    # it: ~1e-13 on |M| ≤ 50)
    assert abs(orbit.true_to_mean(nu, e) - m) < 1e-9


def test_kepler_propagation_is_vectorized_and_two_body(paper_formation):
    """States at 10⁴ times satisfy the energy and angular-momentum integrals of two-body motion."""
    chief = paper_formation.chief
    t = np.linspace(0.0, 3.0 * chief.period_s, 10_000)
    r, v = chief.state(t)
    assert r.shape == v.shape == (10_000, 3)
    energy = 0.5 * np.sum(v * v, axis=1) - MU_EARTH / np.linalg.norm(r, axis=1)
    h = np.cross(r, v)
    # (closed-form states: the integrals round to a few eps of |v|² and μ/|r|, 1e-15; a wrong
    # anomaly or period drifts them by the orbit's eccentricity)
    assert np.ptp(energy) < 1e-10 * abs(energy[0])
    assert np.max(np.abs(h - h[0])) < 1e-10 * np.linalg.norm(h[0])
    assert np.allclose(r[0], chief.state(chief.period_s)[0], atol=1e-4)


def test_chief_geometry_is_consistent(paper_formation, eccentric_formation):
    """R, ω_o from the true anomaly agree with |h|/R² from the ECI state; ω̇_o with a finite
    difference of ω_o; the RM frame is right-handed with x radial and z along h."""
    for formation in (paper_formation, eccentric_formation):
        t = np.linspace(0.0, formation.chief.period_s, 37)
        cs = formation.chief_state(t)
        for k, tk in enumerate(t):
            R, w, wd = formation.chief.radial(float(tk))
            assert abs(R - cs.R[k]) < 1e-6
            # (ω_o ≈ 1.1e-3 rad/s by two formulas: 1e-15 is 1e-12 of it; ω̇_o = −2 ω_o Ṙ / R with
            # Ṙ = r·v / R, whose rounding eps |r||v| gives ~5e-19 rad/s²; wrong terms are 1e-9)
            assert abs(w - cs.omega_o[k]) < 1e-15
            assert abs(wd - cs.omega_o_dot[k]) < 1e-17
            h = 0.5
            fd = (formation.chief.radial(tk + h)[1] - formation.chief.radial(tk - h)[1]) / (2 * h)
            assert abs(fd - wd) < 1e-6 * abs(cs.omega_o[k]) / formation.chief.period_s
        C = cs.rm_matrix
        assert np.allclose(np.einsum("nij,nkj->nik", C, C), np.eye(3), atol=1e-14)  # (few eps)
        assert np.allclose(np.linalg.det(C), 1.0)
        assert np.allclose(C[:, 0], cs.r_eci / cs.R[:, None])
        assert np.allclose(
            np.einsum("ni,ni->n", C[:, 2], np.cross(cs.r_eci, cs.v_eci)),
            np.linalg.norm(np.cross(cs.r_eci, cs.v_eci), axis=1),
        )


@given(st.lists(st.floats(-2e3, 2e3), min_size=6, max_size=6), st.floats(0.0, 5000.0))
def test_rm_round_trip(rel, t):
    from formfly import Formation, load_scenario

    f = Formation.from_scenario(load_scenario())
    r, v = f.rm_to_eci(t, rel[:3], np.array(rel[3:]) * 1e-3)
    rho, rho_dot = f.eci_to_rm(t, r, v)
    # (through ECI states of 7e6 m and 7.6e3 m/s: eps of them is 1.6e-9 m and 1.7e-12 m/s, a
    # few of those round trip; a frame's missing rotation term is ω_o |ρ| ≈ 2 m/s off)
    assert np.allclose(rho, rel[:3], atol=1e-6)
    assert np.allclose(rho_dot, np.array(rel[3:]) * 1e-3, atol=1e-9)
