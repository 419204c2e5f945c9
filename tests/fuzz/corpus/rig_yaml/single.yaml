# Single inverted pendulum on a cart: the first link of paper 1, Table 2 (SI units).
name: single
gravity: 9.81            # m/s^2
links:                   # see triple-table2.yaml for the field meanings
  - { length: 0.1645, mass: 0.2297, com: 0.0819, inertia: 1.269e-3, friction: 1.293e-3 }
limits: { position: 0.5, velocity: 2.0, acceleration: 30.0 }   # |y| m, |y'| m/s, |u| m/s^2
sensors:
  # 1000-line encoder x4 on a 20-tooth GT2 pulley (40 mm/rev): 4000 / 0.040 m = 100000 counts/m.
  cart_counts_per_metre: 100000.0
  # 1000-line quadrature encoder x4.
  link_counts_per_rev: [10000]
