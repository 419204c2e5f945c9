# One command to the LW-RCP02 I/O unit, or to the plant simulator standing in for it.
# A command that arrives before the next tick is applied at that tick. Published on
# /<rig>/rcp/command, reliable, keep-last 100, volatile.

# Flags (field `flags`).
uint32 FLAG_ARM = 1                  # enable the outputs
uint32 FLAG_CLEAR_WATCHDOG = 2       # clear a latched watchdog trip

std_msgs/Header header               # stamp: when the host computed the command; frame_id: rig name
uint32 sequence                      # command counter, +1 per command
uint32 answers_sample                # sequence of the RcpSample this command answers
uint32 flags                         # FLAG_* bits
float32[7] pwm                       # signed PWM duties, -1..1
float32[2] bldc                      # signed BLDC PWM duties, -1..1
float32[4] dac                       # DAC outputs [V], -10..10 (14-bit on the unit)
uint8 digital_out                    # 8 digital outputs, bit i = output i
float32[4] frequency_hz              # frequency outputs [Hz], 0..40000, 0 = off
