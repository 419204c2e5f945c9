# Double inverted pendulum on a cart: the first two links of paper 1, Table 2 (SI units).
name: double
gravity: 9.81            # m/s^2
links:                   # from the cart upwards (see triple-table2.yaml for the field meanings)
  - { length: 0.1645, mass: 0.2297, com: 0.0819, inertia: 1.269e-3, friction: 1.293e-3 }
  - { length: 0.210,  mass: 0.1345, com: 0.1239, inertia: 9.371e-4, friction: 1.626e-6 }
limits: { position: 0.5, velocity: 2.0, acceleration: 30.0 }   # |y| m, |y'| m/s, |u| m/s^2
sensors:
  # 1000-line encoder x4 on a 20-tooth GT2 pulley (40 mm/rev): 4000 / 0.040 m = 100000 counts/m.
  cart_counts_per_metre: 100000.0
  # 2500-line quadrature encoders x4 (see triple-table2.yaml).
  link_counts_per_rev: [10000, 10000]
