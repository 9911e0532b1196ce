# The controller's estimate of the reduced model's state, one per command, on /lambda/estimate
# (lambda_control.observer). For monitoring and recording; nothing in the loop subscribes to it.
#
# header.stamp: stamp of the sensor sample the estimate was computed from.
std_msgs/Header header
uint64 counter                 # SensorSample.counter of that sample

# "ekf" (the observer on the sensors) or "oracle" (the true state projected: research option).
string estimator

# Reduced-model coordinates q_i = [s1 (m), s2 (m), elastic coordinates (m)] and their rates
# (m/s), as in ReferenceChunk; variance: the diagonal of the covariance of [q_i; q_i'] (m^2,
# m^2/s^2; zeros for the oracle).
float64[] q
float64[] qd
float64[] variance

# Normalized innovation squared of this update, its windowed mean per measurement (1 when the
# filter is consistent), measurements used and rejected by the gates in this update.
float64 nis
float64 nis_mean
uint32 measurements
uint32 rejected

# Gauges (indices into SensorSample.strain) taken out of the filter as failed.
uint32[] failed_gauges

# ready: the gauge tare at rest is done (before, the controller only holds the sleds).
# healthy false: the controller stops commanding; reason says why.
bool ready
bool healthy
string reason
