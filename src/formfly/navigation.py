"""Relative navigation: a carrier-phase differential GPS sensor and an EKF on the relative state.

The deputy's relative state x = [r; v] (m, m/s) in the chief's RM (Hill) frame is estimated from
relative position-and-velocity fixes of a carrier-phase differential GPS (CDGPS) class sensor,
:class:`RelativeGPS`, by an extended Kalman filter, :class:`RelativeNavigationFilter`, built on a
dynamics *model object* supplied by the caller (see :class:`RelativeDynamicsModel`), e.g. an
adapter over :func:`formfly.core.dynamics.relative_rhs` and
:func:`formfly.core.dynamics.relative_jacobian`.

Why an EKF and not a UKF
------------------------
Over one fix interval (0.5–1 s) the relative dynamics are almost exactly linear: the orbit rate
is n ≈ 1.1e-3 rad/s, so nΔt ≈ 1e-3, and the nonlinearity of the differential gravity at km
separations is of order |r|/R ≈ 1e-4 of the already small gravity-gradient term. Propagating the
mean through the nonlinear model and the covariance through the state-transition matrix Φ
therefore leaves a linearization error many orders below the 1-σ of the estimate, and the
measurement of the full state is exactly linear (H = I₆) so there is nothing for sigma points to
gain at the update either. The EKF needs one 6-state + 6×6 variational integration per
prediction instead of 13 sigma-point propagations, which matters in Python.

Filter
------
* Prediction from t to t + Δt with the commanded thrust acceleration a (RM, m/s²) held constant:
  the state and Φ (Φ̇ = A(t, x)Φ, A = ∂ẋ/∂x) are integrated together with classical RK4 in
  ⌈Δt / max_step⌉ equal substeps; P ← Φ P Φᵀ + Q_d.
* Process noise Q_d = Q_accel + Q_thrust:

  - Q_accel: a white acceleration of spectral density q (m²/s³ per RM axis) standing for the
    accelerations the model lacks (differential drag and solar pressure, J2 if the model is
    Keplerian, thruster leaks). Discretized in closed form (continuous white-noise acceleration,
    the Van Loan integral with A = [[0, I], [0, 0]]): Q_accel = [[Δt³/3, Δt²/2], [Δt²/2, Δt]] ⊗ qI₃.
    The orbital terms of A (chiefly the Coriolis coupling of the in-plane axes) change it by
    O(ω_o Δt) ≈ 1e-3 relative, far below the uncertainty of q itself.
  - Q_thrust: thrust-execution error δa of the commanded acceleration, 1-σ fraction σ_f of |a|
    along a (magnitude error) and σ_θ (rad) about each transverse axis (pointing error),
    Σ_a = σ_f² a aᵀ + σ_θ² (|a|² I − a aᵀ). δa is taken constant over the prediction interval and
    independent between intervals (a fresh draw per command hold), so
    Q_thrust = Γ Σ_a Γᵀ, Γ = [Δt²/2 I₃; Δt I₃]. Call :meth:`RelativeNavigationFilter.predict`
    once per command-hold interval for this to mean what it says. A scale-factor error that
    persists over a whole burn is not white; it would need a bias state, which is not modelled.

* Update with a full-state fix z (H = I₆): innovation ν = z − x̂, S = P + R, K = P S⁻¹,
  x̂ ← x̂ + Kν and the Joseph form P ← (I − K) P (I − K)ᵀ + K R Kᵀ, which stays symmetric
  positive definite under round-off. The normalized innovation squared NIS = νᵀ S⁻¹ ν of the
  last update is kept (:attr:`RelativeNavigationFilter.nis`); :meth:`~RelativeNavigationFilter.nees`
  gives the normalized estimation error squared against a supplied truth. For a consistent filter
  both are χ²(6); :func:`chi2_average_bounds` gives the two-sided bounds of their averages.

Initialization
--------------
Typically from the first fix: x̂₀ = z₀, P₀ = R (:meth:`RelativeNavigationFilter.from_fix`). The
estimate error is then exactly distributed as P₀ says.

The default process noise
-------------------------
q = 3e-11 m²/s³ (:data:`DEFAULT_Q_ACCEL`) is chosen so that, at 1-Hz fixes with the default
sensor, a *constant* unmodelled acceleration of |δa| ≈ 1e-6 m/s² (the top of the range expected
from differential drag, solar pressure and small thrust-magnitude errors, 1e-7–1e-6 m/s²) is
covered consistently. In the steady state of the per-axis [r, v] filter (orbital terms neglected
over its ≈ 50-s memory) the expected NEES is
3.47 + 2.2e12 |δa|² (s⁴/m²): 5.6 at 1e-6 m/s², 6 at 1.08e-6 m/s², and it does not depend on the
direction of δa. Below that the filter is conservative (NEES ≈ 3.5 with nothing unmodelled,
because a white acceleration also inflates P against pure measurement noise); a constant bias
and white noise cannot match at every level. The steady-state 1-σ is ≈ 2.7 mm in position and
≈ 0.044 mm/s in velocity per axis, a third of the ≈ 0.13 mm/s the 0.4 mm/s terminal velocity box
allows. For comparison, q = 3e-12 gives 0.020 mm/s but covers only ≈ 2.5e-7 m/s² (NEES ≈ 49 at
1e-6); q = 3e-10 covers ≈ 5e-6 m/s² at 0.088 mm/s. Set q for the environment at hand.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats

from formfly.core.compiled import rk4_state_stm

Array = NDArray[np.float64]

#: Default white-acceleration spectral density of the filter, m²/s³ per RM axis (see the module
#: docstring: consistent for a constant unmodelled acceleration of ≈ 1e-6 m/s² at 1-Hz fixes).
DEFAULT_Q_ACCEL = 3e-11

#: Default largest RK4 substep of the prediction, s: two substeps per 1-s interval. (RK4 on the
#: Keplerian relative dynamics is accurate to ~1e-8 m over 1000 s even at 10-s steps, so a larger
#: value only saves time.)
DEFAULT_MAX_STEP = 0.5

_DIM = 6


class RelativeDynamicsModel(Protocol):
    """The dynamics a :class:`RelativeNavigationFilter` propagates with (duck typed)."""

    def rhs(self, t: float, x: Array, a: Array) -> Array:
        """ẋ (6,) at time t (s) for state x (6,) [m, m/s] and thrust acceleration a (3,), m/s²."""
        ...

    def jacobian(self, t: float, x: Array) -> Array:
        """∂ẋ/∂x (6, 6) at time t (s) and state x (6,)."""
        ...


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return value


#: The 3 × 3 identity the filter's every step uses (read only).
_EYE3 = np.eye(3)
_EYE3.flags.writeable = False


def _non_negative(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value >= 0.0):
        raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
    return value


def _vector(name: str, value: ArrayLike, n: int) -> Array:
    arr = np.array(value, dtype=float)
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite")
    return arr


def _covariance(name: str, value: ArrayLike) -> Array:
    arr = np.array(value, dtype=float)
    if arr.shape != (_DIM, _DIM):
        raise ValueError(f"{name} must have shape ({_DIM}, {_DIM}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    if np.max(np.abs(arr - arr.T)) > 1e-10 * np.max(np.abs(arr)):
        raise ValueError(f"{name} must be symmetric")
    arr = 0.5 * (arr + arr.T)
    try:
        np.linalg.cholesky(arr)
    except np.linalg.LinAlgError:
        raise ValueError(f"{name} must be positive definite") from None
    return arr


@dataclass(frozen=True)
class RelativeGPS:
    """Carrier-phase differential GPS relative fixes: truth plus white Gaussian noise.

    Each fix is the full relative state [r; v] in RM with independent zero-mean Gaussian errors,
    per axis 1-σ ``position_sigma_m`` and ``velocity_sigma_mps``, uncorrelated between fixes.

    Parameters
    ----------
    position_sigma_m : float
        1-σ position error per RM axis, m (default 0.02, CDGPS class).
    velocity_sigma_mps : float
        1-σ velocity error per RM axis, m/s (default 5e-4).
    rate_hz : float
        Fix rate, Hz (default 1).
    """

    position_sigma_m: float = 0.02
    velocity_sigma_mps: float = 0.0005
    rate_hz: float = 1.0

    def __post_init__(self) -> None:
        _positive("position_sigma_m", self.position_sigma_m)
        _positive("velocity_sigma_mps", self.velocity_sigma_mps)
        _positive("rate_hz", self.rate_hz)

    @property
    def period_s(self) -> float:
        """Interval between fixes, 1 / rate_hz, s."""
        return 1.0 / self.rate_hz

    @property
    def sigma(self) -> Array:
        """Per-component 1-σ of a fix, (6,): [m, m, m, m/s, m/s, m/s]."""
        return np.repeat([self.position_sigma_m, self.velocity_sigma_mps], 3)

    @property
    def R(self) -> Array:
        """Measurement-noise covariance of a fix, (6, 6) diagonal, [m², m²/s²]."""
        return np.diag(self.sigma**2)

    def measure(self, x_true: ArrayLike, rng: np.random.Generator) -> Array:
        """One fix of the true relative state.

        Parameters
        ----------
        x_true : (6,) array_like
            True [r; v] in RM, m and m/s.
        rng : numpy.random.Generator
            Source of the noise; six standard normals are drawn per call (deterministic for a
            seeded generator).

        Returns
        -------
        (6,) ndarray
            z = x_true + w, w ~ N(0, R).
        """
        x_true = _vector("x_true", x_true, _DIM)
        return x_true + self.sigma * rng.standard_normal(_DIM)


def chi2_average_bounds(dim: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided bounds of the average of n independent χ²(dim) samples (NEES/NIS tests).

    n · average ~ χ²(n · dim), so the bounds are χ²⁻¹((1 ∓ confidence)/2; n·dim) / n
    (Bar-Shalom, Li & Kirubarajan 2001, §5.4).

    Parameters
    ----------
    dim : int
        Degrees of freedom of one sample (6 for the relative state).
    n : int
        Number of samples averaged (Monte Carlo runs, or fixes for a white sequence such as NIS).
    confidence : float
        Probability inside the bounds, 0 < confidence < 1.

    Returns
    -------
    (lower, upper) : tuple of float
    """
    if dim < 1 or n < 1:
        raise ValueError("dim and n must be >= 1")
    if not 0.0 < confidence < 1.0:
        raise ValueError("confidence must be in (0, 1)")
    tail = 0.5 * (1.0 - confidence)
    dof = dim * n
    return float(stats.chi2.ppf(tail, dof) / n), float(stats.chi2.ppf(1.0 - tail, dof) / n)


class RelativeNavigationFilter:
    """Extended Kalman filter of the relative state x = [r; v] (RM, m and m/s).

    See the module docstring for the equations and the choice of the defaults.

    Parameters
    ----------
    model : RelativeDynamicsModel
        Object with ``rhs(t, x, a) -> (6,)`` and ``jacobian(t, x) -> (6, 6)``.
    x0 : (6,) array_like
        Initial estimate at ``t0``, m and m/s.
    P0 : (6, 6) array_like
        Its covariance (symmetric positive definite), m², m²/s, m²/s².
    q_accel : float
        Spectral density of the white unmodelled acceleration, m²/s³ per axis (≥ 0; default
        :data:`DEFAULT_Q_ACCEL` = 3e-11).
    thrust_sigma_fraction : float
        1-σ thrust-magnitude execution error as a fraction of the commanded acceleration
        (e.g. 0.01 for 1 %; default 0).
    thrust_pointing_sigma_rad : float
        1-σ thrust-direction execution error about each axis transverse to the command, rad
        (e.g. 0.1° = 1.75e-3; default 0).
    t0 : float
        Time of ``x0``, s.
    max_step : float
        Largest RK4 substep of a prediction, s (default 0.5).
    bias_time_s : float, optional
        With a value, the state carries the thrust's error per unit thrust p (RM), a
        first-order Gauss–Markov process of this time constant and steady 1σ
        √(σ_f² + σ_θ²): the scale and axis errors persist over a burn and scale with the
        thrust (then they enter through p, not as white noise).

    Attributes
    ----------
    x : (6,) ndarray
        Current estimate, m and m/s.
    P : (6, 6) ndarray
        Its covariance.
    t : float
        Its time, s.
    Phi : (6, 6) ndarray
        State-transition matrix of the last prediction (identity before any).
    nis : float or None
        NIS of the last update (None before any).
    innovation : (6,) ndarray or None
        ν = z − x̂⁻ of the last update.
    innovation_cov : (6, 6) ndarray or None
        S = P⁻ + R of the last update.
    """

    def __init__(
        self,
        model: RelativeDynamicsModel,
        x0: ArrayLike,
        P0: ArrayLike,
        q_accel: float = DEFAULT_Q_ACCEL,
        thrust_sigma_fraction: float = 0.0,
        *,
        thrust_pointing_sigma_rad: float = 0.0,
        t0: float = 0.0,
        max_step: float = DEFAULT_MAX_STEP,
        bias_time_s: float | None = None,
    ) -> None:
        self.model = model
        x0 = _vector("x0", x0, _DIM)
        P0 = _covariance("P0", P0)
        #: an unknown thrust error p (RM, per unit of thrust) in the state: ẋ = f(x, a + |a| p),
        #: p a first-order Gauss–Markov process ṗ = −p/τ + w of steady σ_p² = σ_f² + σ_θ² — the
        #: thrust's scale and axis errors persist over a burn, which white noise cannot
        #: describe, and scale with the thrust (they vanish when it stops)
        self.bias_time_s = None if bias_time_s is None else _positive("bias_time_s", bias_time_s)
        n = _DIM + (3 if self.bias_time_s else 0)
        self.xa: Array = np.zeros(n)
        self.xa[:_DIM] = x0
        self.Pa: Array = np.zeros((n, n))
        self.Pa[:_DIM, :_DIM] = P0
        self.t = float(t0)
        if not math.isfinite(self.t):
            raise ValueError("t0 must be finite")
        self.q_accel = _non_negative("q_accel", q_accel)
        self.thrust_sigma_fraction = _non_negative("thrust_sigma_fraction", thrust_sigma_fraction)
        self.thrust_pointing_sigma_rad = _non_negative(
            "thrust_pointing_sigma_rad", thrust_pointing_sigma_rad
        )
        self.max_step = _positive("max_step", max_step)
        if self.bias_time_s:
            self.Pa[_DIM:, _DIM:] = self._bias_var() * np.eye(3)
        self.Phi: Array = np.eye(n)
        self.nis: float | None = None
        self.innovation: Array | None = None
        self.innovation_cov: Array | None = None
        self._checked_R: tuple[Array, Array] | None = None  # (R as given, R checked)

    @property
    def x(self) -> Array:
        """Current estimate of [r; v], m and m/s."""
        return self.xa[:_DIM]

    @x.setter
    def x(self, value: Array) -> None:
        self.xa[:_DIM] = value

    @property
    def P(self) -> Array:
        """Covariance of :attr:`x`."""
        return self.Pa[:_DIM, :_DIM]

    def _bias_var(self) -> float:
        return self.thrust_sigma_fraction**2 + self.thrust_pointing_sigma_rad**2

    @property
    def bias(self) -> Array:
        """Estimated thrust error per unit thrust, RM (zeros without the bias state)."""
        return self.xa[_DIM:] if self.bias_time_s else np.zeros(3)

    @classmethod
    def from_fix(
        cls,
        model: RelativeDynamicsModel,
        z0: ArrayLike,
        R: ArrayLike,
        t0: float = 0.0,
        **kwargs: float,
    ) -> RelativeNavigationFilter:
        """The filter initialized from a first fix: x̂₀ = z₀, P₀ = R.

        Parameters
        ----------
        model : RelativeDynamicsModel
        z0 : (6,) array_like
            First fix, m and m/s.
        R : (6, 6) array_like
            Its noise covariance (e.g. :attr:`RelativeGPS.R`).
        t0 : float
            Time of the fix, s.
        **kwargs
            Passed on to the constructor (``q_accel``, ``thrust_sigma_fraction``, ...).
        """
        return cls(model, z0, R, t0=t0, **kwargs)

    # ------------------------------------------------------------------ prediction

    def process_noise(self, dt: float, a_cmd: ArrayLike | None = None) -> Array:
        """Discrete process-noise covariance Q_d over an interval dt with command a_cmd.

        Parameters
        ----------
        dt : float
            Interval, s (≥ 0).
        a_cmd : (3,) array_like, optional
            Commanded thrust acceleration held over the interval, RM, m/s² (default zero).

        Returns
        -------
        (6, 6) ndarray
            Q_accel + Q_thrust (module docstring), m², m²/s, m²/s².
        """
        dt = _non_negative("dt", dt)
        a = np.zeros(3) if a_cmd is None else _vector("a_cmd", a_cmd, 3)
        q = self.q_accel
        Q = np.zeros((_DIM, _DIM))
        eye = _EYE3
        Q[:3, :3] = (q * dt**3 / 3.0) * eye
        Q[:3, 3:] = Q[3:, :3] = (q * dt**2 / 2.0) * eye
        Q[3:, 3:] = (q * dt) * eye
        sf, sp = self.thrust_sigma_fraction, self.thrust_pointing_sigma_rad
        if (sf > 0.0 or sp > 0.0) and a.any() and not self.bias_time_s:
            aat = np.outer(a, a)
            sigma_a = sf**2 * aat + sp**2 * (float(a @ a) * eye - aat)
            gamma = np.vstack([(0.5 * dt**2) * eye, dt * eye])
            Q += gamma @ sigma_a @ gamma.T
        return 0.5 * (Q + Q.T)

    def _derivatives(self, t: float, x: Array, phi: Array, a: Array) -> tuple[Array, Array]:
        if not self.bias_time_s:
            xdot = np.asarray(self.model.rhs(t, x, a), dtype=float)
            A = np.asarray(self.model.jacobian(t, x), dtype=float)
            return xdot, A @ phi
        p = x[_DIM:]
        a_norm = float(np.linalg.norm(a))
        xdot = np.r_[
            np.asarray(self.model.rhs(t, x[:_DIM], a + a_norm * p), dtype=float),
            -p / self.bias_time_s,
        ]
        A = np.zeros((_DIM + 3, _DIM + 3))
        A[:_DIM, :_DIM] = self.model.jacobian(t, x[:_DIM])
        A[3:_DIM, _DIM:] = a_norm * np.eye(3)
        A[_DIM:, _DIM:] = -np.eye(3) / self.bias_time_s
        return xdot, A @ phi

    def _rk4(self, t: float, h: float, x: Array, phi: Array, a: Array) -> tuple[Array, Array]:
        row = getattr(self.model, "frame_row", None)
        if row is not None:
            # the same RK4 of the state and its transition, compiled, on the model's frame rows
            tau = float(self.bias_time_s or 0.0)
            return rk4_state_stm(x, phi, a, row(t), row(t + 0.5 * h), row(t + h), h, tau)
        k1x, k1p = self._derivatives(t, x, phi, a)
        k2x, k2p = self._derivatives(t + 0.5 * h, x + 0.5 * h * k1x, phi + 0.5 * h * k1p, a)
        k3x, k3p = self._derivatives(t + 0.5 * h, x + 0.5 * h * k2x, phi + 0.5 * h * k2p, a)
        k4x, k4p = self._derivatives(t + h, x + h * k3x, phi + h * k3p, a)
        x_new = x + (h / 6.0) * (k1x + 2.0 * k2x + 2.0 * k3x + k4x)
        phi_new = phi + (h / 6.0) * (k1p + 2.0 * k2p + 2.0 * k3p + k4p)
        return x_new, phi_new

    def predict(self, t: float, dt: float, a_cmd: ArrayLike | None = None) -> None:
        """Propagate the estimate and its covariance from t to t + dt.

        Parameters
        ----------
        t : float
            Start of the interval, s; must equal the filter's current time :attr:`t`
            (to 1e-6 s), a guard against skipped or repeated predictions.
        dt : float
            Interval, s (≥ 0; 0 is a no-op).
        a_cmd : (3,) array_like, optional
            Commanded thrust acceleration in RM, m/s², held constant over the interval
            (default zero). Known to the filter: it drives the mean, and its execution error
            the process noise.
        """
        t = float(t)
        dt = _non_negative("dt", dt)
        if not math.isfinite(t) or abs(t - self.t) > 1e-6 * max(1.0, abs(t)):
            raise ValueError(f"predict from t = {t!r} but the filter is at t = {self.t!r}")
        a = np.zeros(3) if a_cmd is None else _vector("a_cmd", a_cmd, 3)
        if dt == 0.0:
            return
        n = max(1, math.ceil(dt / self.max_step - 1e-9))
        h = dt / n
        x, phi = self.xa, np.eye(len(self.xa))
        for i in range(n):
            x, phi = self._rk4(t + i * h, h, x, phi, a)
        Q = np.zeros_like(self.Pa)
        Q[:_DIM, :_DIM] = self.process_noise(dt, a)
        if self.bias_time_s:
            Q[_DIM:, _DIM:] = (2.0 * self._bias_var() * dt / self.bias_time_s) * np.eye(3)
        P = phi @ self.Pa @ phi.T + Q
        self.xa = x
        self.Pa = 0.5 * (P + P.T)
        self.Phi = phi
        self.t = t + dt

    # ------------------------------------------------------------------ update

    def update(self, z: ArrayLike, R: ArrayLike) -> float:
        """Kalman update with a full-state fix (H = I₆), Joseph form.

        Parameters
        ----------
        z : (6,) array_like
            Fix of [r; v] at the filter's current time, m and m/s.
        R : (6, 6) array_like
            Its noise covariance (e.g. :attr:`RelativeGPS.R`).

        Returns
        -------
        float
            NIS = νᵀ S⁻¹ ν of this update (also kept in :attr:`nis`); χ²(6) if consistent.
        """
        z = _vector("z", z, _DIM)
        # (a sensor's R is the same at every fix: checked once, then only compared)
        if self._checked_R is None or not np.array_equal(R, self._checked_R[0]):
            self._checked_R = (np.array(R, dtype=float), _covariance("R", R))
        R = self._checked_R[1]
        nu = z - self.x
        S = self.P + R
        n = len(self.xa)
        PH = self.Pa[:, :_DIM]  # P Hᵀ with H = [I₆, 0]
        # one solve for S⁻¹(HP) and S⁻¹ν; K = P Hᵀ S⁻¹ = (S⁻¹ H P)ᵀ as P and S are symmetric
        sol = np.linalg.solve(S, np.column_stack([PH.T, nu]))
        K = sol[:, :n].T
        nis = float(nu @ sol[:, n])
        self.xa = self.xa + K @ nu
        I_K = np.eye(n)  # I − K H, H = [I₆, 0]
        I_K[:, :_DIM] -= K
        P = I_K @ self.Pa @ I_K.T + K @ R @ K.T
        self.Pa = 0.5 * (P + P.T)
        self.nis = nis
        self.innovation = nu
        self.innovation_cov = S
        return nis

    # ------------------------------------------------------------------ diagnostics

    @property
    def sigma(self) -> Array:
        """1-σ of the estimate, √diag(P), (6,): [m, m, m, m/s, m/s, m/s]."""
        return np.sqrt(np.diag(self.P))

    def nees(self, x_true: ArrayLike) -> float:
        """Normalized estimation error squared against a truth at the filter's time.

        Parameters
        ----------
        x_true : (6,) array_like
            True [r; v] at :attr:`t`, m and m/s.

        Returns
        -------
        float
            (x̂ − x)ᵀ P⁻¹ (x̂ − x); χ²(6) if the filter is consistent.
        """
        e = self.x - _vector("x_true", x_true, _DIM)
        return float(e @ np.linalg.solve(self.P, e))


def box_probability(cov: ArrayLike, box: ArrayLike) -> float:
    """Probability that a zero-mean Gaussian error of covariance ``cov`` lies in the box.

    P(|e_i| ≤ b_i for every i), e ~ N(0, cov): the Gaussian's mass over the box, by Genz's
    quasi-Monte Carlo integration of the multivariate normal (scipy's
    ``multivariate_normal.cdf`` with ``lower_limit``; absolute error about 1e-5). Axes of zero
    variance are inside the box with certainty and are dropped.

    Parameters
    ----------
    cov : (n, n) array_like
        Covariance of the error (symmetric positive semi-definite), units of the box squared.
    box : (n,) array_like
        Half-widths b > 0.
    """
    from scipy.stats import multivariate_normal

    cov = np.asarray(cov, dtype=float)
    box = np.asarray(box, dtype=float)
    live = np.diag(cov) > 0.0
    if not np.any(live):
        return 1.0
    c, b = cov[np.ix_(live, live)], box[live]
    # (scaled to unit box: the integration's tolerance is then relative to the box)
    c = c / np.outer(b, b)
    one = np.ones(len(b))
    p = multivariate_normal(mean=np.zeros(len(b)), cov=c, allow_singular=True).cdf(
        one, lower_limit=-one, rng=np.random.default_rng(0)
    )
    return float(min(max(p, 0.0), 1.0))


def coast_covariance(
    model: RelativeDynamicsModel,
    P: ArrayLike,
    t0: float,
    t1: float,
    q_accel: float = DEFAULT_Q_ACCEL,
    x: ArrayLike | None = None,
) -> Array:
    """An estimate error's covariance carried from t0 to t1 without fixes: Φ P Φᵀ + Q.

    The filter's own prediction (:class:`RelativeNavigationFilter`, the same model and white
    unmodelled acceleration), from the error covariance P at t0, Φ linearized along the
    natural motion from the state x.

    Parameters
    ----------
    model : RelativeDynamicsModel
    P : (6, 6) array_like
        Error covariance at t0, m², m²/s, m²/s².
    t0, t1 : float
        s, t1 ≥ t0.
    q_accel : float
        Spectral density of the unmodelled acceleration, m²/s³ per axis.
    x : (6,) array_like, optional
        The state at t0 (m, m/s) the transition is linearized about; default the chief's
        (zero: at a relative distance r the difference is of order r / R of Φ).
    """
    P = np.asarray(P, dtype=float)
    if not np.any(P):
        return np.zeros((6, 6))
    x = np.zeros(6) if x is None else np.asarray(x, dtype=float)
    f = RelativeNavigationFilter(model, x, P, q_accel=q_accel, t0=t0, max_step=1.0)
    f.predict(t0, t1 - t0)
    return f.P
