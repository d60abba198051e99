"""Atmospheric drag on plain arrays: exponential density and the co-rotating-atmosphere drag.

An extension beyond the paper's Keplerian model, for differential drag between chief and
deputy. Reference: Vallado, *Fundamentals of Astrodynamics and Applications*, 4th ed. (2013),
Ch. 8, atmospheric drag: the exponential atmosphere (Table 8-4) and the drag acceleration with
the atmosphere co-rotating with the Earth.

Units: m, m/s, kg/m³, m²/kg, rad/s. Functions broadcast over leading dimensions. The Earth is a
sphere of radius :data:`formfly.constants.R_EARTH` (altitude = |r| − R_E, no oblateness) and the
atmosphere turns rigidly about ECI ẑ; there is no solar or geomagnetic activity and no day–night
variation, so densities are nominal (mean) values.
"""

from __future__ import annotations

import bisect
import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from formfly.constants import R_EARTH

Array = NDArray[np.float64]

#: Earth's rotation rate, rad/s (WGS-84).
OMEGA_EARTH = 7.292115e-5

#: Vallado (2013) Table 8-4, all rows up to 1000 km: base altitude h0 (km), nominal density ρ0
#: (kg/m³), scale height H (km). Row k applies for h0[k] ≤ h < h0[k+1]; the last row (1000 km)
#: also above 1000 km, the first row also below 0 km.
VALLADO_EXPONENTIAL_TABLE = np.array(
    [
        [0.0, 1.225, 7.249],
        [25.0, 3.899e-2, 6.349],
        [30.0, 1.774e-2, 6.682],
        [40.0, 3.972e-3, 7.554],
        [50.0, 1.057e-3, 8.382],
        [60.0, 3.206e-4, 7.714],
        [70.0, 8.770e-5, 6.549],
        [80.0, 1.905e-5, 5.799],
        [90.0, 3.396e-6, 5.382],
        [100.0, 5.297e-7, 5.877],
        [110.0, 9.661e-8, 7.263],
        [120.0, 2.438e-8, 9.473],
        [130.0, 8.484e-9, 12.636],
        [140.0, 3.845e-9, 16.149],
        [150.0, 2.070e-9, 22.523],
        [180.0, 5.464e-10, 29.740],
        [200.0, 2.789e-10, 37.105],
        [250.0, 7.248e-11, 45.546],
        [300.0, 2.418e-11, 53.628],
        [350.0, 9.518e-12, 53.298],
        [400.0, 3.725e-12, 58.515],
        [450.0, 1.585e-12, 60.828],
        [500.0, 6.967e-13, 63.822],
        [600.0, 1.454e-13, 71.835],
        [700.0, 3.614e-14, 88.667],
        [800.0, 1.170e-14, 124.64],
        [900.0, 5.245e-15, 181.05],
        [1000.0, 3.019e-15, 268.00],
    ]
)
_BASE_M = VALLADO_EXPONENTIAL_TABLE[:, 0] * 1e3
_RHO0 = VALLADO_EXPONENTIAL_TABLE[:, 1]
_SCALE_M = VALLADO_EXPONENTIAL_TABLE[:, 2] * 1e3
_BASE_LIST, _RHO0_LIST, _SCALE_LIST = _BASE_M.tolist(), _RHO0.tolist(), _SCALE_M.tolist()


def exponential_density(altitude_m: ArrayLike) -> Array:
    """Atmospheric density of Vallado's exponential model, kg/m³.

    ρ(h) = ρ0 exp(−(h − h0)/H) with (h0, ρ0, H) the row of Vallado (2013), Table 8-4 whose base
    altitude h0 is the largest one ≤ h (:data:`VALLADO_EXPONENTIAL_TABLE`):

    ========  ==========  ========    ========  ==========  ========
    h0 (km)   ρ0 (kg/m³)  H (km)      h0 (km)   ρ0 (kg/m³)  H (km)
    ========  ==========  ========    ========  ==========  ========
    0         1.225       7.249       180       5.464e-10   29.740
    25        3.899e-2    6.349       200       2.789e-10   37.105
    30        1.774e-2    6.682       250       7.248e-11   45.546
    40        3.972e-3    7.554       300       2.418e-11   53.628
    50        1.057e-3    8.382       350       9.518e-12   53.298
    60        3.206e-4    7.714       400       3.725e-12   58.515
    70        8.770e-5    6.549       450       1.585e-12   60.828
    80        1.905e-5    5.799       500       6.967e-13   63.822
    90        3.396e-6    5.382       600       1.454e-13   71.835
    100       5.297e-7    5.877       700       3.614e-14   88.667
    110       9.661e-8    7.263       800       1.170e-14   124.64
    120       2.438e-8    9.473       900       5.245e-15   181.05
    130       8.484e-9    12.636      1000      3.019e-15   268.00
    140       3.845e-9    16.149
    150       2.070e-9    22.523
    ========  ==========  ========    ========  ==========  ========

    The table (Vallado's fit to the U.S. Standard Atmosphere 1976 and CIRA-72) is continuous
    to 0.14 % at its base altitudes (the largest step at 25 km, below 0.01 % elsewhere). Above
    1000 km the 1000-km row is extrapolated, below 0 km the 0-km row.

    Parameters
    ----------
    altitude_m : (...) array_like
        Altitude above the (spherical) Earth's surface, m.

    Returns
    -------
    (...) ndarray
        Density, kg/m³.
    """
    h = np.asarray(altitude_m, dtype=float)
    k = np.clip(np.searchsorted(_BASE_M, h, side="right") - 1, 0, _BASE_M.size - 1)
    return _RHO0[k] * np.exp(-(h - _BASE_M[k]) / _SCALE_M[k])


def drag_acceleration(
    r_eci: ArrayLike,
    v_eci: ArrayLike,
    ballistic_coefficient_m2_kg: ArrayLike,
    omega_earth: float = OMEGA_EARTH,
) -> Array:
    """Drag acceleration in a co-rotating exponential atmosphere, ECI, m/s².

    a_D = −½ ρ(h) B |v_rel| v_rel (Vallado 2013, Ch. 8), with B = C_D A / m, the velocity
    relative to the atmosphere v_rel = v − ω_⊕ × r, ω_⊕ = ω_⊕ ẑ (the atmosphere turning
    rigidly with the Earth), and ρ from :func:`exponential_density` at the altitude
    h = |r| − R_E over a spherical Earth of radius :data:`formfly.constants.R_EARTH`.

    Parameters
    ----------
    r_eci, v_eci : (..., 3) array_like
        ECI position (m) and velocity (m/s).
    ballistic_coefficient_m2_kg : (...) array_like
        B = C_D A / m, m²/kg (the reciprocal of the "ballistic coefficient" m/(C_D A) some
        texts use).
    omega_earth : float
        Earth's rotation rate about ECI ẑ, rad/s; 0 for an atmosphere at rest in ECI.

    Returns
    -------
    (..., 3) ndarray
        Acceleration, m/s², opposite to v_rel.
    """
    r = np.asarray(r_eci, dtype=float)
    v = np.asarray(v_eci, dtype=float)
    b = np.asarray(ballistic_coefficient_m2_kg, dtype=float)
    if r.ndim == 1 and v.ndim == 1 and b.ndim == 0:  # one state (the plant, every step)
        x, y, z = r.tolist()
        vx, vy, vz = v[0] + omega_earth * y, v[1] - omega_earth * x, float(v[2])
        h = math.sqrt(x * x + y * y + z * z) - R_EARTH
        k = min(max(bisect.bisect_right(_BASE_LIST, h) - 1, 0), len(_BASE_LIST) - 1)
        rho = _RHO0_LIST[k] * math.exp(-(h - _BASE_LIST[k]) / _SCALE_LIST[k])
        f = -0.5 * rho * float(b) * math.sqrt(vx * vx + vy * vy + vz * vz)
        return np.array([f * vx, f * vy, f * vz])
    # v − ω_⊕ẑ × r, written out (np.cross costs more than the rest on one state)
    v_rel = np.stack(
        [v[..., 0] + omega_earth * r[..., 1], v[..., 1] - omega_earth * r[..., 0], v[..., 2]],
        axis=-1,
    )
    rho = exponential_density(np.linalg.norm(r, axis=-1) - R_EARTH)
    speed = np.linalg.norm(v_rel, axis=-1)
    return (-0.5 * rho * b * speed)[..., None] * v_rel
