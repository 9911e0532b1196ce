# `--deployment composed` (`--composed`): the simulator and controller nodes in one process
# sharing one executor, with the recorder and the trajectory node. An experiment file as a user
# writes one (docs/nodes.md, "Experiment files").
deployment: composed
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
  simulator+controller:
    package: lambda_bringup
    executable: composed
    nodes: [simulator, controller]  # the process's nodes, activated in this order
    managed: true
    parameters:                 # per node (-p simulator:clock_mode:=realtime)
      simulator: {autostart: false, clock_mode: realtime}
      controller:
        autostart: false
        control_law: $(var controller)
        estimator: $(var estimator)
    lockstep_parameters:        # the simulator makes the clock: sim time is the controller's
      simulator: {clock_mode: lockstep}
      controller: {use_sim_time: true, state_timeout: 1.0}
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
