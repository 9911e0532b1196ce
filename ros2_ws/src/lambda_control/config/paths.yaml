# End-effector paths and the settings of their feedforward (model inversion). SI units; angles in
# degrees where the key says so. Times are relative to the start of the pre-actuation phase.
pre_actuation: 1.0           # s, output held at rest before the motion
post_actuation: 1.0          # s, output held at rest after the motion
bvp_tolerance: 1.0e-6        # solve_bvp collocation tolerance (relative residual)
min_singularity_sin: 0.1     # refuse poses with |sin(beta1 - beta2)| below this (arms near aligned)
min_output_gain: 0.05        # refuse poses where the sleds barely move the tip normal to the rail
tolerances:                  # of the tip error |y - y_d|, a goal's defaults (its FollowPath fields
                             # override them; a path may give its own under the same key)
  path: 0.05                 # m, at every instant of the horizon: beyond it the goal aborts and the
                             # robot is stopped (tracking broke down, or the robot does not move)
  goal: 0.01                 # m, at the end of the horizon (the robot at rest where the path ends;
                             # `make demo` on the exact plant ends the eight with about 4 mm of
                             # vibration)
paths:
  line:                      # rest-to-rest straight line from the home tip position
    type: line
    length: 0.15             # m
    direction_deg: -45.0     # from +x, counter-clockwise (towards +x and -y)
    duration: 1.0            # s
  eight:                     # lemniscate of Gerono centred on the home tip position
    type: eight
    width: 0.10              # m, along x
    height: 0.10             # m, along y
    duration: 2.0            # s, one full figure
