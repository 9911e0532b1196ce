# What the robot's sensors measured at one sampling instant, published every control period on
# /lambda/sensors: the controllers' only input from the robot (see lambda_hardware.sensors and
# robot.yaml, sensors:). The true state of the same instant is RobotState on
# /lambda/ground_truth (evaluation only).
#
# header.stamp: the instant the sample was taken (robot time: the /clock time in lockstep, the
#   simulator's own time base in real time). header.frame_id: "rail".
std_msgs/Header header

# Sample counter: 0 after start-up or reset, +1 per period. A command must echo it
# (ActuatorCommand.state_counter); the ground truth sample of the same instant has the same one.
uint64 counter

# Sled encoders: positions [s1, s2] along the rail in m, quantized to the encoder resolution.
# No velocities.
float64[2] sled_position

# Strain gauges: surface bending strain, dimensionless (1e-6: one microstrain), positive for
# counter-clockwise bending of the arm (strain = thickness / 2 * curvature). Raw: through the
# anti-alias filter, with noise and the gauge's offset (the receiver tares it at rest). One entry
# per gauge; strain_arm[k] is the arm (1 or 2) gauge k sits on and strain_position[k] its
# distance from that arm's base joint in m. NaN: a channel without a valid reading.
float64[] strain
uint8[] strain_arm
float64[] strain_position

# The drives' force [F1, F2] in N over the period that ended at this sample, from their current
# measurement: the command they executed (after saturation, watchdog ramp and their own lag).
float64[2] drive_force

# Tip accelerometer on arm 1 (optional): [along, across] the arm's tangent at the tip, specific
# force (acceleration minus in-plane gravity) in m/s^2. Empty when the robot has none.
float64[] acceleration

# Drive status, as RobotState.status: 0 ok, 1 watchdog (no valid command: forces ramped to
# zero), 2 fault (plant stopped), 3 drives off (commands not applied, forces ramped to zero).
uint8 STATUS_OK=0
uint8 STATUS_WATCHDOG=1
uint8 STATUS_FAULT=2
uint8 STATUS_DRIVES_OFF=3
uint8 status
