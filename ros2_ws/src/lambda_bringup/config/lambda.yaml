# Parameters of every node of an experiment (`--ros-args --params-file` this file).
# Paths that are empty mean the packages' defaults (robot.yaml, controllers.yaml, paths.yaml).
# The loop's period and command delay are the robot's (robot.yaml, control:), not set here.
control_loop:                   # the default deployment: robot, observer and law in one real-time thread
  ros__parameters:
    robot_parameters: ''
    plant_model: exact
    clock_mode: realtime          # the experiment runner sets lockstep with --lockstep
    control_law: r-nlc
    controller_settings: ''
    watchdog_timeout: 0.005
    watchdog_ramp_time: 0.02
    loop_priority: 80             # SCHED_FIFO for the loop thread only (ignored without privileges)
    gil_switch_interval: 0.005
    outbox_size: 2000
    executor: events
simulator:                      # --deployment separate / composed: the robot over topics
  ros__parameters:
    robot_parameters: ''
    plant_model: exact            # exact (geometrically exact beams, drives, friction) or ffrf
    clock_mode: realtime          # the experiment runner sets lockstep with --lockstep
    joint_states_rate_hz: 100.0
    markers_rate_hz: 30.0
    diagnostics_rate_hz: 1.0
    watchdog_timeout: 0.005
    watchdog_ramp_time: 0.02
    lockstep_timeout: 0.1
    loop_reliability: auto        # command subscription: best effort in real time, reliable in lockstep
    executor: events
    realtime_priority: 80         # SCHED_FIFO for the loop's processes (ignored without privileges)
controller:                     # --deployment separate / composed: observer and law over topics
  ros__parameters:
    control_law: r-nlc
    robot_parameters: ''
    controller_settings: ''
    state_timeout: 0.05
    loop_reliability: auto        # state subscription: best effort in real time, reliable on sim time
    executor: events
    realtime_priority: 80
trajectory:
  ros__parameters:
    robot_parameters: ''
    paths_file: ''
    feedforward: stable
    lookahead: 1.0                # s streamed ahead: a trajectory node starved that long goes unnoticed
    lookahead_simulated_time: 10.0
    start_delay: 0.5
    stop_time: 0.5
    state_timeout: 2.0
    executor: events
recorder:
  ros__parameters:
    flush_period: 0.2
    chunk_size: 65536
    compression: zstd
    executor: events
live_view:                      # experiment --live: the Foxglove WebSocket server (ws://localhost:8765)
  ros__parameters:
    address: 127.0.0.1            # 0.0.0.0 only when the viewer runs on another machine
    port: 8765
    max_rate_hz: 50.0             # per topic; the 1 kHz topics are decimated for the viewer
    executor: events
    nice: 10                      # the viewer yields the CPU to the loop when they compete
