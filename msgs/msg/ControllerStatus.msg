# The state of the swing-up controller (pendulum-controller --mode swingup), one per control
# step. Published on /<ns>/controller/status, reliable, volatile, keep-last 1000.

std_msgs/Header header               # stamp: of the joint state the step used; frame_id: rig name
string mode                          # idle, feedforward, two-dof, balance, safe-stop
float64 plan_time                    # tau, time since the start of the plan [s]
float64 plan_duration                # T of the plan being tracked [s]
float64 tracking_error               # largest |theta_i - theta_i*(tau)| while tracking [rad]
float64 u                            # commanded cart acceleration [m/s^2]
bool armed                           # outputs armed
string reason                        # why the last mode change happened
