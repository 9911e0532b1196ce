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
  active_damping:             # r-nlc-lqr: extra force term on [e1, e1'] from LQR on the
    elastic_weight: 0.0       # linearized r-nlc closed loop (state [s, e, s', e'], input: forces)
    elastic_rate_weight: 2.0e+4
    sled_weight: 0.0
    input_weight: 1.0
manual:                       # used when gain_design is 'manual'
  kp: [1600.0, 1600.0, 0.0]   # 1/s^2 (r-nlc, nlc: acceleration per error)
  kd: [72.0, 72.0, -60.0]     # 1/s
  pd_kp: [3400.0, 3400.0]     # N/m (pd law)
  pd_kd: [150.0, 150.0]       # N s/m
  active_damping: [[0.0, 0.0], [0.0, 0.0]]   # N/m, N s/m on [e1, e1'] per sled
