//! The TF publisher as a [`Node`]: `joint_states` and `sim/true_state` in, `/tf` out, the
//! URDF latched on `robot_description`.

use pendulum_msgs::{DiagnosticStatus, JointState, StringMsg, TfMessage};
use pendulum_runtime::topics::{self, RigTopics};
use pendulum_runtime::{Context, Message, Node, ParamDecl, ParamValue, Ports, Qos, Report};

use crate::frames::Plant;

/// Input 0: the estimate (`joint_states`).
const IN_ESTIMATE: usize = 0;
/// Output 0: `/tf`.
const OUT_TF: usize = 0;
/// Output 1: `robot_description`.
const OUT_DESCRIPTION: usize = 1;

/// Frame prefix of each input: the estimate unprefixed, the true state `true/`.
pub const PREFIXES: [&str; 2] = ["", "true/"];

/// Publishes the transforms of the estimated and the true state, at most one of each per
/// `period` of their stamps, and the robot description once, latched.
pub struct TfNode {
    name: String,
    topics: RigTopics,
    plant: Plant,
    urdf: String,
    period_ns: i64,
    /// Stamp of the last published state per input [ns].
    last: [Option<i64>; 2],
    published: [u64; 2],
    rejected: u64,
}

impl TfNode {
    /// A publisher for the rig under namespace `ns`: `plant` and its `urdf`, one TF message
    /// per input per `period_s` seconds of stamps at most (0: every joint state).
    pub fn new(ns: &str, plant: Plant, urdf: String, period_s: f64) -> Self {
        let topics = RigTopics::new(ns);
        TfNode {
            name: topics.node("tf_publisher"),
            topics,
            plant,
            urdf,
            period_ns: (period_s.max(0.0) * 1e9).round() as i64,
            last: [None; 2],
            published: [0; 2],
            rejected: 0,
        }
    }
}

impl Node for TfNode {
    fn name(&self) -> &str {
        &self.name
    }

    fn ports(&self) -> Ports {
        let mut p = Ports::new();
        p.input::<JointState>(self.topics.joint_states(), Qos::STREAM);
        p.input::<JointState>(self.topics.true_state(), Qos::STREAM);
        p.output::<TfMessage>(topics::TF, Qos::STREAM);
        p.output::<StringMsg>(self.topics.robot_description(), Qos::LATCHED);
        p
    }

    fn start(&mut self, ctx: &mut Context<'_>) {
        ctx.publish(
            OUT_DESCRIPTION,
            StringMsg {
                data: self.urdf.clone(),
            },
        );
    }

    fn on_message(&mut self, input: usize, msg: &Message, ctx: &mut Context<'_>) {
        let (Some(js), Some(last)) = (msg.get::<JointState>(), self.last.get(input).copied())
        else {
            return;
        };
        let t = js.header.stamp.as_nanos();
        if matches!(last, Some(l) if t >= l && t - l < self.period_ns) {
            return;
        }
        match self.plant.transforms(js, PREFIXES[input]) {
            Ok(transforms) => {
                self.last[input] = Some(t);
                self.published[input] += 1;
                ctx.publish(OUT_TF, TfMessage { transforms });
            }
            Err(e) => {
                self.rejected += 1;
                // Logged at a bounded rate: the 1st, 2nd, 4th, 8th, … rejection.
                if self.rejected.is_power_of_two() {
                    log::warn!(
                        "{}: joint state not published ({} so far): {e}",
                        self.name,
                        self.rejected
                    );
                }
            }
        }
    }

    /// The publishing period, read-only.
    fn parameters(&self) -> Vec<ParamDecl> {
        vec![ParamDecl::read_only(
            "period_s",
            ParamValue::Double(self.period_ns as f64 * 1e-9),
            "/tf is published at most once per this period of stamps, per tree [s] (0: every state)",
        )]
    }

    fn diagnostics(&self, r: &mut Report) {
        let level = if self.rejected > 0 {
            DiagnosticStatus::WARN
        } else {
            DiagnosticStatus::OK
        };
        r.status(
            level,
            format!(
                "{} estimated and {} true trees published, {} joint states rejected",
                self.published[IN_ESTIMATE], self.published[1], self.rejected
            ),
        );
        r.value("estimated_published", self.published[IN_ESTIMATE]);
        r.value("true_published", self.published[1]);
        r.value("rejected", self.rejected);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pendulum_model::rig::builtin;
    use pendulum_model::{CartPendulum, Rig};
    use pendulum_msgs::Time;

    #[test]
    fn the_period_is_a_read_only_parameter() {
        let rig = Rig::from_yaml_str(builtin::TRIPLE_TABLE2).unwrap();
        let plant = Plant::Cart(CartPendulum::new(&rig).unwrap());
        let n = TfNode::new("cart_pendulum", plant, crate::urdf::cart_urdf(&rig), 0.01);
        let p = n.parameters();
        assert_eq!(p.len(), 1);
        assert_eq!(
            (p[0].name.as_str(), &p[0].value, p[0].read_only),
            ("period_s", &ParamValue::Double(0.01), true)
        );
    }

    #[test]
    fn publishes_the_description_once_and_decimates_by_stamp() {
        let rig = Rig::from_yaml_str(builtin::TRIPLE_TABLE2).unwrap();
        let plant = Plant::Cart(CartPendulum::new(&rig).unwrap());
        let mut n = TfNode::new("cart_pendulum", plant, crate::urdf::cart_urdf(&rig), 0.01);
        let mut out: Vec<(usize, Message)> = Vec::new();
        let (mut timers, mut fin) = ([], None);
        let mut ctx = Context::new(Time::default(), &mut out, &mut timers, &mut fin);
        n.start(&mut ctx);
        for k in 0..100 {
            let js = JointState {
                header: pendulum_msgs::Header {
                    stamp: Time::from_nanos(k * 1_000_000),
                    frame_id: String::new(),
                },
                name: ["cart", "theta1", "theta2", "theta3"]
                    .map(String::from)
                    .to_vec(),
                position: vec![0.0; 4],
                ..Default::default()
            };
            n.on_message(0, &Message::from(js.clone()), &mut ctx);
            n.on_message(1, &Message::from(js), &mut ctx);
        }
        n.on_message(0, &Message::from(JointState::default()), &mut ctx);
        let p = n.ports();
        assert_eq!(p.outputs[OUT_TF].topic, "/tf");
        assert_eq!(
            p.outputs[OUT_DESCRIPTION].topic,
            "/cart_pendulum/robot_description"
        );
        assert!(p.outputs[OUT_DESCRIPTION].qos.transient_local);
        assert_eq!(out[0].0, OUT_DESCRIPTION);
        // 100 ms of 1 kHz states at 10 ms: 10 of each tree; the empty state rejected.
        let tf: Vec<&TfMessage> = out[1..].iter().filter_map(|(_, m)| m.get()).collect();
        assert_eq!(tf.len(), 20);
        assert_eq!(tf[1].transforms[1].child_frame_id, "true/link1");
        assert_eq!(n.rejected, 1);
    }
}
