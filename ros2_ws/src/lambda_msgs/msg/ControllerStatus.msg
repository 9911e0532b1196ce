# Status of the controller node, published every status_decimation commands (and on a stop).
#
# header.stamp: stamp of the sensor sample the command answered.
std_msgs/Header header
uint64 state_counter

# Control law in use: "r-nlc", "r-nlc-lqr", "nlc", "pd" or "ff"; state estimator: "ekf" (the
# observer on /lambda/sensors) or "oracle" (the true state from /lambda/ground_truth).
string control_law
string estimator

# MODE_HOLD: no active reference, holding the sled positions. MODE_TRACK: following references.
# MODE_STOPPED: no commands are sent: the measurement stream is stale (deadline missed) or the
# estimator is unhealthy; stop_reason says which. MODE_CALIBRATE: the observer's gauge tare at
# rest after start-up; the sleds are held and references wait until it ends. MODE_INACTIVE:
# the managed controller is inactive: references are refused; after a deactivation it brings
# the sleds smoothly to rest and holds them (commands sent), before its first activation it
# sends none.
uint8 MODE_HOLD=0
uint8 MODE_TRACK=1
uint8 MODE_STOPPED=2
uint8 MODE_CALIBRATE=3
uint8 MODE_INACTIVE=4
uint8 mode
string stop_reason

# Tip tracking error |y - y_d| in m (0 in hold) and error of the independent coordinates, both
# from the estimate (what the controller knows; the true error needs the ground truth), and the
# tip position computed from the estimate (m).
float64 tip_error
float64[] coordinate_error
float64[2] tip_estimate

# Command sent [F1, F2] in N, feedforward part, and whether the law saturated or fell back to the
# safe command (fallback_reason says why; empty when it did not).
float64[2] force
float64[2] force_ff
bool saturated
string fallback_reason

# Wall-clock time spent computing this command (state received -> command published) in s.
float64 compute_time

# Where that time went, in microseconds, phases in order (the controller node: "convert" (the
# message into a reading), "estimate" (the observer), "law" (reference and control law),
# "publish" (the command); the in-process loop: empty, its phases are in LoopStatistics).
string[] phase_names
float32[] phase_us
