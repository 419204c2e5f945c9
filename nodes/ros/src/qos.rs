//! The QoS profiles of the node set, set explicitly (ros2-client's defaults differ from
//! rclcpp's), mapped to RustDDS (their rosbag2 form is
//! `pendulum_runtime::Qos::offered_qos_yaml`).

use std::time::Duration;

use pendulum_runtime::Qos;
use ros2_client::qos::{Durability, History, Reliability, WhenFull};
use ros2_client::QosProfile;

pub use pendulum_runtime::qos::STREAM_DEPTH;

/// The RustDDS profile of a named [`Qos`]: reliable writers do not wait when their send
/// window is full ([`crate::publisher`]), except latched ones, which wait up to 100 ms (they
/// publish rarely and outside any loop).
pub fn profile(q: Qos) -> QosProfile {
    QosProfile::subscription_default()
        .reliability(if !q.reliable {
            Reliability::BestEffort
        } else if q.transient_local {
            Reliability::Reliable {
                when_full: WhenFull::Wait(Duration::from_millis(100)),
            }
        } else {
            Reliability::Reliable {
                when_full: WhenFull::Fail,
            }
        })
        .durability(if q.transient_local {
            Durability::TransientLocal
        } else {
            Durability::Volatile
        })
        .history(History::KeepLast { depth: q.depth })
}

/// Send window of every writer the nodes create [samples]: how many unacknowledged samples
/// a reliable writer keeps before a publish is dropped. It covers the 52 s a dead RustDDS
/// reader stays matched (its participant lease) at up to 2.5 kHz; see [`crate::publisher`].
pub const WRITER_WINDOW: i32 = 131_072;

/// The 1–2 kHz streams ([`Qos::STREAM`]).
pub fn stream() -> QosProfile {
    profile(Qos::STREAM)
}

/// `/clock`, `/diagnostics`, operator commands ([`Qos::DEFAULT`]).
pub fn default_profile() -> QosProfile {
    profile(Qos::DEFAULT)
}

/// Latched state, e.g. `/<ns>/plan` ([`Qos::LATCHED`]).
pub fn latched() -> QosProfile {
    profile(Qos::LATCHED)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn named_profiles_map_to_rustdds() {
        let s = stream();
        assert_eq!(
            s.history,
            History::KeepLast {
                depth: STREAM_DEPTH
            }
        );
        assert_eq!(
            s.reliability,
            Reliability::Reliable {
                when_full: WhenFull::Fail
            }
        );
        assert_eq!(s.durability, Durability::Volatile);
        let l = latched();
        assert_eq!(l.durability, Durability::TransientLocal);
        assert_eq!(
            l.reliability,
            Reliability::Reliable {
                when_full: WhenFull::Wait(Duration::from_millis(100))
            }
        );
    }
}
