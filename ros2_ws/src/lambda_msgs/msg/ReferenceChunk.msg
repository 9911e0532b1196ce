# A run of consecutive samples of the feedforward trajectory (desired motion and inputs of the
# reduced model), streamed ahead of time on /lambda/reference. Chunks rather than one message per
# sample: at 1 kHz, per-message costs (executor, serialization, transport) dominated the CPU of the
# trajectory node, the controller and the recorder.
#
# header.stamp: the time the first sample applies to. Sample j applies at header.stamp +
# time_offset[j] (the controller interpolates between samples by this time, so transport jitter
# never misaligns the reference). header.frame_id: "rail".
std_msgs/Header header

# Goal the samples belong to (0 = none); a new goal replaces what the controller had buffered.
uint32 goal_id

uint8 PHASE_PRE=0      # pre-actuation: output at rest, internal dynamics already driven
uint8 PHASE_MOTION=1
uint8 PHASE_POST=2     # post-actuation: output at rest, internal dynamics settling
uint8 PHASE_STOP=3     # smooth stop after a cancel

# N samples. time_offset (s, increasing, first 0) and phase: N entries each.
float64[] time_offset
uint8[] phase

# Number of independent coordinates n of the reduced model (q_i = [s1, s2, elastic...]).
uint32 n_coordinates

# Row-major N x n: desired independent coordinates q_i = [s1 (m), s2 (m), elastic coordinates of
# the reduced model (m, same scaling as RobotState.elastic_position)], first and second time
# derivatives.
float64[] q
float64[] qd
float64[] qdd

# Row-major N x 2: desired dependent coordinates [beta1, beta2] (rad); feedforward sled forces
# [F1, F2] (N); desired end-effector position [x, y] (m) and velocity (m/s).
float64[] joint_angle
float64[] force_ff
float64[] tip_position
float64[] tip_velocity

# The controller checks every length and value and rejects (and counts) a malformed chunk whole.
