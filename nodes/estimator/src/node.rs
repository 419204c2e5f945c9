//! The estimator as a [`Node`]: samples in, joint states out, the commands for the
//! model-based filter, and a fault injection for the controller's state-timeout tests.

use pendulum_msgs::{ControllerStatus, DiagnosticStatus, JointState, RcpCommand, RcpSample};
use pendulum_runtime::topics::RigTopics;
use pendulum_runtime::{Context, Message, Node, Ports, Qos, Report};

use crate::rotary::RotaryEstimator;
use crate::Estimator;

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
        }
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
