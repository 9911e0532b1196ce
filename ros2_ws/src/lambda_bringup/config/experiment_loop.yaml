# The default deployment (`experiment`, `--deployment loop`): the robot's driver, the observer and
# the law in one real-time thread of one process (lambda_control_loop), with the recorder and the
# trajectory node. An experiment file as a user writes one (docs/nodes.md, "Experiment files"):
# the command line's options override its arguments and goals.
deployment: loop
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
  control_loop:
    package: lambda_control_loop
    executable: control_loop
    managed: true               # the runner configures and activates it (lifecycle services)
    parameters:
      autostart: false
      clock_mode: realtime
      control_law: $(var controller)
      estimator: $(var estimator)
    lockstep_parameters: {clock_mode: lockstep}     # the loop makes the clock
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
