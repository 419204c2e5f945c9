# A deliberately wrong start for identification demos: nodes/model/rigs/triple-table2.yaml with every link
# parameter (length, mass, centre of mass, inertia, friction) off by 20 %, signs alternating
# (-, +, -, ... over the fields and links in file order: the rule of `off_by` in
# nodes/identify/tests/common/mod.rs).
name: triple-off20
gravity: 9.81
links:
  - { length: 0.1316, mass: 0.27564, com: 0.06552, inertia: 0.0015228, friction: 0.0010344 }
  - { length: 0.252, mass: 0.1076, com: 0.14868, inertia: 0.00074968, friction: 1.9512e-06 }
  - { length: 0.196, mass: 0.19728, com: 0.12256, inertia: 0.0020928, friction: 0.0002644 }
limits: { position: 0.5, velocity: 2.0, acceleration: 30.0 }   # |y| m, |y'| m/s, |u| m/s^2
sensors:
  cart_counts_per_metre: 100000.0
  link_counts_per_rev: [10000, 10000, 10000]
