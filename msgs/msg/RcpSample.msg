# One sample of the LW-RCP02 I/O unit, or of the plant simulator standing in for it.
# The unit owns the clock: it samples every Ts (1 kHz default, 2 kHz maximum) and pushes one
# sample per tick. Published on /<rig>/rcp/sample, reliable, keep-last 100, volatile.

# Status bits (field `status`).
uint32 STATUS_WATCHDOG_TRIPPED = 1   # outputs forced to zero and latched until FLAG_CLEAR_WATCHDOG
uint32 STATUS_OVERRUN = 2            # the unit (or simulator) missed a tick deadline
uint32 STATUS_LATE_COMMAND = 4       # no command answered the previous sample in time; the last one stayed applied
uint32 STATUS_ARMED = 8              # outputs are enabled
uint32 STATUS_BAD_COMMAND = 16       # the last command received was rejected (NaN, out of range); the last good one stays applied

std_msgs/Header header               # stamp: sampling instant (unit time mapped to ROS time; sim time in lockstep); frame_id: rig name
uint32 sequence                      # sample counter, +1 per tick, wraps at 2^32
uint64 unit_time_us                  # unit clock at the sampling instant [us]
uint32 status                        # STATUS_* bits
uint32 last_command_sequence         # sequence of the last command applied at this tick (0: none yet)
int32[8] encoder                     # 32-bit quadrature counters [counts]
uint16[8] adc                        # 12-bit ADC codes, 0..4095
uint8 digital_in                     # 8 digital inputs, bit i = input i
uint32[4] capture_period_us          # period/duty capture: period of the input signal [us], 0 if none
uint32[4] capture_high_us            # period/duty capture: high time of the input signal [us]
