# Lambda robot: the project's default parameter set. SI units (m, kg, s, N, Pa, rad unless a key
# says degrees). Published parameters of the real robot are not available to us, so these values are
# a documented assumption (see README, "Model"); every physical number of the stack lives here.
rail:
  travel: [-0.5, 0.7]          # allowed sled positions along x, m
sleds:
  mass: 2.0                    # each sled, kg
  force_limit: 60.0            # |F1|, |F2| <= this, N
  home: [0.0, 0.35]            # home positions of sled 1 and sled 2, m
  friction:                    # plant-only disturbance; controllers never model it
    enabled: false
    viscous: 4.0               # N s/m
    coulomb: 1.5               # N
    smoothing_velocity: 0.002  # m/s, Coulomb force = coulomb * tanh(v / smoothing_velocity)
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
control:                      # the sampled loop of the drives; every node and study derives from it
  period: 0.001                # s, one state sample and one command per period
  command_delay_samples: 1     # the command answering sample k acts over [t_(k+1), t_(k+2)]
simulation:
  step: 0.0005                 # fixed integration step, s (a whole number of steps per period)
