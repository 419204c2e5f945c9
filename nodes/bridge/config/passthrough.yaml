# pendulum-bridge configuration without the cart drive: every controller command goes to the
# unit unchanged (DAC, PWM, BLDC, digital and frequency outputs as the controller set them).
drive: null
watchdog_ticks: 50               # one command per controller command: allow DDS jitter
