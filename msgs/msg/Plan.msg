# A planned transition of the cart pendulum between two rest equilibria (pendulum_planner):
# feedforward x*(t), u*(t) from direct collocation and the time-varying LQ gains K(t).
# The controller applies u = u*(t) - K(t) (x - x*(t)) for t < duration, then u = -final_gain (x - x_target).
# Published on /<ns>/plan, reliable, transient-local, keep-last 1 (a late joiner gets it).
# A Plan with empty `times` published on /<ns>/plan_request asks the planner for a new plan
# (from_equilibrium, to_equilibrium, input_weight, intervals, scheme are read).

std_msgs/Header header               # stamp: when the plan was made or loaded; frame_id: rig name
string rig_name                      # rig file `name`
string rig_hash                      # FNV-1a 64 (hex) of the rig file text
string from_equilibrium              # e.g. down-down-down
string to_equilibrium                # e.g. up-up-up
string scheme                        # hermite-simpson or trapezoidal (how u*(t) is interpolated)
float64 input_weight                 # R of the objective integral of (1 + R u^2) dt
uint32 intervals                     # collocation intervals
string status                        # solver status, e.g. converged
bool usable                          # converged, re-simulation within tolerance, P(t) positive definite
float64 duration                     # T [s]
uint32 state_dim                     # n = 2N+3: [y, theta_1..N, y', theta'_1..N, int y]
uint32 input_dim                     # 1 (u = y'' [m/s^2])
float64[] times                      # plan points [s], length P
float64[] states                     # P x state_dim, row-major [m, rad, m/s, rad/s, m s]
float64[] inputs                     # P x input_dim [m/s^2]
float64[] gains                      # P x input_dim x state_dim, row-major (empty if unusable)
float64[] final_gain                 # input_dim x state_dim LQR gain at the target (after T)
string problem_json                  # the full planner request (JSON)
