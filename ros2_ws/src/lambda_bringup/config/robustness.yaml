# The Monte Carlo robustness study (`ros2 run lambda_bringup robustness`): which runs, and the
# distribution of robots it draws. Every drawn value changes the simulated plant and its
# sensors only; the controllers, the observer and the feedforward keep the nominal reduced
# model and sensor specification (as on a real robot whose parameters are not known exactly).
plant_model: exact            # the simulated robot: exact (the hardware stand-in) or ffrf
estimator: ekf                # every run from the sensors through the observer
paths: [line, eight]
controllers: [nlc, r-nlc, nlc-lqr, r-nlc-lqr, pd]
samples: 24                   # default N: `make robustness` in about 7 minutes on 2 cores (README)
seed: 2026                    # robot i is drawn from (seed, i): the same robots for any N
# A run fails when it is unstable (the plant, the observer or the law gave up, a metric is not
# finite, or the tip error after the path grew past twice its largest value during the motion)
# or saturated during more than this fraction of the motion.
max_saturated_fraction: 0.1
# Each draw sets robot.yaml keys (dotted) from one random number:
#   scale: [lo, hi]        every key times a factor uniform in [lo, hi]
#   uniform: [lo, hi]      every key set to a value uniform in [lo, hi]
#   integer: [lo, hi]      every key set to an integer uniform in [lo, hi] (inclusive)
#   choice: [a, b], p: [pa, pb]   every key set to a with probability pa, ...
draws:
  tip_mass:                   # end-effector mass +-20 %
    keys: [arm1.tip_mass]
    scale: [0.8, 1.2]
  stiffness:                  # EI +-10 % (Young's modulus of both arms)
    keys: [section.youngs_modulus]
    scale: [0.9, 1.1]
  damping:                    # modal damping ratio 0.5-2 %
    keys: [section.damping_ratio]
    uniform: [0.005, 0.02]
  friction:                   # sled friction level: viscous, Coulomb and breakaway x0.5-x2
    keys: [sleds.friction.viscous, sleds.friction.coulomb, sleds.friction.static]
    scale: [0.5, 2.0]
  drive_time_constant:        # the drives' current loop, 0.5-3 ms
    keys: [sleds.drive.time_constant]
    uniform: [0.0005, 0.003]
  sensor_noise:               # gauge noise and encoder resolution x0.5-x3
    keys: [sensors.strain_gauges.noise, sensors.encoder_resolution]
    scale: [0.5, 3.0]
  gauge_offsets:              # another draw of the gauges' offsets (and of the noise)
    keys: [sensors.seed]
    integer: [1, 1000000]
  extra_delay:                # one extra sample of command delay in a fifth of the robots
    keys: [control.command_delay_samples]
    choice: [1, 2]
    p: [0.8, 0.2]
