# One sample of the feedforward trajectory (desired motion and inputs of the reduced model).
#
# header.stamp: the time this sample applies to (the controller interpolates between samples by
# this stamp, so transport jitter never misaligns the reference). header.frame_id: "rail".
std_msgs/Header header

# Goal this sample belongs to (0 = none) and the phase of the motion it lies in.
uint32 goal_id
uint8 PHASE_PRE=0      # pre-actuation: output at rest, internal dynamics already driven
uint8 PHASE_MOTION=1
uint8 PHASE_POST=2     # post-actuation: output at rest, internal dynamics settling
uint8 PHASE_STOP=3     # smooth stop after a cancel
uint8 phase

# Desired independent coordinates q_i = [s1 (m), s2 (m), elastic coordinates of the reduced
# model (m, same scaling as RobotState.elastic_position)] with first and second time derivatives.
float64[] q
float64[] qd
float64[] qdd

# Desired dependent coordinates [beta1, beta2] in rad (two entries).
float64[] joint_angle

# Feedforward sled forces [F1, F2] in N from the model inversion (two entries). Array lengths
# are checked by the controller, which rejects and counts malformed samples.
float64[] force_ff

# Desired end-effector position (m) and velocity (m/s), z = 0.
geometry_msgs/Point tip_position
geometry_msgs/Vector3 tip_velocity
