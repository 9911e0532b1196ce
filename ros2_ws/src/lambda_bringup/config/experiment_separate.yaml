# `--deployment separate`: simulator and controller as two processes over topics (what a
# controller on another host needs), with the recorder and the trajectory node. An experiment
# file as a user writes one (docs/nodes.md, "Experiment files").
deployment: separate
parameter_file: ''              # empty: the package's lambda.yaml (--params overrides it)
arguments:
  controller: r-nlc
  estimator: ekf
  lockstep: false
  live: false
goals:
  - path: eight
nodes:                          # one process each, started in this order, named by its key
  recorder:                     # stopped last, so it records the stop and takes its backlog
    package: lambda_recording
    executable: record
    parameters:                 # the runner adds output, run_description and the topics
      drain_time: 20.0          # s: the most it takes for its backlog after the others stopped
    lockstep_parameters: {use_sim_time: true}
  simulator:                    # activated before the controller (file order)
    package: lambda_robot_sim
    executable: simulator
    managed: true
    parameters: {autostart: false, clock_mode: realtime}
    lockstep_parameters: {clock_mode: lockstep}     # the simulator makes the clock
  controller:
    package: lambda_controller
    executable: controller
    managed: true
    parameters:
      autostart: false
      control_law: $(var controller)
      estimator: $(var estimator)
    # lockstep: the stream pauses whenever a process is slow (the simulator waits for the
    # command), so its wall-clock stale-state deadline must be much longer
    lockstep_parameters: {use_sim_time: true, state_timeout: 1.0}
  trajectory:
    package: lambda_controller
    executable: trajectory
    parameters:
      recorder_nodes: [recorder]    # a goal streams once the recorder reads the references
    # on simulated time its action server runs on the SingleThreadedExecutor: with the
    # EventsExecutor it left goal requests unanswered in lockstep (docs/known-issues.md)
    lockstep_parameters: {use_sim_time: true, executor: single}
  live_view:                    # --live: every topic over the Foxglove WebSocket protocol
    package: lambda_bringup
    executable: live_view
    enabled: $(var live)
    lockstep_parameters: {use_sim_time: true}
