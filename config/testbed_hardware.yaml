# flexlink_ros parameter file: the UNM testbed on the hardware-grade plant (flexlink_ros.hardware).
# The same link, actuator and servo as testbed.yaml; model.type hardware selects the independent,
# more physical plant configured by the hardware section below (see docs/hardware_plant.md).
# SI units and radians throughout. The paper's parameter table is lost; this set is built from the
# link's dimensions (aluminium) and calibrated so that a second-order fit of the simulated 90 deg step
# (50 Hz ZOH PD, Coulomb friction on) gives wn = 4.147 rad/s, zeta = 0.145 as the paper measured.
link:
  length: 0.4572            # m, free length L
  width: 0.0762             # m
  thickness: 0.0008128      # m (0.032 in)
  youngs_modulus: 69.0e9    # Pa, aluminium
  density: 2700.0           # kg/m^3
  hub_radius: 0.0508        # m, r: clamp offset from the motor axis
  tip_mass: 0.050           # kg, Mt
  structural_damping: 0.01  # damping ratio of the clamped mode
actuator:
  inertia: 0.050            # kg m^2, Jm (motor, hub and clamp)
  viscous: 0.005            # N m s/rad, bv
  coulomb: 0.020            # N m, cd (sliding friction)
servo:
  kp: 1.2579                # N m/rad
  kd: 0.08551               # N m s/rad
  rate: 50.0                # Hz, PD computed with zero-order hold
model:
  type: hardware            # the hardware-grade plant (section hardware); flexible: eq. 3
  form: lagrangian          # energy-consistent M(q); 'paper' is eq. 3 with constant M
  centrifugal_stiffening: true
  substeps: 2               # RK4 steps per servo period (10 ms; see README for the error)
  max_tip_fraction: 0.5     # stop when |tip| > 0.5 L (a 90 deg step bends ~0.4 L)
second_order:               # the paper's identified second-order model (hardware)
  wn: 4.147                 # rad/s
  zeta: 0.145
sensor:
  rate: 0.0                 # Hz, 0 = publish at the servo rate
  encoder_counts: 4096      # counts/rev (1024-line quadrature encoder)
  noise_theta: 0.0          # rad (1 sigma) before the counter
  noise_theta_dot: 0.005    # rad/s, tachometer noise
  noise_tip: 0.0002         # m, tip sensor noise
  seed: 0
effects: {}                 # (today's plant only; the hardware plant's effects are below)
hardware:
  modes: 2                  # flexible modes of the link, 1..4
  mode_shape: clamped_free  # eigenfunctions with the tip mass; polynomial: eq. 3's phi (1 mode)
  higher_mode_damping: 0.005  # damping ratio of modes 2..N (mode 1: link.structural_damping)
  integrator: rk4           # rk4, or exponential (Lawson RK4, exact on the stiff linear part)
  max_step: 0.002           # s, longest integration step
  mesh_frequency: 60.0      # Hz, motor side ringing on the mesh with the hub held; 0 = rigid
  mesh_damping: 0.1         # damping ratio of the locked mesh
  motor_fraction: 0.8       # share of actuator.inertia on the motor side of the mesh
  backlash: 0.0035          # rad, total dead band (0.2 deg)
  breakaway: 0.026          # N m, static friction (Stribeck peak), >= actuator.coulomb
  stribeck_velocity: 0.05   # rad/s
  stribeck_exponent: 2.0
  current_lag: 0.0008       # s, current-loop time constant (200 Hz bandwidth)
  torque_limit: 3.0         # N m, amplifier saturation (0 = none)
  dac_bits: 12              # torque-command DAC over +-torque_limit (0 = ideal)
  delay: 0.0                # s, transport delay of the command
  velocity: tachometer      # or difference: backward difference of the quantised angle
  velocity_filter: 0.0      # s, first-order filter on the difference
  sensor_side: hub          # hub or motor: where encoder and tachometer sit
  tilt: 0.0                 # rad, axis tilt from vertical (gravity in the plane of motion)
  g: 9.81                   # m/s^2
  cogging_amplitude: 0.001  # N m
  cogging_cycles: 36        # per motor turn
  cogging_phase: 0.0        # rad
  ripple_amplitude: 0.0     # torque ripple, fraction of the motor torque
  ripple_cycles: 6          # per motor turn
