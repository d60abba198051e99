"""Scenarios of the random study that the tests fly again, as `--set` keys: each a run
that exposed a defect (the docstring of each test says which)."""

#: Run 296 of ``formfly study random --seed 2 --runs 500``: an e = 0.09 chief at 7394 km, the
#: deputy 2 km off and 0.24 m/s from the target, a_max = 0.66 mm/s², Ts = 18 s. Its natural
#: motion drifts 164 km from the target by N = 1000 and 188 km by N = 1100.
RUN_296 = {
    "chief.a_km": 7393.524395186568, "chief.e": 0.09188947287790424,
    "chief.i_deg": 151.4906018960424, "chief.raan_deg": 335.5219935756066,
    "chief.argp_deg": 187.9374306139598, "chief.mean_anomaly_deg": 251.90810683866314,
    "target.a_km": 7393.524395186568, "target.e": 0.09189183140696856,
    "target.i_deg": 151.4918585537377, "target.raan_deg": 335.52221032970834,
    "target.argp_deg": 187.9368566337116, "target.mean_anomaly_deg": 251.90788290269543,
    "deputy.mass_kg": 49.26811612304222,
    "deputy.inertia_kgm2": [3.7398643381740926, 2.4621488487996515, 2.527177471574939],
    "deputy.r0_m": [1802.191117305326, 203.23901970802854, 768.5957291692489],
    "deputy.v0_mps": [-0.06549307005570218, -0.106805593615633, -0.20393429719242642],
    "deputy.q0": [-0.5369326447262712, -0.4213073158975847, 0.23869240645654488,
                  0.690817932380456],
    "deputy.w0_radps": [-0.002279757738523775, -0.00012435487810449216,
                        -0.004197982231964596],
    "guidance.a_max_mps2": 0.00065642753056321, "guidance.omega_max_deg_s": 2.7301484678271497,
    "guidance.Ts_s": 18.0, "guidance.box_position_m": 0.11800598692762454,
    "guidance.box_velocity_mps": 0.00021957101779187944, "attitude.T_s": 0.5,
}  # fmt: skip
