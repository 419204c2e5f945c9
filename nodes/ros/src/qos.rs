//! The QoS profiles of the node set, set explicitly (ros2-client's defaults differ from
//! rclcpp's), and their rosbag2 `offered_qos_profiles` form for MCAP channel metadata.

use std::time::Duration;

use ros2_client::qos::{Durability, History, Liveliness, Reliability, WhenFull};
use ros2_client::QosProfile;

/// Depth of the 1–2 kHz streams (`rcp/sample`, `rcp/command`, `joint_states`): 1 s at 1 kHz.
/// Reliable keep-last 1 drops overwritten samples under load (SPEC §7); this bounds the
/// loss to a reader that is a whole second behind.
pub const STREAM_DEPTH: usize = 1000;

/// The 1–2 kHz streams: reliable, volatile, keep-last [`STREAM_DEPTH`]. A full send window
/// makes `publish` wait at most 5 ms (one missed tick at most, never a stalled loop).
pub fn stream() -> QosProfile {
    QosProfile::subscription_default()
        .reliability(Reliability::Reliable {
            when_full: WhenFull::Wait(Duration::from_millis(5)),
        })
        .durability(Durability::Volatile)
        .history(History::KeepLast {
            depth: STREAM_DEPTH,
        })
}

/// `/clock` and `/diagnostics`: reliable, volatile, keep-last 10 (rclcpp's default profile).
pub fn default_profile() -> QosProfile {
    QosProfile::subscription_default()
        .reliability(Reliability::Reliable {
            when_full: WhenFull::Wait(Duration::from_millis(5)),
        })
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 10 })
}

/// Latched state, e.g. `/<ns>/plan`: reliable, transient-local, keep-last 1 — a subscriber that
/// joins late still gets the last sample.
pub fn latched() -> QosProfile {
    QosProfile::subscription_default()
        .reliability(Reliability::Reliable {
            when_full: WhenFull::Wait(Duration::from_millis(100)),
        })
        .durability(Durability::TransientLocal)
        .history(History::KeepLast { depth: 1 })
}

fn duration_yaml(name: &str, d: Option<Duration>) -> String {
    // rosbag2 writes "infinite" as the largest values (Humble's form).
    let (sec, nsec) = match d {
        None => (2_147_483_647u64, 4_294_967_295u64),
        Some(d) => (d.as_secs(), d.subsec_nanos() as u64),
    };
    format!("  {name}:\n    sec: {sec}\n    nsec: {nsec}\n")
}

/// The rosbag2 `offered_qos_profiles` YAML of one publisher with `qos`, in the integer enum
/// form (Humble reads only that, Jazzy reads both). rmw enums: history 1 keep-last, 2
/// keep-all; reliability 1 reliable, 2 best effort; durability 1 transient local, 2 volatile;
/// liveliness 1 automatic, 3 manual by topic.
pub fn offered_qos_yaml(qos: &QosProfile) -> String {
    let (history, depth) = match qos.history {
        History::KeepLast { depth } => (1, depth),
        History::KeepAll => (2, 0),
    };
    let reliability = match qos.reliability {
        Reliability::Reliable { .. } => 1,
        Reliability::BestEffort => 2,
    };
    let durability = match qos.durability {
        Durability::TransientLocal => 1,
        Durability::Volatile => 2,
    };
    let liveliness = match qos.liveliness {
        Liveliness::Automatic => 1,
        Liveliness::ManualByTopic => 3,
    };
    let mut s = format!(
        "- history: {history}\n  depth: {depth}\n  reliability: {reliability}\n  durability: {durability}\n"
    );
    s.push_str(&duration_yaml("deadline", qos.deadline));
    s.push_str(&duration_yaml("lifespan", qos.lifespan));
    s.push_str(&format!("  liveliness: {liveliness}\n"));
    s.push_str(&duration_yaml(
        "liveliness_lease_duration",
        qos.liveliness_lease,
    ));
    s.push_str("  avoid_ros_namespace_conventions: false\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stream_profile_in_rosbag2_form() {
        let y = offered_qos_yaml(&stream());
        assert!(y.starts_with("- history: 1\n  depth: 1000\n  reliability: 1\n  durability: 2\n"));
        assert!(y.contains("  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n"));
        assert!(y.contains("  liveliness: 1\n"));
        assert!(y.ends_with("avoid_ros_namespace_conventions: false\n"));
    }
}
