//! The QoS profiles of the node set, named, without DDS types: the DDS executor maps them onto
//! RustDDS, the recorder writes them as rosbag2 `offered_qos_profiles` metadata.

/// Depth of the 1–2 kHz streams (`rcp/sample`, `rcp/command`, `joint_states`, …): 1 s at
/// 1 kHz, so that a reader a whole second behind still loses nothing.
pub const STREAM_DEPTH: usize = 1000;

/// A QoS profile: reliability, durability and keep-last depth (liveliness automatic, no
/// deadline or lifespan, as in every ROS 2 default profile).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Qos {
    /// Reliable (else best effort).
    pub reliable: bool,
    /// Transient-local: late joiners get the last `depth` samples (else volatile).
    pub transient_local: bool,
    /// Keep-last depth.
    pub depth: usize,
}

impl Qos {
    /// The 1–2 kHz streams: reliable, volatile, keep-last [`STREAM_DEPTH`].
    pub const STREAM: Qos = Qos {
        reliable: true,
        transient_local: false,
        depth: STREAM_DEPTH,
    };

    /// rclcpp's default profile (`/clock`, `/diagnostics`, operator commands): reliable,
    /// volatile, keep-last 10.
    pub const DEFAULT: Qos = Qos {
        reliable: true,
        transient_local: false,
        depth: 10,
    };

    /// `/clock` in lockstep (one message per tick, 1–2 kHz): reliable, volatile, keep-last
    /// [`STREAM_DEPTH`] like the streams it paces (rclpy's default `/clock` subscription,
    /// reliable keep-last 10, matches it).
    pub const CLOCK: Qos = Qos::STREAM;

    /// Latched state (`plan`): reliable, transient-local, keep-last 1 — a subscriber that
    /// joins late still gets the last sample.
    pub const LATCHED: Qos = Qos {
        reliable: true,
        transient_local: true,
        depth: 1,
    };

    /// The rosbag2 `offered_qos_profiles` YAML of one publisher with this profile, in the
    /// integer enum form (Humble reads only that, Jazzy reads both). rmw enums: history 1
    /// keep-last; reliability 1 reliable, 2 best effort; durability 1 transient local, 2
    /// volatile; liveliness 1 automatic. Infinite durations are written as the largest values,
    /// as rosbag2 does.
    pub fn offered_qos_yaml(&self) -> String {
        let inf = "    sec: 2147483647\n    nsec: 4294967295\n";
        format!(
            "- history: 1\n  depth: {}\n  reliability: {}\n  durability: {}\n  deadline:\n{inf}  lifespan:\n{inf}  liveliness: 1\n  liveliness_lease_duration:\n{inf}  avoid_ros_namespace_conventions: false\n",
            self.depth,
            if self.reliable { 1 } else { 2 },
            if self.transient_local { 1 } else { 2 },
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stream_profile_in_rosbag2_form() {
        let y = Qos::STREAM.offered_qos_yaml();
        assert!(y.starts_with("- history: 1\n  depth: 1000\n  reliability: 1\n  durability: 2\n"));
        assert!(y.contains("  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n"));
        assert!(y.contains("  liveliness: 1\n"));
        assert!(y.ends_with("avoid_ros_namespace_conventions: false\n"));
        assert!(Qos::LATCHED.offered_qos_yaml().contains("durability: 1\n"));
    }
}
