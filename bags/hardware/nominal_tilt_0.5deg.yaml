# Concealed-effect bag parameters: the hardware plant with only the nominal model's physics
# and the motor axis tilted 0.5 deg from vertical. Written by scripts/bags/nominal_hardware_params.py; see bags/README.md.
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
  torque_limit: 2.5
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
  encoder_counts: 0
  noise_theta: 0.0003
  noise_theta_dot: 0.003
  noise_tip: 0.0002
  seed: 0
  velocity: tachometer
effects: {}
second_order:
  wn: 4.147
  zeta: 0.145
hardware:
  modes: 1
  mode_shape: polynomial
  higher_mode_damping: 0.005
  max_step: 0.002
  integrator: rk4
  mesh_frequency: 0.0
  mesh_damping: 0.1
  motor_fraction: 0.8
  backlash: 0.0
  breakaway: 0.0
  stribeck_velocity: 0.05
  stribeck_exponent: 2.0
  current_lag: 0.0
  torque_limit: 0.0
  dac_bits: 0
  delay: 0.0
  velocity: tachometer
  velocity_filter: 0.0
  sensor_side: hub
  tilt: 0.0087266
  g: 9.81
  cogging_amplitude: 0.0
  cogging_cycles: 36
  cogging_phase: 0.0
  ripple_amplitude: 0.0
  ripple_cycles: 6
