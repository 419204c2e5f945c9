//! The wall clock of the node binaries: the one place in the node set that reads it. Node
//! libraries get the time from their executor.

use pendulum_msgs::Time;

/// Nanoseconds of `CLOCK_MONOTONIC` (never jumps; what the executor paces and waits on).
pub fn monotonic_ns() -> i64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid timespec for clock_gettime to fill.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec * 1_000_000_000 + ts.tv_nsec
}

/// ROS time now (`CLOCK_REALTIME`, as rclcpp's system clock).
pub fn ros_now() -> Time {
    let d = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default();
    Time::from_nanos(d.as_nanos() as i64)
}

/// ROS time that advances with `CLOCK_MONOTONIC` from the moment it was made: close to the
/// wall clock, but never jumping (an NTP step does not fire every timer at once).
#[derive(Debug, Clone, Copy)]
pub struct WallClock {
    mono0: i64,
    ros0: i64,
}

impl Default for WallClock {
    fn default() -> Self {
        Self::new()
    }
}

impl WallClock {
    /// Anchored now.
    pub fn new() -> Self {
        WallClock {
            mono0: monotonic_ns(),
            ros0: ros_now().as_nanos(),
        }
    }

    /// ROS time now.
    pub fn now(&self) -> Time {
        Time::from_nanos(self.ros0 + (monotonic_ns() - self.mono0))
    }

    /// The `CLOCK_MONOTONIC` instant [ns] of ROS time `t`.
    pub fn monotonic_of(&self, t: Time) -> i64 {
        self.mono0 + (t.as_nanos() - self.ros0)
    }
}
