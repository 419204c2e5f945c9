//! Shared ROS 2 plumbing of the pendulum nodes (ros2-client on RustDDS).
//!
//! - [`RosEnv`]: the DDS domain (`ROS_DOMAIN_ID`, which `ros2_client::Context::new` ignores) and
//!   the discovery range. **Localhost-only is the default**: discovery and data stay on
//!   127.0.0.1 unless `ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET` (or `ROS_LOCALHOST_ONLY=0`) asks
//!   for the network, e.g. when the bridge and the controller run on two hosts.
//! - [`RosNode`]: a node with its spinner running on a thread (graph information, matched
//!   subscriber counts), typed publishers and subscriptions for [`RosMessage`] types.
//! - [`topics`]: the topic names of a rig; [`qos`]: the QoS profiles every node uses, and their
//!   rosbag2 form for MCAP metadata.
//! - [`shutdown`]: SIGINT/SIGTERM as a flag.

use std::net::Ipv4Addr;

use pendulum_msgs::RosMessage;
use ros2_client::{dds::rustdds, Context, MessageTypeName, Name, Node, NodeName, NodeOptions};
pub use ros2_client::{MessageInfo, QosProfile, Subscription};

pub mod cli;
pub mod clock;
pub mod exec;
pub mod logging;
pub mod params;
pub mod publisher;
pub mod qos;
pub mod rosout;
pub mod shutdown;
/// Topic names (from the runtime: node libraries name their ports with them).
pub use pendulum_runtime::topics;

/// The mio 1 types to poll subscriptions with (`Subscription` is a `mio1::event::Source`).
pub use rustdds::mio1;

pub use publisher::Publisher;

/// Errors of the ROS plumbing.
#[derive(Debug, thiserror::Error)]
pub enum RosError {
    /// `ROS_DOMAIN_ID` is not a domain number.
    #[error("ROS_DOMAIN_ID={0:?} is not a DDS domain id (0..=232)")]
    BadDomain(String),
    /// A ROS name is invalid.
    #[error("invalid ROS name {name:?}: {reason}")]
    BadName {
        /// The name.
        name: String,
        /// Why.
        reason: String,
    },
    /// DDS refused to create an entity.
    #[error("DDS: cannot create {what}: {reason}")]
    Dds {
        /// What was being created.
        what: String,
        /// The DDS error.
        reason: String,
    },
}

/// Where the node's DDS traffic may go, from the ROS 2 environment variables.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RosEnv {
    /// DDS domain (`ROS_DOMAIN_ID`, default 0).
    pub domain_id: u16,
    /// Discovery and data on 127.0.0.1 only (the default).
    pub localhost_only: bool,
}

impl RosEnv {
    /// Reads `ROS_DOMAIN_ID`, `ROS_AUTOMATIC_DISCOVERY_RANGE` and `ROS_LOCALHOST_ONLY`.
    pub fn from_env() -> Result<Self, RosError> {
        Self::from_vars(|k| std::env::var(k).ok())
    }

    /// As [`from_env`](Self::from_env), with the variables from `get`.
    pub fn from_vars(get: impl Fn(&str) -> Option<String>) -> Result<Self, RosError> {
        let domain_id = match get("ROS_DOMAIN_ID").filter(|s| !s.trim().is_empty()) {
            None => 0,
            Some(s) => match s.trim().parse::<u16>() {
                Ok(d) if d <= 232 => d,
                _ => return Err(RosError::BadDomain(s)),
            },
        };
        let range = get("ROS_AUTOMATIC_DISCOVERY_RANGE").map(|s| s.trim().to_ascii_uppercase());
        let localhost_only = match range.as_deref() {
            Some("SUBNET") | Some("SYSTEM_DEFAULT") => false,
            Some("LOCALHOST") | Some("OFF") => true,
            _ => !matches!(
                get("ROS_LOCALHOST_ONLY").as_deref().map(str::trim),
                Some("0")
            ),
        };
        Ok(RosEnv {
            domain_id,
            localhost_only,
        })
    }

    /// A DDS context on this domain, restricted to loopback when `localhost_only`.
    pub fn context(&self) -> Result<Context, RosError> {
        let mut b = rustdds::DomainParticipantBuilder::new(self.domain_id);
        if self.localhost_only {
            b = b.with_only_networks([Ipv4Addr::LOCALHOST]);
        }
        let dp = b.build().map_err(|e| RosError::Dds {
            what: format!("participant on domain {}", self.domain_id),
            reason: e.to_string(),
        })?;
        Context::from_domain_participant(dp).map_err(|e| RosError::Dds {
            what: "context".into(),
            reason: e.to_string(),
        })
    }
}

/// A ROS 2 node with its spinner on a background thread.
pub struct RosNode {
    node: Node,
    node_name: NodeName,
    /// The node's `/rosout` writer (none if DDS refused it; the node runs without).
    _rosout: Option<std::sync::Arc<rosout::NodeRosout>>,
    /// Keeps the DDS participant alive as long as the node.
    _context: Context,
}

fn split_name(full: &str) -> Result<(String, String), RosError> {
    let full = if full.starts_with('/') {
        full.to_string()
    } else {
        format!("/{full}")
    };
    let (ns, base) = full.rsplit_once('/').expect("starts with /");
    let ns = if ns.is_empty() { "/" } else { ns };
    Ok((ns.to_string(), base.to_string()))
}

impl RosNode {
    /// Creates node `name` (e.g. `/cart_pendulum/estimator` or `estimator`) on a DDS
    /// participant of its own, and starts its spinner.
    pub fn new(name: &str, env: &RosEnv) -> Result<Self, RosError> {
        let context = env.context()?;
        Self::in_context(name, &context)
    }

    /// Creates node `name` on the participant of `context` (several nodes of one process
    /// share it) and starts its spinner.
    pub fn in_context(name: &str, context: &Context) -> Result<Self, RosError> {
        let context = context.clone();
        let (ns, base) = split_name(name)?;
        let node_name = NodeName::new(&ns, &base).map_err(|e| RosError::BadName {
            name: name.into(),
            reason: format!("{e:?}"),
        })?;
        let mut node = context
            .new_node(
                node_name.clone(),
                NodeOptions::new()
                    .enable_rosout(false)
                    .start_parameter_services(false),
            )
            .map_err(|e| RosError::Dds {
                what: format!("node {name}"),
                reason: format!("{e:?}"),
            })?;
        // ros2-client's own rosout writer is off (enable_rosout(false)): its QoS keeps only
        // the last record; ours has rcl's (see rosout).
        let rosout = rosout::attach(&mut node, &node_name.fully_qualified_name())
            .map_err(|e| log::warn!("{name}: no /rosout: {e}"))
            .ok();
        let spinner = node.spinner().map_err(|e| RosError::Dds {
            what: "spinner".into(),
            reason: e.to_string(),
        })?;
        std::thread::Builder::new()
            .name("ros-spinner".into())
            .spawn(move || {
                let _ = futures::executor::block_on(spinner.spin());
            })
            .map_err(|e| RosError::Dds {
                what: "spinner thread".into(),
                reason: e.to_string(),
            })?;
        Ok(RosNode {
            node,
            node_name,
            _rosout: rosout,
            _context: context,
        })
    }

    fn topic<T: RosMessage>(
        &mut self,
        topic: &str,
        qos: &QosProfile,
    ) -> Result<rustdds::Topic, RosError> {
        let (ns, base) = split_name(topic)?;
        let name = Name::new(&ns, &base).map_err(|e| RosError::BadName {
            name: topic.into(),
            reason: format!("{e:?}"),
        })?;
        let def = T::DEF;
        self.node
            .create_topic(&name, MessageTypeName::new(def.package, def.name), qos)
            .map_err(|e| RosError::Dds {
                what: format!("topic {topic}"),
                reason: e.to_string(),
            })
    }

    /// A publisher of `T` on `topic` with `qos`. Its send window holds
    /// [`qos::WRITER_WINDOW`] unacknowledged samples (see [`publisher`] for why), and a
    /// sample that does not fit is dropped and counted, never waited for beyond `qos`'s
    /// blocking time.
    pub fn publisher<T: RosMessage>(
        &mut self,
        topic: &str,
        qos: &QosProfile,
    ) -> Result<Publisher<T>, RosError> {
        let (ns, base) = split_name(topic)?;
        let name = Name::new(&ns, &base).map_err(|e| RosError::BadName {
            name: topic.into(),
            reason: format!("{e:?}"),
        })?;
        // The topic is made here rather than by ros2-client so that it carries the
        // writer's resource limits, which ros2-client's QosProfile cannot express; the
        // writer inherits them from its topic.
        let def = T::DEF;
        let dds_qos: rustdds::QosPolicies = qos.into();
        let dds_qos = rustdds::QosPolicyBuilder::new()
            .resource_limits(rustdds::policy::ResourceLimits {
                max_samples: qos::WRITER_WINDOW,
                max_instances: 1,
                max_samples_per_instance: qos::WRITER_WINDOW,
            })
            .build()
            .modify_by(&dds_qos);
        let t = self
            ._context
            .domain_participant()
            .create_topic(
                name.to_dds_name("rt", &self.node_name, ""),
                MessageTypeName::new(def.package, def.name).dds_msg_type(),
                &dds_qos,
                rustdds::TopicKind::NoKey,
            )
            .map_err(|e| RosError::Dds {
                what: format!("topic {topic}"),
                reason: e.to_string(),
            })?;
        let inner = self
            .node
            .create_publisher(&t, Some(qos.clone()))
            .map_err(|e| RosError::Dds {
                what: format!("publisher on {topic}"),
                reason: e.to_string(),
            })?;
        Ok(Publisher::new(inner, topic))
    }

    /// A subscription to `T` on `topic` with `qos`.
    pub fn subscription<T: RosMessage>(
        &mut self,
        topic: &str,
        qos: &QosProfile,
    ) -> Result<Subscription<T>, RosError> {
        let t = self.topic::<T>(topic, qos)?;
        self.node
            .create_subscription(&t, Some(qos.clone()))
            .map_err(|e| RosError::Dds {
                what: format!("subscription to {topic}"),
                reason: e.to_string(),
            })
    }

    /// The underlying ros2-client node.
    pub fn node(&self) -> &Node {
        &self.node
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env(vars: &[(&str, &str)]) -> Result<RosEnv, RosError> {
        RosEnv::from_vars(|k| {
            vars.iter()
                .find(|(n, _)| *n == k)
                .map(|(_, v)| v.to_string())
        })
    }

    #[test]
    fn localhost_only_is_the_default() {
        let e = env(&[]).unwrap();
        assert_eq!(
            e,
            RosEnv {
                domain_id: 0,
                localhost_only: true
            }
        );
        assert!(!env(&[("ROS_LOCALHOST_ONLY", "0")]).unwrap().localhost_only);
        assert!(
            !env(&[("ROS_AUTOMATIC_DISCOVERY_RANGE", "subnet")])
                .unwrap()
                .localhost_only
        );
        // The Jazzy variable wins over the Humble one.
        assert!(
            env(&[
                ("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST"),
                ("ROS_LOCALHOST_ONLY", "0")
            ])
            .unwrap()
            .localhost_only
        );
    }

    #[test]
    fn domain_id_is_read_and_checked() {
        assert_eq!(env(&[("ROS_DOMAIN_ID", "42")]).unwrap().domain_id, 42);
        assert_eq!(env(&[("ROS_DOMAIN_ID", "")]).unwrap().domain_id, 0);
        assert!(matches!(
            env(&[("ROS_DOMAIN_ID", "abc")]),
            Err(RosError::BadDomain(_))
        ));
        assert!(matches!(
            env(&[("ROS_DOMAIN_ID", "300")]),
            Err(RosError::BadDomain(_))
        ));
    }

    #[test]
    fn names_split_into_namespace_and_base() {
        assert_eq!(
            split_name("/cart_pendulum/rcp/sample").unwrap(),
            ("/cart_pendulum/rcp".into(), "sample".into())
        );
        assert_eq!(
            split_name("estimator").unwrap(),
            ("/".into(), "estimator".into())
        );
    }
}
