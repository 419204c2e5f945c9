//! `pendulum-friction-monitor`: tracks the joint friction coefficients online during any run
//! (`pendulum_identify::track`) from the unit's encoder samples and the commands applied, and
//! publishes them on `/diagnostics` after every window.
//!
//! | topic | type | direction | QoS |
//! |---|---|---|---|
//! | `/<ns>/rcp/sample` | `pendulum_msgs/msg/RcpSample` | sub | reliable, volatile, keep-last 1000 |
//! | `/<ns>/rcp/command` | `pendulum_msgs/msg/RcpCommand` | sub | same |
//! | `/diagnostics` | `diagnostic_msgs/msg/DiagnosticArray` | pub, per window | reliable, volatile, keep-last 10 |

use std::collections::{BTreeMap, VecDeque};
use std::time::Duration;

use pendulum_identify::{Combos, FrictionTracker};
use pendulum_model::Rig;
use pendulum_msgs::io::ChannelMap;
use pendulum_msgs::{DiagnosticArray, DiagnosticStatus, KeyValue, RcpCommand, RcpSample};
use pendulum_ros::args::Args;
use pendulum_ros::mio1::{Events, Interest, Poll, Token};
use pendulum_ros::shutdown::Shutdown;
use pendulum_ros::topics::{self, RigTopics};
use pendulum_ros::{qos, RosEnv, RosNode};

const USAGE: &str = "\
usage: pendulum-friction-monitor --rig FILE [options]
  --rig FILE          rig file (YAML): the model (e.g. from `pendulum identify`); its frictions
                      are the start estimate
  --channels FILE     channel map (YAML); default: links on encoders 1.., accel on DAC 0
  --ns NAME           topic namespace (default cart_pendulum)
  --rate HZ           the unit's sample rate (default 1000)
  --window S          estimation window (default 0.5)
  --forgetting L      information kept per window, 0 < L <= 1 (default 0.95)
  --noise COUNTS      encoder noise besides quantisation, std (default 0.5)";

const SAMPLES: Token = Token(0);
const COMMANDS: Token = Token(1);

fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("pendulum-friction-monitor: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run() -> anyhow::Result<()> {
    let mut args = Args::from_env(&[], USAGE)?;
    let rig_path: String = args.required("rig")?;
    let channels_path = args.opt("channels");
    let ns: String = args.get("ns", topics::CART_PENDULUM.to_string())?;
    let rate: f64 = args.get("rate", 1000.0)?;
    let window: f64 = args.get("window", 0.5)?;
    let forgetting: f64 = args.get("forgetting", 0.95)?;
    let noise: f64 = args.get("noise", 0.5)?;
    args.finish()?;
    if !(rate > 0.0 && rate <= 2000.0) {
        anyhow::bail!("--rate {rate}: the unit samples at up to 2000 Hz");
    }
    let rig = Rig::load(&rig_path)?;
    let n = rig.links.len();
    let map = ChannelMap::load_or_default(channels_path.as_deref(), n)?;
    let sigma: Vec<f64> = rig
        .sensors
        .link_counts_per_rev
        .iter()
        .map(|&c| std::f64::consts::TAU / c as f64 * (1.0 / 12.0 + noise * noise).sqrt())
        .collect();
    let mut tracker = FrictionTracker::new(
        &Combos::from_rig(&rig)?,
        1.0 / rate,
        window,
        forgetting,
        &sigma,
    )?;

    let shutdown = Shutdown::install()?;
    let env = RosEnv::from_env()?;
    let topics = RigTopics::new(&ns);
    let mut node = RosNode::new(&topics.node("friction_monitor"), &env)?;
    let stream = qos::stream();
    let mut sample_sub = node.subscription::<RcpSample>(&topics.sample(), &stream)?;
    let mut command_sub = node.subscription::<RcpCommand>(&topics.command(), &stream)?;
    let diag_pub =
        node.publisher::<DiagnosticArray>(topics::DIAGNOSTICS, &qos::default_profile())?;
    let mut poll = Poll::new()?;
    poll.registry()
        .register(&mut sample_sub, SAMPLES, Interest::READABLE)?;
    poll.registry()
        .register(&mut command_sub, COMMANDS, Interest::READABLE)?;
    let mut events = Events::with_capacity(8);
    // Recent commands by sequence; samples wait until the command they report is known.
    let mut commands: BTreeMap<u32, f64> = BTreeMap::new();
    let mut waiting: VecDeque<RcpSample> = VecDeque::new();
    let (mut dropped, mut used) = (0u64, 0u64);
    eprintln!(
        "pendulum-friction-monitor: {} links, window {window} s, forgetting {forgetting}, start c = {:?}",
        n,
        rig.links.iter().map(|l| l.friction).collect::<Vec<_>>()
    );
    while !shutdown.requested() {
        if let Err(e) = poll.poll(&mut events, Some(Duration::from_millis(100))) {
            if e.kind() == std::io::ErrorKind::Interrupted {
                continue;
            }
            return Err(e.into());
        }
        while let Ok(Some((c, _))) = command_sub.take() {
            let u = if c.flags & RcpCommand::FLAG_ARM != 0 {
                map.volts_to_accel(c.dac[map.accel_dac])
            } else {
                0.0
            };
            commands.insert(c.sequence, u);
            while commands.len() > 4096 {
                commands.pop_first();
            }
        }
        while let Ok(Some((s, _))) = sample_sub.take() {
            waiting.push_back(s);
        }
        while let Some(s) = waiting.front() {
            let u = if s.last_command_sequence == 0 {
                Some(0.0)
            } else {
                commands.get(&s.last_command_sequence).copied()
            };
            let Some(u) = u else {
                if waiting.len() > 200 {
                    // The command never came: this sample's input is unknown; restart.
                    waiting.pop_front();
                    dropped += 1;
                    tracker.push(&[f64::NAN], 0.0);
                    continue;
                }
                break;
            };
            let Some(s) = waiting.pop_front() else { break };
            let theta: Vec<f64> = (0..n)
                .map(|i| {
                    s.encoder[map.link_encoders[i]] as f64 * std::f64::consts::TAU
                        / rig.sensors.link_counts_per_rev[i] as f64
                        + map.link_zero_rad[i]
                })
                .collect();
            used += 1;
            if let Some(e) = tracker.push(&theta, u) {
                let mut values = vec![
                    KeyValue::new("windows", e.windows),
                    KeyValue::new("samples_used", used),
                    KeyValue::new("samples_dropped", dropped),
                    KeyValue::new("window_rms_rad", format!("{:.3e}", e.rms_rad)),
                ];
                for i in 0..n {
                    values.push(KeyValue::new(
                        &format!("c{}", i + 1),
                        format!("{:.6e}", e.c[i]),
                    ));
                    values.push(KeyValue::new(
                        &format!("c{}_std_error", i + 1),
                        format!("{:.3e}", e.std_error[i]),
                    ));
                }
                let d = DiagnosticArray {
                    header: s.header.clone(),
                    status: vec![DiagnosticStatus {
                        level: DiagnosticStatus::OK,
                        name: "pendulum_identify: friction".into(),
                        message: format!(
                            "c = [{}] N m s/rad",
                            e.c.iter()
                                .map(|c| format!("{c:.3e}"))
                                .collect::<Vec<_>>()
                                .join(", ")
                        ),
                        hardware_id: format!("rig:{}", rig.name),
                        values,
                    }],
                };
                let _ = diag_pub.publish(d);
            }
        }
    }
    let e = tracker.estimate();
    eprintln!(
        "pendulum-friction-monitor: {} windows, {used} samples ({dropped} dropped); c = {:?}, s.e. {:?}",
        e.windows, e.c, e.std_error
    );
    Ok(())
}
