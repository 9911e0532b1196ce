# The true state of the lambda robot at one sampling instant (ground truth), published by the
# simulator on /lambda/ground_truth: for evaluation, recording and plots (and the oracle
# estimator of research comparisons), never the controllers' input (that is SensorSample on
# /lambda/sensors). A real robot has it only from an external measurement (camera, tracker).
# All values belong to the same instant.
#
# Conventions: SI units. Planar mechanism in the frame "rail": x along the rail, y normal to it in
# the plane of motion (the loop closes at +y), angles counter-clockwise from +x.
#
# header.stamp: simulation time of the sample (the /clock time in lockstep, the simulator's own
#   time base in real time). header.frame_id: "rail".
std_msgs/Header header

# Sample counter: 0 after start-up or reset, +1 per step. A command must echo it (ActuatorCommand).
uint64 counter

# Sled positions [s1, s2] along the rail in m (home pose: [0.0, 0.35]) and velocities in m/s.
float64[2] sled_position
float64[2] sled_velocity

# Passive joint angles [beta1, beta2] in rad: absolute angle of arm 1 / arm 2 at its base joint,
# measured from +x (home: [pi/3, 2*pi/3]); rates in rad/s.
float64[2] joint_angle
float64[2] joint_rate

# Elastic (modal) coordinates of the simulated plant and their rates: the amplitudes of each arm's
# bending modes pinned at its base and supported at its other joint (see README, "Model"). Each
# shape function is scaled to a largest transverse displacement of 1, so the coordinates are in m
# (arm 1's first coordinate is its tip deflection relative to the base-joint chord).
# elastic_arm[k] is the arm (1 or 2) coordinate k belongs to; the three arrays have equal length.
float64[] elastic_position
float64[] elastic_velocity
uint8[] elastic_arm

# Deformed end-effector position (tip of arm 1) in m, z = 0, and its velocity in m/s.
geometry_msgs/Point tip_position
geometry_msgs/Vector3 tip_velocity

# Sled forces [F1, F2] in N (positive along +x) that were actually applied during the step that
# ended at this sample: after saturation, watchdog ramp and fault handling.
float64[2] applied_force

# Plant status.
uint8 STATUS_OK=0
uint8 STATUS_WATCHDOG=1   # no valid command within the timeout: forces ramped towards zero
uint8 STATUS_FAULT=2      # plant stopped: numerical failure (singular loop, diverging step) or
                          # a sled beyond the rail travel (limit switch); or the drives tripped
                          # on an implausible command (non-finite, beyond 2x the force limit):
                          # forces ramped to zero, latched until /lambda/acknowledge
uint8 STATUS_DRIVES_OFF=3 # drives disabled (managed simulator inactive): commands not applied,
                          # forces ramped to zero
uint8 status
