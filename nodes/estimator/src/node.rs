//! The estimator as a [`Node`]: samples in, joint states out, the commands for the
//! model-based filter, and a fault injection for the controller's state-timeout tests.

use pendulum_msgs::{ControllerStatus, DiagnosticStatus, JointState, RcpCommand, RcpSample};
use pendulum_runtime::topics::RigTopics;
use pendulum_runtime::{Context, Message, Node, ParamDecl, ParamValue, Ports, Qos, Report};

use crate::rotary::RotaryEstimator;
use crate::{Estimator, EstimatorConfig};

/// The cart or the rotary estimator.
pub enum Est {
    /// Cart rig (kinematic observers or the EKF).
    Cart(Box<Estimator>),
    /// Rotary rig (kinematic observers).
    Rotary(Box<RotaryEstimator>),
}

impl Est {
    fn command(&mut self, c: &RcpCommand) {
        if let Est::Cart(e) = self {
            e.command(c);
        }
    }
    fn step(&mut self, s: &RcpSample) -> JointState {
        match self {
            Est::Cart(e) => e.step(s),
            Est::Rotary(e) => e.step(s),
        }
    }
    /// Whether a sample that applied command `seq` should wait for it.
    fn waits_for(&self, seq: u32) -> bool {
        match self {
            Est::Cart(e) => e.uses_commands() && !e.knows_command(seq),
            Est::Rotary(_) => false,
        }
    }
    fn counters(&self) -> (u64, u64, u64) {
        match self {
            Est::Cart(e) => (e.bridged_periods, e.irregular_samples, e.unknown_commands),
            Est::Rotary(e) => (e.bridged_periods, e.irregular_samples, 0),
        }
    }
}

/// Input: the samples.
pub const IN_SAMPLE: usize = 0;
/// Input: the commands (what the EKF is driven by).
pub const IN_COMMAND: usize = 1;
/// Input: the controller status (fault injection only).
pub const IN_STATUS: usize = 2;
/// Output: the joint states.
pub const OUT_STATE: usize = 0;

/// The estimator node (see the crate doc for its topics).
pub struct EstimatorNode {
    name: String,
    topics: RigTopics,
    est: Est,
    fault_exit_after: Option<f64>,
    swingup_start: Option<f64>,
    samples: u64,
    missing: u64,
    last_seq: Option<u32>,
    await_commands: bool,
    /// A sample held until the command it applied arrives (with `await_commands`).
    held: Option<RcpSample>,
    /// The filter settings, as read-only ROS parameters.
    settings: Vec<ParamDecl>,
}

impl EstimatorNode {
    /// An estimator node under namespace `ns`. With `fault_exit_after` = S the node ends its
    /// run (exit code 3) on the first sample stamped S s or more after the swing-up started
    /// (the controller status first shows `two-dof` or `feedforward`): the estimator "dies"
    /// mid-swing-up.
    pub fn new(ns: &str, est: Est, fault_exit_after: Option<f64>) -> Self {
        let topics = RigTopics::new(ns);
        EstimatorNode {
            name: topics.node("estimator"),
            topics,
            est,
            fault_exit_after,
            swingup_start: None,
            samples: 0,
            missing: 0,
            last_seq: None,
            await_commands: false,
            held: None,
            settings: Vec::new(),
        }
    }

    /// Publishes `cfg` (what the filter was built with) as read-only ROS parameters.
    pub fn settings(mut self, cfg: &EstimatorConfig) -> Self {
        let d = |name: &str, v: f64, what: &str| {
            ParamDecl::read_only(name, ParamValue::Double(v), what)
        };
        self.settings = vec![
            d("rate_hz", cfg.rate_hz, "the unit's nominal sample rate [Hz]"),
            ParamDecl::read_only(
                "filter",
                ParamValue::String(cfg.filter.to_string()),
                "kinematic (a third-order observer per joint) or ekf (the rig's model, driven by the applied commands)",
            ),
            d("bandwidth_hz", cfg.bandwidth_hz, "kinematic observers' bandwidth [Hz]"),
            d("ekf_accel_noise", cfg.ekf_accel_noise, "EKF: std of the cart acceleration error [m/s²]"),
            d("ekf_joint_noise", cfg.ekf_joint_accel_noise, "EKF: std of unmodelled joint accelerations [rad/s²]"),
            d("ekf_encoder_noise", cfg.ekf_extra_counts, "EKF: std of the encoder noise beyond quantisation [counts]"),
        ];
        self
    }

    /// With the EKF: a sample whose applied command (`last_command_sequence`) has not
    /// arrived yet is held until it does (or until the next sample), so that the estimate
    /// does not depend on which of the two DDS writers was delivered first. For lockstep,
    /// where the simulator waits anyway; in real time it would add the command's latency.
    pub fn await_commands(mut self, on: bool) -> Self {
        self.await_commands = on;
        self
    }

    fn process(&mut self, s: &RcpSample, ctx: &mut Context<'_>) {
        let js = self.est.step(s);
        self.samples += 1;
        ctx.publish(OUT_STATE, js);
    }

    /// Samples turned into joint states.
    pub fn samples(&self) -> u64 {
        self.samples
    }
}

impl Node for EstimatorNode {
    /// The filter settings (read-only: the filter is built at start) and `await_commands`.
    fn parameters(&self) -> Vec<ParamDecl> {
        let mut p = self.settings.clone();
        p.push(ParamDecl::read_only(
            "await_commands",
            ParamValue::Bool(self.await_commands),
            "EKF in lockstep: a sample waits for the command it applied",
        ));
        p
    }

    fn name(&self) -> &str {
        &self.name
    }

    fn ports(&self) -> Ports {
        let mut p = Ports::new();
        p.input::<RcpSample>(self.topics.sample(), Qos::STREAM);
        p.input::<RcpCommand>(self.topics.command(), Qos::STREAM);
        if self.fault_exit_after.is_some() {
            p.input::<ControllerStatus>(self.topics.controller_status(), Qos::STREAM);
        }
        p.output::<JointState>(self.topics.joint_states(), Qos::STREAM);
        p
    }

    fn on_message(&mut self, input: usize, msg: &Message, ctx: &mut Context<'_>) {
        match (input, msg) {
            (IN_COMMAND, Message::RcpCommand(c)) => {
                self.est.command(c);
                if self
                    .held
                    .as_ref()
                    .is_some_and(|h| h.last_command_sequence == c.sequence)
                {
                    let h = self.held.take().expect("checked");
                    self.process(&h, ctx);
                }
            }
            (IN_STATUS, Message::ControllerStatus(st))
                if self.swingup_start.is_none()
                    && (st.mode == "two-dof" || st.mode == "feedforward") =>
            {
                self.swingup_start = Some(st.header.stamp.as_secs_f64() - st.plan_time);
            }
            (IN_SAMPLE, Message::RcpSample(s)) => {
                if let Some(l) = self.last_seq {
                    self.missing += s.sequence.wrapping_sub(l).saturating_sub(1) as u64;
                }
                self.last_seq = Some(s.sequence);
                let t = s.header.stamp.as_secs_f64();
                if let (Some(after), Some(t0)) = (self.fault_exit_after, self.swingup_start) {
                    if t - t0 >= after - 1e-9 {
                        log::warn!(
                            "fault injection: exiting at sample {} (t = {t:.3} s, {:.3} s into the swing-up)",
                            s.sequence,
                            t - t0
                        );
                        ctx.finish(3, "fault injection");
                        return;
                    }
                }
                if let Some(h) = self.held.take() {
                    // Its command never came: go on with the last one known.
                    self.process(&h, ctx);
                }
                if self.await_commands && self.est.waits_for(s.last_command_sequence) {
                    self.held = Some(s.clone());
                } else {
                    self.process(s, ctx);
                }
            }
            _ => {}
        }
    }

    fn diagnostics(&self, r: &mut Report) {
        let (bridged, irregular, unknown) = self.est.counters();
        r.status(
            if self.missing > 0 {
                DiagnosticStatus::WARN
            } else {
                DiagnosticStatus::OK
            },
            format!("{} samples, {} missing", self.samples, self.missing),
        );
        r.value("samples", self.samples);
        r.value("missing_samples", self.missing);
        r.value("bridged_periods", bridged);
        r.value("irregular_samples", irregular);
        r.value("unknown_commands", unknown);
    }

    fn stop(&mut self, _ctx: &mut Context<'_>) {
        log::info!("{} samples, {} missing", self.samples, self.missing);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::FilterKind;
    use pendulum_model::rig::builtin;
    use pendulum_model::Rig;
    use pendulum_msgs::io::ChannelMap;

    /// What the filter was built with is visible as read-only parameters.
    #[test]
    fn settings_are_read_only_parameters() {
        let rig = Rig::from_yaml_str(builtin::TRIPLE_TABLE2).unwrap();
        let cfg = EstimatorConfig {
            filter: FilterKind::Ekf,
            ekf_joint_accel_noise: 0.2,
            ..EstimatorConfig::default()
        };
        let est = Estimator::new(&rig, ChannelMap::for_links(3), &cfg).unwrap();
        let node =
            EstimatorNode::new("cart_pendulum", Est::Cart(Box::new(est)), None).settings(&cfg);
        let p = node.parameters();
        let get = |name: &str| p.iter().find(|d| d.name == name).unwrap();
        assert_eq!(get("filter").value, ParamValue::String("ekf".into()));
        assert_eq!(get("ekf_joint_noise").value, ParamValue::Double(0.2));
        assert_eq!(get("await_commands").value, ParamValue::Bool(false));
        assert!(p.iter().all(|d| d.read_only));
    }
}
