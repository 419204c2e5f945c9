# Rotary (Furuta) pendulum of the Quanser QUBE-Servo 2 class, SI units.
#
# Sources: the parameter set of Quanser's QUBE-Servo 2 rotary-pendulum course
# material (qube2_rotpen_param.m / QUBE-Servo 2 User Manual), as quoted in
# docs/model.md: R_m = 8.4 ohm, k_t = k_m = 0.042, arm 0.095 kg /
# 0.085 m, pendulum 0.024 kg / 0.129 m, damping 0.0015 / 0.0005. The rotor
# inertia 4.0e-6 kg m^2 and the hub 0.0106 kg, radius 0.0111 m
# (J_h = m r^2 / 2 = 6.5e-7 kg m^2) are that manual's too. Rod inertias are the
# thin-rod formula m L^2 / 12 (Quanser's choice for both rods). Encoders are
# paper 2's (Kim, Kim, Lee): 2000 pulses/rev on the arm, 1024 on the pendulum,
# read in quadrature (x4 counts). The QUBE's own encoders are 512 lines (2048
# counts/rev); paper 2's are used because the issue asks for them.
#
# One deliberate deviation: the pendulum damping. The course file's
# D_p = 5e-4 N m s/rad gives this 24 g pendulum a free-decay time constant
# 2 J^_p / D_p = 0.53 s (amplitude halves in 0.37 s), whereas a real QUBE
# pendulum swings freely for tens of seconds; with it no energy swing-up
# within +-10 V reached upright in 15 s on a grid of gains (measured with
# nodes/deadbeat's lockstep harness). D_p = 5e-5 (time constant 5.3 s) is
# used instead; D_r keeps the course value.
name: rotary-qube2
gravity: 9.81              # m/s^2
motor:
  resistance: 8.4          # R_m, terminal resistance [ohm]
  torque_constant: 0.042   # k_t [N m/A]
  back_emf_constant: 0.042 # k_m [V s/rad]
  rotor_inertia: 4.0e-6    # J_m, rotor [kg m^2]
  voltage_limit: 10.0      # |V| the amplifier can deliver [V]
arm:
  length: 0.085            # L_r, motor axis to the pendulum pivot [m]
  mass: 0.095              # m_r [kg] (enters only through `inertia`)
  inertia: 5.7198e-5       # J_r = m_r L_r^2 / 12 about the motor axis [kg m^2]
  hub_inertia: 6.5e-7      # J_h, the hub that holds the arm [kg m^2]
  damping: 0.0015          # D_r, viscous, on the arm rate [N m s/rad]
pendulum:
  length: 0.129            # L_p, total length [m]
  mass: 0.024              # m_p [kg]
  com: 0.0645              # l_p, pivot to centre of mass = L_p / 2 [m]
  inertia: 3.3282e-5       # J_p = m_p L_p^2 / 12 about its centre of mass [kg m^2]
  damping: 0.00005         # D_p, viscous, on the pendulum rate [N m s/rad] (course file: 0.0005, see above)
sensors:
  arm_counts_per_rev: 8000       # 2000 pulses/rev x4 (quadrature)
  pendulum_counts_per_rev: 4096  # 1024 pulses/rev x4 (quadrature)
