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


#: Run 128 of ``formfly study random --seed 1 --runs 500``: 1522 kg at 14 mm/s² on 19.5 s nodes
#: (a full-thrust node is 0.28 m/s; the velocity box 1.6 mm/s), a body at 0.48°/s, N = 50.
RUN_128 = {
    "chief.a_km": 8070.325883689907, "chief.e": 0.056774097162262095,
    "chief.i_deg": 68.20071232022097, "chief.raan_deg": 132.13907416036014,
    "chief.argp_deg": 224.9226002715373, "chief.mean_anomaly_deg": 252.2779855066123,
    "target.a_km": 8070.325883689907, "target.e": 0.05673948220866352,
    "target.i_deg": 68.20840406588339, "target.raan_deg": 132.13697407723706,
    "target.argp_deg": 224.9620266357268, "target.mean_anomaly_deg": 252.24470566792976,
    "deputy.mass_kg": 1522.4156764050729,
    "deputy.inertia_kgm2": [1109.7209802029324, 540.973733583277, 1113.1721972067623],
    "deputy.r0_m": [-485.2382279745577, 1182.9963088105821, 611.4764506051297],
    "deputy.v0_mps": [-0.0009061636313350563, 0.0012243329428616465, -0.004029465408102577],
    "deputy.q0": [0.6103101230313144, 0.7883820261625927, 0.07716851176457268,
                  0.004511689407310264],
    "deputy.w0_radps": [0.0016548384823193648, 0.0034099651782058507, 0.00489605907625612],
    "guidance.a_max_mps2": 0.014108707098740217, "guidance.omega_max_deg_s": 0.48048907258843077,
    "guidance.Ts_s": 19.5, "guidance.N": 50, "guidance.box_position_m": 0.02568719678507476,
    "guidance.box_velocity_mps": 0.0015982700562840305, "attitude.T_s": 0.5,
}  # fmt: skip
