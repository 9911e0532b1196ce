# Timing of the robot's control loop over one reporting window, published by the simulator (or a
# hardware driver) at its diagnostics rate on /lambda/loop_statistics. Recorded with every run, so
# any recording can be audited: the windows of a time range give exact figures for that range.
#
# header.stamp: sample time of the last step in the window.
std_msgs/Header header

# "realtime" or "lockstep".
string clock_mode

# Samples published in this window: counters first_counter .. last_counter.
uint64 first_counter
uint64 last_counter

# Real time: timer periods skipped because a step started late. Lockstep: 0.
uint32 overruns

# Steps at which the command answering the previous sample had not arrived (real time: by the
# sampling instant that latches it; lockstep: within lockstep_timeout). Counted only while the
# loop is closed (after the first accepted command since start-up or reset).
uint32 deadline_misses

# Latency in microseconds from publishing sample k to receiving the (valid) command answering k,
# one entry per command received in this window.
float32[] latency_us

# Compute time of each step in microseconds (integration + publication of the state).
float32[] step_time_us

# Commands rejected in this window (non-finite, wrong length, stale or future counter).
uint32 commands_rejected

# Time of each phase of the loop in this window, in microseconds (median, 99th percentile and
# maximum over the window's periods), phases in loop order. The in-process control loop:
# "read" (the driver's sensors and state), "estimate" (the observer), "law" (reference and
# control law), "write" (supervision and the command to the driver), "integrate" (the
# simulated plant's period), "handoff" (the period's record, with the arms' shape for the
# markers at their rate, to the publisher thread). The
# simulator: "integrate" and "publish". Empty when the source does not time its phases.
string[] phase_names
float32[] phase_p50_us
float32[] phase_p99_us
float32[] phase_max_us

# Records of this window the loop dropped because its publisher thread fell behind (bounded
# queue, oldest dropped first): samples missing from the topics, never from the loop.
uint32 dropped
