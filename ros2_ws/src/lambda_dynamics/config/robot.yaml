# Lambda robot: the project's default parameter set. SI units (m, kg, s, N, Pa, rad unless a key
# says degrees). Published parameters of the real robot are not available to us, so these values are
# a documented assumption (see README, "Model"); every physical number of the stack lives here.
rail:
  travel: [-0.5, 0.7]          # allowed sled positions along x, m
sleds:
  mass: 2.0                    # each sled, kg
  force_limit: 60.0            # |F1|, |F2| <= this, N
  home: [0.0, 0.35]            # home positions of sled 1 and sled 2, m
  friction:                    # plants only; controllers never model it (assumed values)
    enabled: false             # in the ffrf plant (the exact plant: exact_plant.friction)
    viscous: 5.0               # N s/m
    coulomb: 1.5               # N, sliding friction
    static: 2.0                # N, breakaway force (Stribeck peak)
    stribeck_velocity: 0.01    # m/s, how fast the friction falls from static to coulomb
    smoothing_velocity: 0.002  # m/s, regularization of the sign: tanh(v / smoothing_velocity)
  drive:                       # each sled's drive (exact plant): current loop + resolution
    time_constant: 0.001       # s, first-order lag of the force behind the command
    force_resolution: 0.01     # N, commands are quantized to this step
    max_slew_rate: 1.2e+5      # N/s, the fastest command change the drive takes: its whole range
                               # (2 x force_limit) per time_constant, the current loop's own slew;
                               # a command changing faster trips the drives
arm1:                          # long arm, hinged to sled 1, end-effector at its tip
  length: 0.70
  joint_position: 0.35         # distance from arm 1's base to the revolute joint with arm 2, m
  tip_mass: 0.10               # end-effector point mass, kg
arm2:                          # short arm, hinged to sled 2 and to arm 1 at joint_position
  length: 0.35
section:                       # both arms: aluminium strips bending in the plane of motion
  youngs_modulus: 7.0e+10      # Pa
  density: 2700.0              # kg/m^3
  width: 0.020                 # out of plane, m
  thickness: 0.0015            # in plane, m
  damping_ratio: 0.01          # modal damping ratio of every shape function
fe:
  n_elements: 16               # Euler-Bernoulli elements per arm
gravity: [0.0, 0.0]            # in-plane gravity vector [g_x, g_y], m/s^2 (horizontal plane: zero)
models:                        # one builder, two configurations (never two hand-written models)
  plant:                       # what the simulator integrates
    arm1_modes: 4
    arm2_modes: 2
    damping: true
    friction: true             # applied only if sleds.friction.enabled
  reduced:                     # what the controllers and the feedforward use (q_i in R^3)
    arm1_modes: 1
    arm2_modes: 0
    damping: true
    friction: false
exact_plant:                   # geometrically exact plant (Exudyn, ANCF cable elements)
  arm1_elements: 16            # elements of arm 1 (a node lands at joint_position)
  arm2_elements: 8
  friction: true               # sled friction (sleds.friction) on
  drives: true                 # sled forces through the drives (sleds.drive)
  spectral_radius: 0.9         # generalized-alpha rho_inf (1: no numerical damping)
  newton_relative_tolerance: 1.0e-5   # the third modified-Newton iteration lands there; 1e-6 costs a
                                      # fourth (12 % more) and moves the tip by 0.1 um; tighter than
                                      # 1e-6 stalls on these thin strips (EA/EI ~ 5e6)
  newton_absolute_tolerance: 1.0e-6   # N
  step: 0.001                  # s, fixed integration step (a whole number per control period): one
                               # step per period, whose metrics are within 0.35 % of a 0.125 ms step's
                               # (tests/integration/test_convergence.py, docs/realtime.md)
sensors:                       # what the robot measures (lambda_hardware.sensors); the controllers see only this
  ideal: false                 # true: exact values (no quantization, noise, offsets, filter), for tests
  seed: 1                      # noise and gauge offsets are drawn from this seed
  encoder_resolution: 1.0e-6   # m, sled position encoders (positions only, no velocities)
  strain_gauges:               # surface bending strain (h/2) * curvature, positive for counter-clockwise bending
    arm: [1, 1, 1, 2]          # arm (1 or 2) of each gauge
    position: [0.15, 0.40, 0.70, 0.40]   # along its arm, fraction of the arm's length from the base joint
    noise: 2.0e-6              # strain, standard deviation of the white noise
    offset: 10.0e-6            # strain, standard deviation of each gauge's constant offset (drawn once)
    filter_corner: 300.0       # Hz, first-order anti-alias filter (before sampling)
  accelerometer:               # tip of arm 1, 2 axes in the tip frame (along, across the arm)
    enabled: false
    noise: 0.02                # m/s^2, standard deviation of the white noise
control:                      # the sampled loop of the drives; every node and study derives from it
  period: 0.001                # s, one state sample and one command per period
  command_delay_samples: 1     # d >= 1: the command answering sample k acts over [t_(k+d), t_(k+d+1)]
                               # (lambda_hardware CommandSupervisor: the one delay line)
  late_stop:                   # a loop that knows it is late (the in-process loop, real time): more
    miss_share: 0.75           # sampling instants without a fresh command than this share of the
    window: 2.0                # last window (s) -> a controlled stop, its reason latched. A loop
                               # whose period costs more than the period misses most instants; one
                               # on a loaded 2-vCPU VM misses bursts of up to about half a 2 s
                               # window and still tracks (docs/realtime.md, "late stop")
simulation:
  step: 0.0005                 # fixed integration step of the ffrf plant (RK4), s (a whole number of
                               # steps per period)
