# Triple inverted pendulum on a cart: paper 1 (Choi, Ju, Jeong, Lee 2022), Table 2, SI units.
# See docs/model.md.
name: triple-table2
gravity: 9.81            # m/s^2
links:                   # from the cart upwards
  # length: L_i pivot to next pivot [m]; mass: m_i [kg]; com: l_i pivot to centre of mass [m];
  # inertia: I_i about the link's own centre of mass [kg m^2];
  # friction: c_i viscous, on the relative joint rate [N m s/rad].
  - { length: 0.1645, mass: 0.2297, com: 0.0819, inertia: 1.269e-3, friction: 1.293e-3 }
  - { length: 0.210,  mass: 0.1345, com: 0.1239, inertia: 9.371e-4, friction: 1.626e-6 }
  - { length: 0.245,  mass: 0.1644, com: 0.1532, inertia: 1.744e-3, friction: 3.305e-4 }
limits: { position: 0.5, velocity: 2.0, acceleration: 30.0 }   # |y| m, |y'| m/s, |u| m/s^2
sensors:
  # Cart: 1000-line quadrature encoder decoded x4 = 4000 counts/rev on the drive motor,
  # 20-tooth GT2 belt pulley (2 mm pitch) = 40 mm of belt per rev:
  # 4000 counts / 0.040 m = 100000 counts/m (10 um resolution).
  cart_counts_per_metre: 100000.0
  # Links: 2500-line quadrature encoders decoded x4 = 10000 counts/rev (0.63 mrad). The
  # paper does not state its encoders; with 1000-line (4000 counts/rev) encoders the
  # quantisation noise in the estimated rates makes the LQ balance chatter (measured: the
  # cart acceleration swings by up to +-30 m/s^2 at rest, |theta1| up to 1.2 deg), see
  # nodes/controller/tests/lockstep_balance.rs.
  link_counts_per_rev: [10000, 10000, 10000]
