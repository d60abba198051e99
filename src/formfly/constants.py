"""Physical constants used throughout formfly, in SI units."""

#: Earth's gravitational parameter, m³/s², the paper's 3.986e5 km³/s² (Wu et al. 2010, §4).
MU_EARTH = 3.986e14
#: Earth's equatorial radius, m (WGS-84); a perigee below it is rejected.
R_EARTH = 6378.137e3
#: Standard gravity, m/s², for propellant mass from I_sp.
G0 = 9.81
#: Earth's J2 zonal harmonic (EGM2008), for the Monte Carlo plant's perturbation.
J2_EARTH = 1.08262668e-3
