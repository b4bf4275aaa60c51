# Concealed-effect bag parameters: the testbed_hardware plant with a 1 deg gear backlash (default 0.2 deg).
# Made from config/testbed_hardware.yaml; see bags/README.md.
# flexlink_ros parameter file: SI units, radians
link:
  length: 0.4572
  width: 0.0762
  thickness: 0.0008128
  youngs_modulus: 69000000000.0
  density: 2700.0
  hub_radius: 0.0508
  tip_mass: 0.05
  structural_damping: 0.01
  stiffness_scale: 1.0
actuator:
  inertia: 0.05
  viscous: 0.005
  coulomb: 0.02
servo:
  kp: 1.2579
  kd: 0.08551
  rate: 50.0
model:
  type: hardware
  form: lagrangian
  centrifugal_stiffening: true
  substeps: 2
  max_tip_fraction: 0.5
sensor:
  rate: 0.0
  encoder_counts: 4096
  noise_theta: 0.0
  noise_theta_dot: 0.005
  noise_tip: 0.0002
  seed: 0
effects: {}
second_order:
  wn: 4.147
  zeta: 0.145
hardware:
  modes: 2
  mode_shape: clamped_free
  higher_mode_damping: 0.005
  max_step: 0.002
  integrator: rk4
  mesh_frequency: 60.0
  mesh_damping: 0.1
  motor_fraction: 0.8
  backlash: 0.017453
  breakaway: 0.026
  stribeck_velocity: 0.05
  stribeck_exponent: 2.0
  current_lag: 0.0008
  torque_limit: 3.0
  dac_bits: 12
  delay: 0.0
  velocity: tachometer
  velocity_filter: 0.0
  sensor_side: hub
  tilt: 0.0
  g: 9.81
  cogging_amplitude: 0.001
  cogging_cycles: 36
  cogging_phase: 0.0
  ripple_amplitude: 0.0
  ripple_cycles: 6
