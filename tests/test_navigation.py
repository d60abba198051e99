"""Relative navigation (formfly.navigation): the CDGPS sensor and the EKF's prediction, process
noise, statistical consistency (NEES/NIS against χ² bounds), accuracy and thrust handling.

Truth is formfly's DOP853 integration of the nonlinear Keplerian relative dynamics of the paper
scenario (plus, where said, an acceleration the filter does not model); the filter propagates with
an adapter over the same dynamics (:class:`KeplerRelativeModel`). Every random draw comes from a
seeded generator, so the numbers below are fixed.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm

import formfly
from formfly.core.dynamics import relative_jacobian, relative_rhs
from formfly.navigation import (
    DEFAULT_Q_ACCEL,
    RelativeGPS,
    RelativeNavigationFilter,
    chi2_average_bounds,
)

DT = 1.0  # s, the fix interval
MC_RUNS = 16
MC_STEPS = 600  # 10 min of 1-Hz fixes
#: An unmodelled constant acceleration of 1e-6 m/s², mostly along-track like differential drag:
#: the level the default q is tuned to cover.
UNMODELLED = 1e-6 * np.array([0.3, -0.9, 0.3]) / np.linalg.norm([0.3, -0.9, 0.3])


class KeplerRelativeModel:
    """formfly's Keplerian relative dynamics behind the filter's model interface."""

    def __init__(self, formation: formfly.Formation) -> None:
        self.chief = formation.chief
        self.mu = formation.mu
        self._t: float | None = None
        self._geometry = (0.0, 0.0, 0.0)

    def _radial(self, t: float) -> tuple[float, float, float]:
        if t != self._t:  # rhs and jacobian are called in pairs at the same t
            self._t, self._geometry = t, self.chief.radial(t)
        return self._geometry

    def rhs(self, t: float, x: np.ndarray, a: np.ndarray) -> np.ndarray:
        R, w, wd = self._radial(t)
        return relative_rhs(x, a, R, w, wd, self.mu)

    def jacobian(self, t: float, x: np.ndarray) -> np.ndarray:
        R, w, wd = self._radial(t)
        return relative_jacobian(x[:3], R, w, wd, self.mu)


@pytest.fixture(scope="module")
def scenario() -> formfly.Scenario:
    return formfly.load_scenario("wu2010")


@pytest.fixture(scope="module")
def formation(scenario) -> formfly.Formation:
    return formfly.Formation.from_scenario(scenario)


@pytest.fixture(scope="module")
def model(formation) -> KeplerRelativeModel:
    return KeplerRelativeModel(formation)


@pytest.fixture(scope="module")
def x0(scenario) -> np.ndarray:
    return np.r_[scenario.deputy.r0_m, scenario.deputy.v0_mps]


def times(steps: int) -> np.ndarray:
    return DT * np.arange(steps + 1)


def truth_with_constant_acceleration(formation, x0, steps: int, a) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    return formfly.propagate_relative(formation, x0, times(steps), acceleration=lambda t, x: a)


def run_filter(model, truth, a_cmd, rng, gps=None, **kwargs) -> dict[str, np.ndarray]:
    """Fly the filter along a truth (n+1, 6) with fixes at every sample; a_cmd (n, 3) or (3,)."""
    gps = RelativeGPS() if gps is None else gps
    n = truth.shape[0] - 1
    a_cmd = np.broadcast_to(np.asarray(a_cmd, dtype=float), (n, 3))
    nav = RelativeNavigationFilter.from_fix(model, gps.measure(truth[0], rng), gps.R, **kwargs)
    nees, nis = np.empty(n + 1), np.empty(n)
    err, sigma = np.empty((n + 1, 6)), np.empty((n + 1, 6))
    nees[0], err[0], sigma[0] = nav.nees(truth[0]), nav.x - truth[0], nav.sigma
    for k in range(1, n + 1):
        nav.predict(nav.t, DT, a_cmd[k - 1])
        nis[k - 1] = nav.update(gps.measure(truth[k], rng), gps.R)
        nees[k], err[k], sigma[k] = nav.nees(truth[k]), nav.x - truth[k], nav.sigma
    return {"nees": nees, "nis": nis, "err": err, "sigma": sigma}


def monte_carlo(model, truth, a_cmd, runs: int, seed: int, **kwargs) -> dict[str, np.ndarray]:
    """runs independent measurement-noise draws along one truth; arrays stacked on axis 0."""
    out = [
        run_filter(model, truth, a_cmd, np.random.default_rng([seed, r]), **kwargs)
        for r in range(runs)
    ]
    return {key: np.stack([o[key] for o in out]) for key in out[0]}


@pytest.fixture(scope="module")
def covered_mc(formation, model, x0) -> dict[str, np.ndarray]:
    """16 runs × 600 s, default filter, truth with the 1e-6 m/s² unmodelled acceleration."""
    truth = truth_with_constant_acceleration(formation, x0, MC_STEPS, UNMODELLED)
    return monte_carlo(model, truth, np.zeros(3), MC_RUNS, seed=2010)


# ---------------------------------------------------------------------------- sensor


def test_gps_fixes_have_the_stated_noise_and_are_reproducible(x0):
    gps = RelativeGPS()
    assert gps.period_s == 1.0
    np.testing.assert_array_equal(np.diag(gps.R), [0.02**2] * 3 + [0.0005**2] * 3)
    assert np.count_nonzero(gps.R - np.diag(np.diag(gps.R))) == 0
    rng = np.random.default_rng(1)
    z = np.array([gps.measure(x0, rng) for _ in range(20000)])
    err = z - x0
    sigma = np.repeat([0.02, 0.0005], 3)
    # sample std of 20000 draws: 0.5 % 1-σ; mean: σ/141
    np.testing.assert_allclose(err.std(axis=0), sigma, rtol=0.03)
    assert np.all(np.abs(err.mean(axis=0)) < 4.0 * sigma / math.sqrt(len(err)))
    assert np.all(np.abs(np.corrcoef(err.T) - np.eye(6)) < 0.03)
    a = RelativeGPS().measure(x0, np.random.default_rng(7))
    b = RelativeGPS().measure(x0, np.random.default_rng(7))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, RelativeGPS().measure(x0, np.random.default_rng(8)))
    with pytest.raises(ValueError):
        RelativeGPS(position_sigma_m=0.0)
    with pytest.raises(ValueError):
        RelativeGPS(rate_hz=-1.0)


# ---------------------------------------------------------------------------- prediction


def test_prediction_follows_the_reference_integration(formation, model, x0):
    """600 one-second RK4 predictions (no fixes) against DOP853, coasting and under thrust;
    Φ against central differences of DOP853."""
    a = np.array([2e-4, -5e-4, 1e-4])
    for a_cmd in (np.zeros(3), a):
        truth = truth_with_constant_acceleration(formation, x0, 600, a_cmd)
        nav = RelativeNavigationFilter(model, x0, np.eye(6))
        for k in range(600):
            nav.predict(k * DT, DT, a_cmd)
        assert nav.t == pytest.approx(600.0)
        # (DOP853 at rtol 1e-12 on ~1 km, RK4's (n h)⁵ ≈ 2e-15 a step: measured 1.3e-9 m and
        # 4e-12 m/s; a missing orbital term is n² |x| t ≈ 1 mm/s off after 600 s)
        assert np.max(np.abs(nav.x[:3] - truth[-1, :3])) < 1e-6  # m, after ~1 km of motion
        assert np.max(np.abs(nav.x[3:] - truth[-1, 3:])) < 1e-9  # m/s
    # STM over one long interval (20 substeps) against finite differences of the truth
    nav = RelativeNavigationFilter(model, x0, np.eye(6))
    nav.predict(0.0, 10.0, a)
    eps = np.array([1.0, 1.0, 1.0, 1e-3, 1e-3, 1e-3])
    fd = np.empty((6, 6))
    for j in range(6):
        d = np.zeros(6)
        d[j] = eps[j]
        plus = truth_with_constant_acceleration(formation, x0 + d, 10, a)[-1]
        minus = truth_with_constant_acceleration(formation, x0 - d, 10, a)[-1]
        fd[:, j] = (plus - minus) / (2.0 * eps[j])
    # (the ± runs take the same DOP853 steps, so its error cancels in their difference: measured
    # 3.6e-10 on the velocity columns, truncation (δ/R)² far below; the orbital terms are 1e-4)
    assert np.max(np.abs(nav.Phi - fd)) < 1e-8
    # and Φ is not trivially the identity-plus-Δt: the orbital terms are resolved
    cv = np.block([[np.eye(3), 10.0 * np.eye(3)], [np.zeros((3, 3)), np.eye(3)]])
    assert np.max(np.abs(nav.Phi - cv)) > 1e-4


def test_process_noise_discretization(model, x0):
    """Closed-form Q_accel equals Van Loan's integral for the white-noise-acceleration model and
    agrees with Van Loan on the actual orbital A to O(ω_o Δt) ≈ 1e-3; Q_thrust has the stated
    along/transverse velocity variances."""
    q, dt = DEFAULT_Q_ACCEL, 1.0
    nav = RelativeNavigationFilter(model, x0, np.eye(6), q_accel=q)
    Q = nav.process_noise(dt)

    def van_loan(A: np.ndarray) -> np.ndarray:
        Qc = np.zeros((6, 6))
        Qc[3:, 3:] = q * np.eye(3)
        M = expm(np.block([[-A, Qc], [np.zeros((6, 6)), A.T]]) * dt)
        phi = M[6:, 6:].T
        return phi @ M[:6, 6:]

    A_cv = np.block([[np.zeros((3, 3)), np.eye(3)], [np.zeros((3, 6))]])
    # (A_cv is nilpotent: expm's terms close exactly, identical here; 1e-12 is room for a BLAS's
    # rounding of the squarings, each block relative to its own q-sized entries)
    np.testing.assert_allclose(Q, van_loan(A_cv), rtol=1e-12, atol=1e-30)
    Q_orbit = van_loan(model.jacobian(0.0, x0))
    assert np.max(np.abs(Q - Q_orbit)) < 2e-3 * np.max(np.abs(Q))
    assert np.max(np.abs(Q - Q_orbit)) > 0.0

    a = np.array([2e-3, 0.0, 0.0])
    nav = RelativeNavigationFilter(
        model, x0, np.eye(6), q_accel=0.0, thrust_sigma_fraction=0.01,
        thrust_pointing_sigma_rad=math.radians(0.1),
    )  # fmt: skip
    Qt = nav.process_noise(dt, a)
    along, across = (0.01 * 2e-3) ** 2, (math.radians(0.1) * 2e-3) ** 2
    # (closed forms, a few roundings: a few eps; a wrong power of dt is O(1) off)
    np.testing.assert_allclose(np.diag(Qt)[3:], [along, across, across], rtol=1e-12)
    np.testing.assert_allclose(Qt[0, 0], (0.01 * 2e-3 * dt**2 / 2) ** 2, rtol=1e-12)
    np.testing.assert_allclose(Qt[0, 3], (0.01 * 2e-3) ** 2 * dt**3 / 2, rtol=1e-12)
    # (LAPACK's eigenvalues are within ~6 eps ‖Q‖ ≈ 1e-15 of it: a PSD Q shows no lower)
    assert np.all(np.linalg.eigvalsh(Qt) > -1e-12 * np.max(Qt))
    # zero command: no thrust noise
    assert np.count_nonzero(nav.process_noise(dt, np.zeros(3))) == 0


# ---------------------------------------------------------------------------- consistency


@pytest.mark.xdist_group("covered_mc")  # (its module fixture once, in one worker)
def test_nees_and_nis_within_chi2_bounds_with_covered_unmodelled_acceleration(covered_mc):
    """The default filter against a truth with 1e-6 m/s² it does not model: the ensemble-average
    NEES (16 runs, 96 dof per time) is inside its two-sided 95 % bounds on average and at ≥ 90 %
    of the 601 times; NIS, a white sequence, inside its bounds over all 9600 fixes and in ≥ 90 %
    of the runs (3600 dof each)."""
    nees = covered_mc["nees"].mean(axis=0)  # ensemble average at each time
    lo, hi = chi2_average_bounds(6, MC_RUNS)
    print(f"ensemble NEES: mean {nees.mean():.3f}, bounds [{lo:.3f}, {hi:.3f}]")
    assert lo < nees.mean() < hi, (nees.mean(), lo, hi)
    inside = np.mean((nees > lo) & (nees < hi))
    assert inside >= 0.9, inside
    nis = covered_mc["nis"]
    lo_all, hi_all = chi2_average_bounds(6, nis.size)
    assert lo_all < nis.mean() < hi_all, (nis.mean(), lo_all, hi_all)
    lo_run, hi_run = chi2_average_bounds(6, nis.shape[1])
    per_run = nis.mean(axis=1)
    print(
        f"NEES times inside {inside:.3f}; NIS mean {nis.mean():.4f} [{lo_all:.4f}, {hi_all:.4f}], "
        f"per run {per_run.min():.3f}..{per_run.max():.3f} [{lo_run:.3f}, {hi_run:.3f}]"
    )
    assert np.mean((per_run > lo_run) & (per_run < hi_run)) >= 0.9, per_run


@pytest.mark.xdist_group("covered_mc")  # (its module fixture once, in one worker)
def test_steady_state_accuracy_beats_the_sensor_and_matches_p(covered_mc):
    """After convergence the velocity 1-σ is ≈ 0.044 mm/s per axis: > 10× below the raw 0.5 mm/s
    and well under the ≈ 0.13 mm/s the 0.4 mm/s terminal box needs; position ≈ 2.7 mm. The actual
    RMS error over the last 300 s agrees with P to 25 % per position/velocity block."""
    gps = RelativeGPS()
    sigma = covered_mc["sigma"][:, -1].mean(axis=0)
    assert np.all(sigma[3:] < 0.13e-3)
    assert np.all(sigma[3:] < gps.velocity_sigma_mps / 10.0)
    assert np.all(sigma[:3] < gps.position_sigma_m / 5.0)
    # P has converged: the last 300 s vary by < 1 %
    tail = covered_mc["sigma"][0, -300:]
    assert np.all(np.ptp(tail, axis=0) < 0.01 * tail.mean(axis=0))
    rms = np.sqrt(np.mean(covered_mc["err"][:, -300:] ** 2, axis=(0, 1)))
    ratio = rms / np.sqrt(np.mean(covered_mc["sigma"][:, -300:] ** 2, axis=(0, 1)))
    print(f"steady σ {sigma}, actual RMS {rms}, RMS/σ {ratio}")
    # the actual velocity error, worst axis, is still well inside the terminal-box budget
    assert np.max(rms[3:]) < 0.1e-3
    # aggregate agreement with P per position/velocity block; per axis only within 2×, because
    # the along-track bias loads y (RMS/σ ≈ 1.5) while a white q spreads P over all axes (≈ 0.7)
    for block in (slice(0, 3), slice(3, 6)):
        agg = np.sqrt(np.mean(rms[block] ** 2) / np.mean(sigma[block] ** 2))
        assert 0.8 < agg < 1.25, agg
    assert np.all((ratio > 0.5) & (ratio < 2.0)), ratio


def test_known_constant_thrust_is_tracked_without_bias(formation, model, x0):
    """Constant commanded 1 mm/s² known to the filter (truth: exactly that thrust): mean error
    over 8 runs and the last 500 s below 0.3 σ per component (it is the measurement noise's: the
    error equals that of a coasting run with the same fixes noise to < 1e-4 σ), NEES inside its
    bounds. The same filter not told about the thrust lags by many σ: the test can fail."""
    a = 1e-3 * np.array([0.6, -0.7, 0.4]) / np.linalg.norm([0.6, -0.7, 0.4])
    runs, steps = 8, 600
    truth = truth_with_constant_acceleration(formation, x0, steps, a)
    assert np.linalg.norm(truth[-1, :3] - truth[0, :3]) > 100.0  # the thrust moves it
    mc = monte_carlo(model, truth, a, runs, seed=11)
    sigma = mc["sigma"][:, 100:].mean(axis=(0, 1))
    bias = mc["err"][:, 100:].mean(axis=(0, 1))
    assert np.all(np.abs(bias) < 0.3 * sigma), bias / sigma
    lo, hi = chi2_average_bounds(6, runs)
    assert lo < mc["nees"].mean(axis=0).mean() < hi
    print(f"thrust: bias/σ {bias / sigma}, NEES {mc['nees'].mean():.3f} [{lo:.3f}, {hi:.3f}]")
    # sharper: with the same fixes noise, the error under known thrust is the coasting error
    coast_truth = truth_with_constant_acceleration(formation, x0, steps, np.zeros(3))
    coast = run_filter(model, coast_truth, np.zeros(3), np.random.default_rng([11, 0]))
    excess = np.max(np.abs(mc["err"][0] - coast["err"]) / coast["sigma"])
    print(f"thrust vs coast error difference: {excess:.2e} σ")
    assert excess < 1e-4, excess
    blind = run_filter(model, truth, np.zeros(3), np.random.default_rng(11))
    lag = np.abs(blind["err"][100:].mean(axis=0)) / blind["sigma"][100:].mean(axis=0)
    print(f"thrust not told: lag/σ {lag}")
    assert np.max(lag) > 10.0, lag


def truth_piecewise(formation, x0, accelerations: np.ndarray, substeps: int = 8) -> np.ndarray:
    """Truth under a thrust acceleration constant over each fix interval (n, 3): classical RK4
    on the nonlinear relative dynamics at DT/substeps (cheaper than one DOP853 call per
    interval; checked against DOP853 in the test that uses it)."""
    chief, mu = formation.chief, formation.mu
    out = [np.asarray(x0, dtype=float)]
    h = DT / substeps
    for k, a in enumerate(accelerations):
        x = out[-1]
        for i in range(substeps):
            t = k * DT + i * h
            g0, g1, g2 = chief.radial(t), chief.radial(t + 0.5 * h), chief.radial(t + h)
            k1 = relative_rhs(x, a, *g0, mu)
            k2 = relative_rhs(x + 0.5 * h * k1, a, *g1, mu)
            k3 = relative_rhs(x + 0.5 * h * k2, a, *g1, mu)
            k4 = relative_rhs(x + h * k3, a, *g2, mu)
            x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        out.append(x)
    return np.array(out)


def test_thrust_execution_noise_is_covered_by_thrust_sigma(formation, model, x0):
    """Truth thrust = 2 mm/s² command with a fresh 1 % magnitude and 0.1° pointing error every
    second: the filter told thrust_sigma_fraction = 0.01 (and the pointing σ) is consistent; the
    one that is not is over-confident beyond the upper NEES bound."""
    a_cmd = 2e-3 * np.array([0.0, -1.0, 0.0])
    runs, steps = 6, 300
    sf, sp = 0.01, math.radians(0.1)
    # the test's truth integrator against DOP853 under the nominal command
    check = truth_piecewise(formation, x0, np.tile(a_cmd, (steps, 1)))
    reference = truth_with_constant_acceleration(formation, x0, steps, a_cmd)
    assert np.max(np.abs(check - reference)[:, :3]) < 1e-6
    lo, hi = chi2_average_bounds(6, runs)
    nees_with, nees_without = [], []
    for r in range(runs):
        rng = np.random.default_rng([5, r])
        # per-second execution errors: magnitude along the command, pointing transverse to it
        mag = 1.0 + sf * rng.standard_normal(steps)
        tilt = sp * rng.standard_normal((steps, 2))
        actual = np.linalg.norm(a_cmd) * np.column_stack([tilt[:, 0], -mag, tilt[:, 1]])
        truth = truth_piecewise(formation, x0, actual)
        state = rng.bit_generator.state
        nees_with.append(
            run_filter(
                model, truth, a_cmd, rng, thrust_sigma_fraction=sf, thrust_pointing_sigma_rad=sp
            )["nees"]
        )
        rng.bit_generator.state = state  # the same fixes for both filters
        nees_without.append(run_filter(model, truth, a_cmd, rng)["nees"])
    with_mean = np.mean(nees_with, axis=0).mean()
    without_mean = np.mean(nees_without, axis=0).mean()
    print(
        f"thrust-noise NEES: with {with_mean:.3f}, without {without_mean:.3f}, [{lo:.3f}, {hi:.3f}]"
    )
    assert lo < with_mean < hi, (with_mean, lo, hi)
    assert without_mean > hi, (without_mean, hi)


def test_nees_fails_when_q_is_far_too_small(formation, model, x0):
    """Negative control: 1e-5 m/s² unmodelled, ten times what the default q covers (it would need
    q ≈ 1e-9): the NEES test catches it, far above the upper bound."""
    runs, steps = 4, 200
    _, hi = chi2_average_bounds(6, runs)
    truth = truth_with_constant_acceleration(formation, x0, steps, 10.0 * UNMODELLED)
    nees = monte_carlo(model, truth, np.zeros(3), runs, seed=3)["nees"].mean(axis=0).mean()
    print(f"1e-5 unmodelled, default q: NEES {nees:.1f} vs upper bound {hi:.2f}")
    assert nees > 5.0 * hi, (nees, hi)


# ---------------------------------------------------------------------------- mechanics


def test_update_mechanics_and_guards(model, x0):
    gps = RelativeGPS()
    nav = RelativeNavigationFilter.from_fix(model, x0, gps.R, t0=5.0)
    np.testing.assert_array_equal(nav.P, gps.R)
    assert nav.t == 5.0 and nav.nis is None
    with pytest.raises(ValueError, match="filter is at"):
        nav.predict(0.0, 1.0)
    nav.predict(5.0, 1.0)
    P_prior, x_prior = nav.P.copy(), nav.x.copy()
    z = x0 + np.array([0.01, -0.02, 0.03, 1e-4, 2e-4, -3e-4])
    nis = nav.update(z, gps.R)
    S = P_prior + gps.R
    nu = z - x_prior
    # (κ(S) ≈ 2e3 times eps: 4e-13 relative at most; bit-equal here)
    assert nis == pytest.approx(nu @ np.linalg.solve(S, nu), rel=1e-10)
    assert nav.nis == nis
    K = P_prior @ np.linalg.inv(S)
    # (|x| ≤ 655 m, whose ulp is 1.1e-13: 9 ulp; the gain's κ(S) eps |K ν| ≈ 1e-14 is below one)
    np.testing.assert_allclose(nav.x, x_prior + K @ nu, rtol=0, atol=1e-12)
    # Joseph form equals the simple form (I − K)P⁻ for the optimal gain (other products of
    # κ(S) ≈ 2e3 conditioned factors: measured 1e-11 relative; a wrong gain is O(1) off)
    np.testing.assert_allclose(nav.P, (np.eye(6) - K) @ P_prior, rtol=1e-9, atol=1e-20)
    np.testing.assert_array_equal(nav.P, nav.P.T)
    assert np.all(np.linalg.eigvalsh(nav.P) > 0)
    assert np.all(nav.sigma < np.sqrt(np.diag(P_prior)))
    assert nav.nees(nav.x) == 0.0
    with pytest.raises(ValueError):
        nav.update(z[:3], gps.R)
    with pytest.raises(ValueError):
        nav.update(z, -gps.R)
    with pytest.raises(ValueError):
        RelativeNavigationFilter(model, x0, np.zeros((6, 6)))
    with pytest.raises(ValueError):
        RelativeNavigationFilter(model, x0, gps.R, q_accel=-1.0)
    lo, hi = chi2_average_bounds(6, 1)
    assert lo == pytest.approx(1.2373, abs=1e-3) and hi == pytest.approx(14.449, abs=1e-3)
