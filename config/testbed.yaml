# flexlink_ros parameter file: the simulated UNM single flexible link testbed.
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
  torque_limit: 2.5         # N m, amplifier peak torque (plant node, always on): above the
                            # 1.98 N m peak of the paper's 90 deg step, so that step is unclipped
servo:
  kp: 1.2579                # N m/rad
  kd: 0.08551               # N m s/rad
  rate: 50.0                # Hz, PD computed with zero-order hold
model:
  type: flexible
  form: lagrangian          # energy-consistent M(q); 'paper' is eq. 3 with constant M
  centrifugal_stiffening: true
  substeps: 2               # RK4 steps per servo period (10 ms; docs/model.md gives the error)
  max_tip_fraction: 0.5     # stop when |tip| > 0.5 L (a 90 deg step bends ~0.4 L)
second_order:               # the paper's identified second-order model (hardware)
  wn: 4.147                 # rad/s
  zeta: 0.145
sensor:
  rate: 0.0                 # Hz, 0 = publish at the servo rate
  encoder_counts: 0         # counts/rev, 0 = ideal encoder
  noise_theta: 0.0          # rad (1 sigma)
  noise_theta_dot: 0.0      # rad/s
  noise_tip: 0.0            # m
  seed: 0
effects: {}                 # hardware effects the nominal model lacks (docs/model.md)
