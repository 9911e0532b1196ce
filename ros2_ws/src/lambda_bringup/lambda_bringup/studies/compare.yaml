# The offline controller comparison (`ros2 run lambda_bringup compare`): which runs, and the
# robustness cases. Plant changes apply to the simulated plant only; the controllers and the
# feedforward keep the nominal reduced model.
plant_model: exact            # the simulated robot: exact (the hardware stand-in) or ffrf
paths: [line, eight]
controllers: [nlc, r-nlc, r-nlc-lqr, pd]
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
  measurement_noise:           # white noise on every measured state (standard deviations, SI)
    noise: {sled_position: 1.0e-5, sled_velocity: 1.0e-3, elastic_position: 1.0e-4,
            elastic_velocity: 1.0e-2, seed: 1}
