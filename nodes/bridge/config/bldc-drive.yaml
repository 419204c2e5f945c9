# pendulum-bridge configuration: the triple pendulum on a cart driven by the 80 W BLDC through
# the host-side cart-velocity loop (nodes/bridge/src/drive.rs). Units: SI unless named.
channels:                        # pendulum_msgs::io::ChannelMap: the rig's wiring
  cart_encoder: 0                # motor encoder, 100000 counts/m (rig file)
  link_encoders: [1, 2, 3]
  link_zero_rad: [-3.141592653589793, 0.0, 0.0]   # powered on hanging at rest
  cart_zero_m: 0.0
  accel_dac: 0                   # the controller publishes its acceleration here ...
  accel_per_volt: 3.0            # ... at 3 (m/s^2)/V
drive:                           # ... and the bridge turns it into the BLDC duty
  bldc_channel: 0
  kp: 0.75                       # duty/(m/s)
  ki: 22.0                       # duty/m
  velocity_limit_m_s: 0.0        # 0: the rig's limits.velocity
  max_tracking_error_m_s: 0.3
  velocity_filter_hz: 300.0
  duty_limit: 0.95
  feedforward:                   # nominal drive model (the host's knowledge)
    moving_mass_kg: 1.9          # cart 0.8 + rotor 2.4e-5/r^2 = 0.59 + links 0.53
    bus_voltage_v: 24.0
    resistance_ohm: 0.6
    torque_constant_nm_per_a: 0.07
    pulley_radius_m: 0.006366197723675814   # 20-tooth GT2: 40 mm per rev
watchdog_ticks: 20               # the unit zeroes and latches its outputs after 20 idle ticks (see below)
setpoint_timeout_ms: 100.0       # hold a missing controller set-point at most this long
answer_deadline_fraction: 0.75   # answer a sample with the held set-point after 0.75 Ts
link:                            # protocol 1.1 link options asked for in HELLO (docs/lw-rcp02-protocol.md)
  compact_samples: true          # 52-byte COMPACT_SAMPLE: the 4 encoders of the channel map + ...
  sample_adcs: [6, 7]            # ... the duty monitor and current sense (instead of 111 bytes)
  compact_commands: true         # 23-byte COMPACT_COMMAND (BLDC duties) when all else is zero
  repeat: 2                      # every sample and command sent twice: a corrupted copy is covered
# link: measured with launch-scripts/balance-hil CORRUPT=0.01 (1 % of bytes damaged each way,
# UDP, 8 s): full frames sent once deliver 32 % of the samples and the pendulum falls; compact
# frames once 59 % (falls); compact twice 82 % (max |theta| 0.44 deg after 5 s); three times
# 92 % (0.43 deg). A unit of protocol 1.0 drops a HELLO with options: use `link: {}` for one.
# watchdog_ticks: 20 ticks is 20 ms at 1 kHz, 10 ms at 2 kHz. On the project's 2-core VMs (a
# kernel running "Dynamic Preempt: none") a SCHED_FIFO thread is now and then held off the CPU
# for 3-10 ms, the bridge's answer path as well as the unit's clock: measured with
# launch-scripts/balance-hil (20 s, no corruption, a watchdog too long to trip, the lead's jobs
# running): 3-10 runs of >= 3 ticks without a command per 20 s at the unit, up to 5 of >= 8
# ticks; the bridge sent no command for up to 10.4 ms; ticks of the unit itself >= 3 ms late:
# 13-25 per 20 000. 3 ticks would trip a balance run every few seconds there; at 1 % byte
# corruption a command is also lost with 4 % (two 23-byte copies), 3 in a row with 7e-5 per
# tick. On a lab PC with a preemptible (PREEMPT_RT) kernel 3 ticks is the number to use.
