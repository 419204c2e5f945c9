//! `pendulum-estimator`: `rcp/sample` → `joint_states` (see the crate doc).

use std::time::Duration;

use pendulum_estimator::rotary::RotaryEstimator;
use pendulum_estimator::{Estimator, EstimatorConfig};
use pendulum_model::rotary::{is_rotary_rig_file, RotaryRig};
use pendulum_model::Rig;
use pendulum_msgs::io::ChannelMap;
use pendulum_msgs::rotary_io::RotaryChannelMap;
use pendulum_msgs::{
    ControllerStatus, DiagnosticArray, DiagnosticStatus, JointState, KeyValue, RcpCommand,
    RcpSample,
};
use pendulum_ros::args::Args;
use pendulum_ros::mio1::{Events, Interest, Poll, Token};
use pendulum_ros::shutdown::Shutdown;
use pendulum_ros::topics::{self, RigTopics};
use pendulum_ros::{qos, RosEnv, RosNode};

const USAGE: &str = "\
usage: pendulum-estimator --rig FILE [options]
  --rig FILE          rig file (YAML): encoder resolutions; a rotary rig (`motor:` section)
                      publishes joints `arm`, `pendulum`
  --channels FILE     channel map (YAML); default: cart on encoder 0, links on 1..;
                      rotary: arm on encoder 0, pendulum on 1 (reads 0 hanging)
  --ns NAME           topic namespace (default cart_pendulum; rotary_pendulum for a rotary rig)
  --rate HZ           the unit's sample rate (default 1000)
  --bandwidth HZ      observer bandwidth (default 30)
  --fault-exit-after S  fault injection: exit abruptly on the first sample stamped S s or
                      more after the swing-up started (the controller's status first shows
                      two-dof or feedforward): the estimator 'dies' mid-swing-up, for the
                      controller's state-timeout test";

fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("pendulum-estimator: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// The cart or the rotary estimator.
enum Est {
    Cart(Box<Estimator>),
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
    fn counters(&self) -> (u64, u64, u64) {
        match self {
            Est::Cart(e) => (e.bridged_periods, e.irregular_samples, e.unknown_commands),
            Est::Rotary(e) => (e.bridged_periods, e.irregular_samples, 0),
        }
    }
}

fn run() -> anyhow::Result<()> {
    let mut args = Args::from_env(&[], USAGE)?;
    let rig_path: String = args.required("rig")?;
    let channels_path = args.opt("channels");
    let fault_exit_after: Option<f64> = match args.opt("fault-exit-after") {
        None => None,
        Some(t) => Some(
            t.parse()
                .map_err(|e| anyhow::anyhow!("--fault-exit-after {t:?}: {e}"))?,
        ),
    };
    let rotary = is_rotary_rig_file(&rig_path);
    let ns: String = args.get(
        "ns",
        if rotary {
            topics::ROTARY_PENDULUM.to_string()
        } else {
            topics::CART_PENDULUM.to_string()
        },
    )?;
    let d = EstimatorConfig::default();
    let cfg = EstimatorConfig {
        rate_hz: args.get("rate", d.rate_hz)?,
        bandwidth_hz: args.get("bandwidth", d.bandwidth_hz)?,
        filter: args.get("filter", d.filter)?,
        ekf_accel_noise: args.get("ekf-accel-noise", d.ekf_accel_noise)?,
        ekf_joint_accel_noise: args.get("ekf-joint-noise", d.ekf_joint_accel_noise)?,
    };
    args.finish()?;

    let mut est = if rotary {
        let rig = RotaryRig::load(&rig_path)?;
        let channels = RotaryChannelMap::load_or_default(channels_path.as_deref())
            .map_err(|e| anyhow::anyhow!(e))?;
        Est::Rotary(Box::new(RotaryEstimator::new(&rig, channels, &cfg)?))
    } else {
        let rig = Rig::load(&rig_path)?;
        let n = rig.links.len();
        let channels = ChannelMap::load_or_default(channels_path.as_deref(), n)?;
        Est::Cart(Box::new(Estimator::new(&rig, channels, &cfg)?))
    };

    let shutdown = Shutdown::install()?;
    let env = RosEnv::from_env()?;
    let topics = RigTopics::new(&ns);
    let mut node = RosNode::new(&topics.node("estimator"), &env)?;
    let stream = qos::stream();
    let mut sample_sub = node.subscription::<RcpSample>(&topics.sample(), &stream)?;
    // The commands, for the acceleration the model-based filter is driven by.
    let mut command_sub = node.subscription::<RcpCommand>(&topics.command(), &stream)?;
    // Fault injection only: when the swing-up started (sample time).
    let status_sub = match fault_exit_after {
        Some(_) => {
            Some(node.subscription::<ControllerStatus>(&topics.controller_status(), &stream)?)
        }
        None => None,
    };
    let mut swingup_start: Option<f64> = None;
    let state_pub = node.publisher::<JointState>(&topics.joint_states(), &stream)?;
    let diag_pub =
        node.publisher::<DiagnosticArray>(topics::DIAGNOSTICS, &qos::default_profile())?;
    eprintln!(
        "pendulum-estimator: {} -> {} ({} Hz, {:?} filter)",
        topics.sample(),
        topics.joint_states(),
        cfg.rate_hz,
        cfg.filter
    );

    let mut poll = Poll::new()?;
    poll.registry()
        .register(&mut sample_sub, Token(0), Interest::READABLE)?;
    poll.registry()
        .register(&mut command_sub, Token(1), Interest::READABLE)?;
    let mut events = Events::with_capacity(8);
    let (mut samples, mut bad, mut gaps) = (0u64, 0u64, 0u64);
    let mut last_seq: Option<u32> = None;
    let diag_every = (cfg.rate_hz.round() as u64).max(1);
    while !shutdown.requested() {
        if let Err(e) = poll.poll(&mut events, Some(Duration::from_millis(100))) {
            if e.kind() == std::io::ErrorKind::Interrupted {
                continue;
            }
            return Err(e.into());
        }
        while let Ok(Some((c, _))) = command_sub.take() {
            est.command(&c);
        }
        loop {
            let sample = match sample_sub.take() {
                Ok(Some((s, _))) => s,
                Ok(None) => break,
                Err(e) => {
                    bad += 1;
                    eprintln!("pendulum-estimator: undecodable sample: {e}");
                    continue;
                }
            };
            if let Some(l) = last_seq {
                gaps += sample.sequence.wrapping_sub(l).saturating_sub(1) as u64;
            }
            last_seq = Some(sample.sequence);
            if let Some(sub) = &status_sub {
                while let Ok(Some((st, _))) = sub.take() {
                    if swingup_start.is_none() && (st.mode == "two-dof" || st.mode == "feedforward")
                    {
                        swingup_start = Some(st.header.stamp.as_secs_f64() - st.plan_time);
                    }
                }
            }
            let t = sample.header.stamp.as_secs_f64();
            if let (Some(after), Some(t0)) = (fault_exit_after, swingup_start) {
                if t - t0 >= after - 1e-9 {
                    eprintln!(
                        "pendulum-estimator: fault injection: exiting at sample {} (t = {t:.3} s, {:.3} s into the swing-up)",
                        sample.sequence,
                        t - t0
                    );
                    std::process::exit(3);
                }
            }
            // A command published just before this sample may be waiting.
            while let Ok(Some((c, _))) = command_sub.take() {
                est.command(&c);
            }
            let js = est.step(&sample);
            let stamp = js.header.clone();
            state_pub
                .publish(js)
                .map_err(|e| anyhow::anyhow!("publish joint_states: {e}"))?;
            samples += 1;
            if samples % diag_every == 0 {
                let (bridged, irregular, unknown) = est.counters();
                let d = DiagnosticArray {
                    header: stamp,
                    status: vec![DiagnosticStatus {
                        level: if gaps > 0 || bad > 0 {
                            DiagnosticStatus::WARN
                        } else {
                            DiagnosticStatus::OK
                        },
                        name: "pendulum_estimator".into(),
                        message: format!("{samples} samples, {gaps} missing"),
                        hardware_id: topics.namespace().into(),
                        values: vec![
                            KeyValue::new("samples", samples),
                            KeyValue::new("missing_samples", gaps),
                            KeyValue::new("undecodable_samples", bad),
                            KeyValue::new("bridged_periods", bridged),
                            KeyValue::new("irregular_samples", irregular),
                            KeyValue::new("unknown_commands", unknown),
                        ],
                    }],
                };
                let _ = diag_pub.publish(d);
            }
        }
    }
    eprintln!("pendulum-estimator: {samples} samples, {gaps} missing, {bad} undecodable");
    std::thread::sleep(Duration::from_millis(200));
    Ok(())
}
