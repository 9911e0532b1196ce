# Control laws and their gain design. SI units. All laws act on the reduced model
# q_i = [s1 (m), s2 (m), e1 (m)]; see README "Controllers" for the sign conventions.
# The sampling period and command delay the gains are designed for are the robot's
# (robot.yaml, control:).
gain_design: lqr              # 'lqr' (weights below) or 'manual' (gains below)
lqr:                          # LQR on the error dynamics, one design method for every law
  sled:                       # double integrator e_s'' = v_s, per sled
    position_weight: 2.56e+6
    velocity_weight: 2.0e+3
    input_weight: 1.0
  elastic:                    # r-nlc's elastic gains: same cost, structured (diagonal) gains
    position_weight: 0.0
    velocity_weight: 1.0e+5
    input_weight: 1.0
  active_damping:             # r-nlc-lqr, nlc-lqr: extra force term on [e1, e1'] from LQR on the
    elastic_weight: 0.0       # linearized r-nlc (nlc) closed loop (state [s, e, s', e'], input: forces)
    elastic_rate_weight: 2.0e+4
    sled_weight: 0.0
    input_weight: 1.0
manual:                       # used when gain_design is 'manual'
  kp: [1600.0, 1600.0, 0.0]   # 1/s^2 (r-nlc, nlc: acceleration per error)
  kd: [72.0, 72.0, -60.0]     # 1/s
  pd_kp: [3400.0, 3400.0]     # N/m (pd law)
  pd_kd: [150.0, 150.0]       # N s/m
  active_damping: [[0.0, 0.0], [0.0, 0.0]]   # r-nlc-lqr: N/m, N s/m on [e1, e1'] per sled
  active_damping_nlc: [[0.0, 0.0], [0.0, 0.0]]   # nlc-lqr, the same
friction_feedforward:         # sled friction the laws add at the desired sled velocity (the plant's law,
                              # lambda_dynamics.friction): ff and any law with observer.disturbance_compensation
                              # false (d_hat holds the friction otherwise). Identified on the exact plant by
                              # `ros2 run lambda_bringup identify_friction` (fit through both sleds' sweeps,
                              # RMS residual 6.3 mN; the plant: 5.0, 1.5, 2.0, 0.01)
  enabled: false              # off by default: on a robot without friction the model drives the sleds away
                              # (ff on the exact plant without friction: the observer trips 1.8 s into the
                              # line), and the studies run such robots (compare's without_friction case and
                              # oscillation floor, the ffrf plant); the feedback laws compensate d_hat instead
  viscous: 5.015              # N s/m
  coulomb: 1.498              # N, the sliding level
  static: 1.987               # N, the Stribeck peak level (breakaway)
  stribeck_velocity: 0.01025  # m/s, how fast the friction falls from static to coulomb
  smoothing_velocity: 0.002   # m/s, the smooth sign tanh(v / smoothing_velocity): the plant's regularization,
                              # not identified (the sweeps run far above it); sets how softly the sign turns at rest
observer:                     # the extended Kalman filter (lambda_control.estimation); the reason for each value:
  tare_samples: 200           # 0.2 s at rest averaged for the gauge offsets: 2 ue noise -> 0.14 ue offset error
  rest_tolerance: 5.0e-6      # m the encoders may move during the tare (5 resolution steps)
  sled_acceleration_noise: 0.5      # m/s^2: what d (below) is too slow for: friction's reversals, ~1 N on ~2.3 kg
  # The two below set how fast the elastic estimate follows the gauges. They are chosen so that the loop with
  # the observer is stable on the plant for every law along both paths (gain_design.stability_along with the
  # observer, tested): with 5.0 and 1.0e-6 the gauges pass the plant's 45 Hz mode into e1' and the active
  # damping laws drive it unstable (damping -0.6 %) -- observation spillover.
  elastic_acceleration_noise: 2.0   # m/s^2 on e1'': what one shape function misses (higher modes, axial stiffening)
  gauge_model_noise: 3.0e-6   # strain added to the gauges' own noise: the higher modes' strain (spillover)
  # Sled disturbance forces d (N, one per sled: Mbar q'' = fbar + Bbar (u + d)), a random walk seen by the encoders
  disturbance_noise: 5.0      # N/sqrt(s): d_hat settles on a force step in 20-50 ms, 0.08 N noise at rest; 10: 2x noise
  disturbance_initial_sigma: 2.0    # N: up to the breakaway friction at start-up
  disturbance_compensation: true    # every feedback law subtracts d_hat from its command (false: estimated, not used)
  initial_sigma: [1.0e-5, 5.0e-3, 1.0e-3, 5.0e-2]   # s (m), e1 (m), s' (m/s), e1' (m/s) at start-up
  gate: 5.0                   # standard deviations: a gauge reading further from its prediction is skipped
  fault_gate: 20.0            # standard deviations: beyond this a gauge counts as faulty (model error stays below ~13)
  encoder_gate: 1.0e-3        # m: an encoder reading this far from its prediction is a glitch (1 m/s unpredicted)
  fail_samples: 20            # consecutive faulty (or non-finite) samples that take a gauge out (or stop on an encoder)
  stuck_samples: 50           # bit-identical readings of a noisy gauge that mark it stuck
  nis_window: 200             # samples (0.2 s) of normalized innovation squared averaged for the health check
  nis_limit: 10.0             # mean NIS per measurement above which the filter is inconsistent (1 = consistent)
