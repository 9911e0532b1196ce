# Motor command for the two sleds, answering one state sample.
#
# header.stamp: the stamp of the RobotState sample this command answers.
std_msgs/Header header

# RobotState.counter of the sample this command answers. The simulator rejects a command whose
# counter is older than the last accepted one (stale) or newer than the last published sample.
uint64 state_counter

# Sled forces [F1, F2] in N, positive along +x: exactly two entries. Saturated by the plant at
# its force limits; a command with another length, NaN or inf is rejected and counted. (Unbounded
# rather than float64[2] so that a malformed command reaches the plant's validation: rclpy does
# not check array sizes before serializing.)
float64[] force
