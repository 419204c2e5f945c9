# pendulum-deadbeat configuration (all fields optional; these are the defaults).
# Units: s, rad/s, V, rad. See nodes/deadbeat/src/config.rs for every field.
#
# Paper 2 gives no omega_n, zeta or T (docs/deadbeat.md); these are our choices:
# T = 50 ms (50 ticks of the 1 kHz unit) and N = 16, so a disturbance settles in
# N*T = 0.8 s; the smoothing element omega_n = 20 rad/s, zeta = 0.9 is a little
# faster than the pre-stabilised plant's fastest poles (-10) and slow enough
# against T (omega_n*T = 1) to smooth the steps of u. Measured in lockstep with
# the nonlinear model (the harness of tests/lockstep.rs: true angles, this
# config otherwise), from alpha = 0.05 rad at rest: max(|alpha|, |theta|) after
# N*T is 4.3e-3 rad for N = 8 (|V| <= 2.4 V; the shorter sequence swings further
# into the nonlinearity), 1.1e-3 for N = 12 (0.9 V), 1.4e-4 for N = 16 (0.6 V).
horizon: 16                # N samples to settle (>= n+2 = 6; 6 is the unique minimum-time solution)
period_s: 0.05             # T, deadbeat sample period [s]; a whole number of unit ticks
omega_n: 20.0              # smoothing element natural frequency [rad/s]
zeta: 0.9                  # smoothing element damping ratio
unit_rate_hz: 1000.0       # the unit's sample rate [Hz] (1..2000)
actuation_delay_ticks: 1   # a command acts from the tick after its sample (unit/simulator semantics); predicted over
# Pre-stabilising poles [re, im] in rad/s: the roots of (s+10)^2 (s^2+4s+16), paper eq. 17.
poles: [[-10.0, 0.0], [-10.0, 0.0], [-2.0, 3.4641016151377544], [-2.0, -3.4641016151377544]]
input_weight: 1.0          # r on v_k^2 (N > 6)
state_weights: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]   # Q on e_1..e_N (theta, alpha, theta', alpha', w, w'/omega_n)
resolve_min_horizon: 6     # re-solve from the measured state while >= this many samples remain; then follow the plan
resolve_tail: true         # with resolve_min_horizon 6: re-solve the last 5 samples by least squares too
input_limit_v: 10.0        # |u_k| bound on the deadbeat input [V] (clarabel when active); null for none
voltage_limit_v: 10.0      # clamp on the motor voltage [V]
disturbance_threshold: 0.02  # a settled error above this starts a new episode [rad]
disturbance_rate_weight_s: 0.1  # weight of the rates in that error [s]
fall_angle_deg: 40.0       # |alpha| above this while balancing: back to swing-up
balance: deadbeat          # deadbeat | lq (the comparison)
observer: model            # model: rates from the controller's Kalman observer on the angles | none: the joint state's rates
observer_accel_noise: 2.0  # rad/s^2, unmodelled acceleration std
observer_meas_noise: 0.003 # rad, angle measurement std
# (tests/loop.rs, the whole loop with the estimator at 30 Hz, tap of 0.5 rad/s: with the
# estimator's own rates the deadbeat never settles (residual 139 % of the peak); with this
# observer 6 % — 2 rad/s^2 / 3 mrad; 5 / 1e-3 gave 19 %, 1 / 1e-3 gave 8.6 %.)
lq_q: [5.0, 50.0, 0.5, 0.5]  # LQ weights on [theta, alpha, theta', alpha'] (balance: lq)
lq_r: 1.0                  # LQ input weight [1/V^2]
swing_up:
  energy_gain: 20000.0     # (rad/s^2)/J of missing pendulum energy (saturates until E is near E_ref)
  max_accel: 40.0          # rad/s^2
  arm_gain: 20.0           # (rad/s^2)/rad towards the arm set-point
  arm_rate_gain: 4.0       # (rad/s^2)/(rad/s)
  catch_angle_deg: 15.0    # hand over to balance below this |alpha|
  energy_offset: 0.0005    # J above upright-at-rest, compensates damping
