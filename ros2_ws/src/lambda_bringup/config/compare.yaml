# The offline controller comparison (`ros2 run lambda_bringup compare`): which runs, and the
# robustness cases. Plant changes apply to the simulated plant only; the controllers, the
# observer and the feedforward keep the nominal reduced model and sensor specification. Every
# case runs with the observer (estimator ekf) unless it says otherwise.
plant_model: exact            # the simulated robot: exact (the hardware stand-in) or ffrf
paths: [line, eight]
controllers: [nlc, r-nlc, nlc-lqr, r-nlc-lqr, pd]
post_actuation: 3.0           # s held at rest after each path (a goal's, paths.yaml: 1 s): the
                              # first mode decays with a time constant of ~9 s at 1 % damping,
                              # ~0.6 s with active damping; the metrics after the path need it
oscillation_floor_case: without_friction   # its ff run (no feedback, no friction) gives each
                                           # path's oscillation floor (compare.json)
cases:
  nominal: {}
  without_friction:            # the exact plant with its sled friction off: the model error alone
    plant_set: {exact_plant.friction: false}
  tip_mass_plus_20pct:
    plant_scale: {arm1.tip_mass: 1.2}
  stiffness_minus_10pct:
    plant_scale: {section.youngs_modulus: 0.9}
  sled_friction:               # the ffrf plant's friction switch (the exact plant has friction)
    plant_set: {sleds.friction.enabled: true}
  sensor_noise_x3:             # noisier sensors than the observer is tuned for (it keeps its nominal tuning)
    plant_set: {sensors.strain_gauges.noise: 6.0e-6, sensors.encoder_resolution: 3.0e-6}
  oracle:                      # the true state instead of the observer: a research comparison
    estimator: oracle
