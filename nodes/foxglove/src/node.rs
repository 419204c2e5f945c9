//! [`LiveNode`]: the rig's topics to a [`LiveSink`] (see the crate doc).

use pendulum_msgs::DiagnosticStatus;
use pendulum_recorder::node::recorded_topics;
use pendulum_runtime::topics::RigTopics;
use pendulum_runtime::{
    Context, Message, MsgKind, Node, ParamDecl, ParamValue, Port, Ports, Qos, Report,
};

/// Encode failures are logged for the first one, then every this many.
const LOG_EVERY: u64 = 1000;

/// Where the live view's messages go: channels with a `ros2msg` schema and `cdr` messages.
/// The binary's sink is the Foxglove WebSocket server; a test's is memory.
pub trait LiveSink {
    /// Adds the channel of `topic` whose messages are `schema_name` (`pkg/msg/Type`)
    /// defined by `schema_text` (`ros2msg`); returns its id for [`Self::log`].
    fn add_channel(
        &mut self,
        topic: &str,
        schema_name: &str,
        schema_text: &str,
    ) -> Result<usize, String>;
    /// Forwards one message of `channel`: `cdr` with its encapsulation header, logged at
    /// `log_time_ns` [ns since the Unix epoch on DDS]. Never blocks on a viewer.
    fn log(&mut self, channel: usize, cdr: &[u8], log_time_ns: u64);
    /// Viewers connected now.
    fn viewers(&self) -> usize {
        0
    }
}

/// Errors of [`LiveNode::new`].
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// The sink refused a channel.
    #[error("cannot add the live channel {topic}: {reason}")]
    Channel {
        /// The topic.
        topic: String,
        /// The sink's reason.
        reason: String,
    },
}

/// One forwarded topic.
#[derive(Debug, Clone)]
struct Forwarded {
    topic: String,
    kind: MsgKind,
    qos: Qos,
    channel: usize,
    messages: u64,
    unencodable: u64,
}

/// The live view's node (see the crate doc).
pub struct LiveNode<S: LiveSink> {
    name: String,
    forwarded: Vec<Forwarded>,
    sink: S,
}

impl<S: LiveSink> LiveNode<S> {
    /// Forwards the topics of namespace `ns` to `sink`, whose channels are added now.
    pub fn new(ns: &str, mut sink: S) -> Result<Self, LiveError> {
        let mut forwarded = Vec::new();
        for (topic, kind, qos) in recorded_topics(ns) {
            let channel = sink
                .add_channel(&topic, &kind.type_name(), &kind.def().schema_text())
                .map_err(|reason| LiveError::Channel {
                    topic: topic.clone(),
                    reason,
                })?;
            forwarded.push(Forwarded {
                topic,
                kind,
                qos,
                channel,
                messages: 0,
                unencodable: 0,
            });
        }
        Ok(LiveNode {
            name: RigTopics::new(ns).node("live_view"),
            forwarded,
            sink,
        })
    }

    /// The sink (for tests and the wiring).
    pub fn sink(&self) -> &S {
        &self.sink
    }

    /// Messages forwarded so far, per topic, in input order.
    pub fn counts(&self) -> Vec<(&str, u64)> {
        self.forwarded
            .iter()
            .map(|f| (f.topic.as_str(), f.messages))
            .collect()
    }
}

impl<S: LiveSink + 'static> Node for LiveNode<S> {
    fn name(&self) -> &str {
        &self.name
    }

    fn ports(&self) -> Ports {
        let mut p = Ports::new();
        for f in &self.forwarded {
            p.inputs.push(Port {
                topic: f.topic.clone(),
                kind: f.kind,
                qos: f.qos,
            });
        }
        p
    }

    fn on_message(&mut self, input: usize, msg: &Message, ctx: &mut Context<'_>) {
        let Some(f) = self.forwarded.get_mut(input) else {
            return;
        };
        match msg.to_cdr() {
            Ok(cdr) => {
                let now = ctx.now().as_nanos().max(0) as u64;
                self.sink.log(f.channel, &cdr, now);
                f.messages += 1;
            }
            Err(e) => {
                f.unencodable += 1;
                if f.unencodable == 1 || f.unencodable.is_multiple_of(LOG_EVERY) {
                    log::warn!(
                        "{}: {} message(s) that do not encode so far: {e}",
                        f.topic,
                        f.unencodable
                    );
                }
            }
        }
    }

    /// The topics forwarded, read-only.
    fn parameters(&self) -> Vec<ParamDecl> {
        let topics: Vec<&str> = self.forwarded.iter().map(|f| f.topic.as_str()).collect();
        vec![ParamDecl::read_only(
            "topics",
            ParamValue::String(topics.join(",")),
            "the topics forwarded to the live view",
        )]
    }

    fn diagnostics(&self, r: &mut Report) {
        let messages: u64 = self.forwarded.iter().map(|f| f.messages).sum();
        let viewers = self.sink.viewers();
        r.status(
            DiagnosticStatus::OK,
            format!("{messages} messages forwarded, {viewers} viewer(s)"),
        );
        r.value("messages", messages);
        r.value("viewers", viewers);
    }

    fn stop(&mut self, _ctx: &mut Context<'_>) {
        let total: u64 = self.forwarded.iter().map(|f| f.messages).sum();
        log::info!("{total} messages forwarded to the live view");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pendulum_msgs::{Header, JointState, Time};
    use pendulum_runtime::bench::Bench;

    /// Memory: the channels added and the messages logged.
    #[derive(Default)]
    struct Memory {
        channels: Vec<(String, String, String)>,
        logged: Vec<(usize, Vec<u8>, u64)>,
    }

    impl LiveSink for Memory {
        fn add_channel(&mut self, topic: &str, name: &str, text: &str) -> Result<usize, String> {
            self.channels.push((topic.into(), name.into(), text.into()));
            Ok(self.channels.len() - 1)
        }
        fn log(&mut self, channel: usize, cdr: &[u8], t: u64) {
            self.logged.push((channel, cdr.to_vec(), t));
        }
    }

    /// Every recorded topic gets a channel with its type's ros2msg definition; a joint state
    /// arrives as the CDR bytes the recorder would write, at the node's time.
    #[test]
    fn joint_states_are_forwarded_as_their_cdr_on_a_ros2msg_channel() {
        let node = LiveNode::new("rig", Memory::default()).unwrap();
        let topics: Vec<&str> = node.sink().channels.iter().map(|c| c.0.as_str()).collect();
        assert_eq!(topics.len(), recorded_topics("rig").len());
        let input = topics
            .iter()
            .position(|t| *t == "/rig/joint_states")
            .unwrap();
        let (_, name, text) = &node.sink().channels[input];
        assert_eq!(name, "sensor_msgs/msg/JointState");
        assert!(text.starts_with("std_msgs/Header header"), "{text}");
        assert!(text.contains("MSG: std_msgs/Header"), "{text}");

        let (mut b, _) = Bench::start(node, 2.0);
        let js = JointState {
            header: Header {
                stamp: Time::from_nanos(2_000_000_000),
                frame_id: "rig".into(),
            },
            name: vec!["cart".into(), "theta1".into()],
            position: vec![0.1, -0.2],
            velocity: vec![0.0, 1.5],
            effort: vec![],
        };
        let msg: Message = js.clone().into();
        b.input(2.5, input, msg.clone());
        let logged = &b.node.sink().logged;
        assert_eq!(logged.len(), 1);
        let (channel, cdr, t) = &logged[0];
        assert_eq!(*channel, input);
        assert_eq!(*cdr, msg.to_cdr().unwrap());
        assert_eq!(*t, 2_500_000_000);
        let back: JointState = pendulum_msgs::from_cdr(cdr).unwrap();
        assert_eq!(back, js);
        assert_eq!(b.node.counts()[input], ("/rig/joint_states", 1));
    }

    /// A sink that refuses a channel: the node is not made, and the error names the topic.
    #[test]
    fn a_refused_channel_is_an_error_naming_the_topic() {
        struct Refusing;
        impl LiveSink for Refusing {
            fn add_channel(&mut self, t: &str, _: &str, _: &str) -> Result<usize, String> {
                Err(format!("no room for {t}"))
            }
            fn log(&mut self, _: usize, _: &[u8], _: u64) {}
        }
        let e = LiveNode::new("rig", Refusing).err().unwrap().to_string();
        assert!(
            e.starts_with("cannot add the live channel /rig/rcp/sample"),
            "{e}"
        );
    }
}
