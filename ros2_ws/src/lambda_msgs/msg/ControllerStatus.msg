# Per-step status of the controller node, published for every command it sends.
#
# header.stamp: stamp of the state sample the command answered.
std_msgs/Header header
uint64 state_counter

# Control law in use: "r-nlc", "r-nlc-lqr", "nlc" or "pd".
string control_law

# MODE_HOLD: no active reference, holding the sled positions. MODE_TRACK: following references.
# MODE_STOPPED: the state stream is stale (deadline missed), no commands are sent.
uint8 MODE_HOLD=0
uint8 MODE_TRACK=1
uint8 MODE_STOPPED=2
uint8 mode

# Tip tracking error |y - y_d| in m (0 in hold) and error of the independent coordinates.
float64 tip_error
float64[] coordinate_error

# Command sent [F1, F2] in N, feedforward part, and whether the law saturated or fell back to the
# safe command (fallback_reason says why; empty when it did not).
float64[2] force
float64[2] force_ff
bool saturated
string fallback_reason

# Wall-clock time spent computing this command (state received -> command published) in s.
float64 compute_time
