//! The unit's command watchdog, as the simulator plays it: once a valid command has come,
//! `ticks` consecutive ticks without one put the outputs to zero and keep them so — latched, reported as
//! `STATUS_WATCHDOG_TRIPPED` in every sample — until a valid command carries
//! `FLAG_CLEAR_WATCHDOG`. A crashed controller thus leaves the rig with its outputs off, not
//! holding its last acceleration.

use pendulum_msgs::{RcpCommand, RcpSample};

/// Watchdog state.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Watchdog {
    ticks: u32,
    idle: u32,
    seen: bool,
    latched: bool,
    trips: u64,
}

impl Watchdog {
    /// A watchdog that trips after `ticks` ticks without a command (0: off); it counts from
    /// the first command (a unit waiting for its host is not a host that died).
    pub fn new(ticks: u32) -> Self {
        Watchdog {
            ticks,
            idle: 0,
            seen: false,
            latched: false,
            trips: 0,
        }
    }

    /// One tick: `newest` is the newest valid command received since the last tick, if any.
    /// Returns the status bits to report and whether the outputs may be applied.
    pub fn tick(&mut self, newest: Option<&RcpCommand>) -> (u32, bool) {
        match newest {
            Some(c) => {
                self.idle = 0;
                self.seen = true;
                if c.flags & RcpCommand::FLAG_CLEAR_WATCHDOG != 0 {
                    self.latched = false;
                }
            }
            None if self.seen => {
                self.idle = self.idle.saturating_add(1);
                if self.ticks > 0 && self.idle >= self.ticks && !self.latched {
                    self.latched = true;
                    self.trips += 1;
                }
            }
            None => {}
        }
        if self.latched {
            (RcpSample::STATUS_WATCHDOG_TRIPPED, false)
        } else {
            (0, true)
        }
    }

    /// Whether the outputs are latched off.
    pub fn latched(&self) -> bool {
        self.latched
    }

    /// Trips so far.
    pub fn trips(&self) -> u64 {
        self.trips
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cmd(flags: u32) -> RcpCommand {
        RcpCommand {
            flags,
            ..RcpCommand::default()
        }
    }

    #[test]
    fn trips_after_its_ticks_and_stays_latched_until_cleared() {
        let mut w = Watchdog::new(3);
        // Before the first command it does not count.
        for _ in 0..10 {
            assert_eq!(w.tick(None), (0, true));
        }
        assert_eq!(w.tick(Some(&cmd(RcpCommand::FLAG_ARM))), (0, true));
        assert_eq!(w.tick(None), (0, true));
        assert_eq!(w.tick(None), (0, true));
        assert_eq!(w.tick(None), (RcpSample::STATUS_WATCHDOG_TRIPPED, false));
        assert_eq!(w.trips(), 1);
        // Commands again: still latched until one clears it.
        let armed = cmd(RcpCommand::FLAG_ARM);
        assert_eq!(
            w.tick(Some(&armed)),
            (RcpSample::STATUS_WATCHDOG_TRIPPED, false)
        );
        let clear = cmd(RcpCommand::FLAG_ARM | RcpCommand::FLAG_CLEAR_WATCHDOG);
        assert_eq!(w.tick(Some(&clear)), (0, true));
        assert!(!w.latched());
        assert_eq!(w.trips(), 1);
    }

    #[test]
    fn zero_ticks_is_off() {
        let mut w = Watchdog::new(0);
        w.tick(Some(&cmd(RcpCommand::FLAG_ARM)));
        for _ in 0..1000 {
            assert_eq!(w.tick(None), (0, true));
        }
    }
}
