//! `pendulum-deadbeat`: the rotary pendulum's controller node — energy swing-up,
//! catch, and balancing by the shrinking-horizon continuous-time deadbeat
//! controller (or LQR for comparison) — a thin ROS 2 shell around
//! [`pendulum_deadbeat::DeadbeatController`].
//!
//! ## Topics
//!
//! | topic | type | direction | rate | QoS |
//! |---|---|---|---|---|
//! | `/<ns>/joint_states` | `sensor_msgs/msg/JointState` (names `arm`, `pendulum`) | sub | one per sample (1 kHz) | reliable, volatile, keep-last 1000 |
//! | `/<ns>/rcp/sample` | `pendulum_msgs/msg/RcpSample` | sub (sequence numbers only) | 1–2 kHz | same |
//! | `/<ns>/rcp/command` | `pendulum_msgs/msg/RcpCommand` (motor voltage as PWM duty) | pub | one per joint state | same |
//! | `/<ns>/deadbeat/signals` | `sensor_msgs/msg/JointState` (named values, see below) | pub | one per joint state | same |
//! | `/diagnostics` | `diagnostic_msgs/msg/DiagnosticArray` | pub | every 1000 commands | reliable, volatile, keep-last 10 |
//!
//! `<ns>` defaults to `rotary_pendulum`. `deadbeat/signals` carries, in
//! `position`: `voltage` \[V\] (commanded motor voltage), `u` \[V\] (deadbeat
//! input held), `w` \[V\] (smoothing element output), `arm_setpoint` \[rad\],
//! `pendulum_energy` [J] (0 upright at rest), `mode` (0 swing-up, 1 deadbeat
//! episode, 2 deadbeat hold, 3 LQ), `deadbeat_sample` (1 when a deadbeat sample
//! was taken at this step). Its stamp is the joint state's.

use std::time::Duration;

use anyhow::Context as _;
use pendulum_controller::SampleIndex;
use pendulum_deadbeat::config::BalanceMode;
use pendulum_deadbeat::{ControlMode, DeadbeatConfig, DeadbeatController, StepOutput};
use pendulum_model::rotary::RotaryRig;
use pendulum_msgs::rotary_io::RotaryChannelMap;
use pendulum_msgs::{
    DiagnosticArray, DiagnosticStatus, Header, JointState, KeyValue, RcpCommand, RcpSample,
};
use pendulum_ros::args::Args;
use pendulum_ros::mio1::{Events, Interest, Poll, Token};
use pendulum_ros::shutdown::Shutdown;
use pendulum_ros::topics::{self, RigTopics};
use pendulum_ros::{qos, RosEnv, RosNode};

const USAGE: &str = "\
usage: pendulum-deadbeat --rig FILE [options]
  --rig FILE          rotary rig file (YAML), e.g. nodes/model/rigs/rotary-qube2.yaml
  --config FILE       controller configuration (YAML; default: nodes/deadbeat/config/deadbeat.yaml,
                      built in): N, T, omega_n, zeta, poles, weights, swing-up gains
  --channels FILE     rotary channel map (YAML); default: motor on PWM 0, 10 V full scale
  --ns NAME           topic namespace (default rotary_pendulum)
  --balance MODE      deadbeat or lq (overrides the config's `balance`)
  --start MODE        swingup (default: from hanging) or balance (already near upright)
  --setpoint S:RAD,.. arm set-point changes at S seconds after the first joint state
  --exit-after S      exit S seconds after the first joint state (default: run until SIGINT)";

const SAMPLES: Token = Token(0);
const STATES: Token = Token(1);

/// Names of the values on `deadbeat/signals`.
const SIGNALS: [&str; 7] = [
    "voltage",
    "u",
    "w",
    "arm_setpoint",
    "pendulum_energy",
    "mode",
    "deadbeat_sample",
];

fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("pendulum-deadbeat: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn parse_setpoints(s: &str) -> anyhow::Result<Vec<(f64, f64)>> {
    let mut v = s
        .split(',')
        .map(|p| {
            let (t, r) = p
                .split_once(':')
                .with_context(|| format!("--setpoint {p:?}: expected SECONDS:RAD"))?;
            let t: f64 = t
                .trim()
                .parse()
                .with_context(|| format!("--setpoint time {t:?}"))?;
            let r: f64 = r
                .trim()
                .parse()
                .with_context(|| format!("--setpoint angle {r:?}"))?;
            anyhow::ensure!(
                t.is_finite() && t >= 0.0 && r.is_finite(),
                "--setpoint {p:?}"
            );
            Ok((t, r))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    v.sort_by(|a, b| a.0.total_cmp(&b.0));
    Ok(v)
}

fn mode_code(m: ControlMode) -> f64 {
    match m {
        ControlMode::SwingUp => 0.0,
        ControlMode::Deadbeat { .. } => 1.0,
        ControlMode::Hold => 2.0,
        ControlMode::Lq => 3.0,
    }
}

fn signals(header: &Header, o: &StepOutput, setpoint: f64) -> JointState {
    JointState {
        header: header.clone(),
        name: SIGNALS.iter().map(|s| s.to_string()).collect(),
        position: vec![
            o.voltage,
            o.u,
            o.w,
            setpoint,
            o.energy,
            mode_code(o.mode),
            if o.deadbeat_sample { 1.0 } else { 0.0 },
        ],
        velocity: vec![],
        effort: vec![],
    }
}

fn run() -> anyhow::Result<()> {
    let mut args = Args::from_env(&[], USAGE)?;
    let rig_path: String = args.required("rig")?;
    let config_path = args.opt("config");
    let channels_path = args.opt("channels");
    let ns: String = args.get("ns", topics::ROTARY_PENDULUM.to_string())?;
    let balance = args.opt("balance");
    let start: String = args.get("start", "swingup".to_string())?;
    let setpoints = match args.opt("setpoint") {
        None => vec![],
        Some(s) => parse_setpoints(&s)?,
    };
    let exit_after: f64 = args.get("exit-after", 0.0)?;
    args.finish()?;

    let rig = RotaryRig::load(&rig_path)?;
    let mut cfg = match &config_path {
        Some(p) => DeadbeatConfig::load(p)?,
        None => DeadbeatConfig::default(),
    };
    match balance.as_deref() {
        None => {}
        Some("deadbeat") => cfg.balance = BalanceMode::Deadbeat,
        Some("lq") => cfg.balance = BalanceMode::Lq,
        Some(b) => anyhow::bail!("--balance {b:?}: expected deadbeat or lq\n\n{USAGE}"),
    }
    let map = RotaryChannelMap::load_or_default(channels_path.as_deref())
        .map_err(|e| anyhow::anyhow!(e))?;
    let period = cfg.tick_s();
    let mut ctl = DeadbeatController::new(&rig, cfg.clone())?;
    match start.as_str() {
        "swingup" => {}
        "balance" => ctl.start_balancing(),
        s => anyhow::bail!("--start {s:?}: expected swingup or balance\n\n{USAGE}"),
    }
    let aug = ctl.augmented();
    eprintln!(
        "pendulum-deadbeat: {} ({:?}), N = {}, T = {} s, omega_n = {}, zeta = {}, K = [{}], LQ K = [{}]",
        rig.name,
        cfg.balance,
        cfg.horizon,
        cfg.period_s,
        cfg.omega_n,
        cfg.zeta,
        aug.k.iter().map(|k| format!("{k:.4}")).collect::<Vec<_>>().join(", "),
        ctl.lq_gain().iter().map(|k| format!("{k:.4}")).collect::<Vec<_>>().join(", ")
    );

    let shutdown = Shutdown::install()?;
    let env = RosEnv::from_env()?;
    let topics = RigTopics::new(&ns);
    let mut node = RosNode::new(&topics.node("deadbeat"), &env)?;
    let stream = qos::stream();
    let mut sample_sub = node.subscription::<RcpSample>(&topics.sample(), &stream)?;
    let mut state_sub = node.subscription::<JointState>(&topics.joint_states(), &stream)?;
    let command_pub = node.publisher::<RcpCommand>(&topics.command(), &stream)?;
    let signals_pub = node.publisher::<JointState>(&topics.deadbeat_signals(), &stream)?;
    let diag_pub =
        node.publisher::<DiagnosticArray>(topics::DIAGNOSTICS, &qos::default_profile())?;
    let mut poll = Poll::new()?;
    poll.registry()
        .register(&mut sample_sub, SAMPLES, Interest::READABLE)?;
    poll.registry()
        .register(&mut state_sub, STATES, Interest::READABLE)?;
    let mut events = Events::with_capacity(8);
    let mut index = SampleIndex::new(256);
    let (mut seq, mut bad_states, mut inferred) = (0u32, 0u64, 0u64);
    let mut t_first: Option<f64> = None;
    let mut next_setpoint = 0usize;
    let mut last_mode = ctl.mode();
    let mut finished = false;
    while !shutdown.requested() && !finished {
        if let Err(e) = poll.poll(&mut events, Some(Duration::from_millis(100))) {
            if e.kind() == std::io::ErrorKind::Interrupted {
                continue;
            }
            return Err(e.into());
        }
        let drain = |index: &mut SampleIndex| {
            while let Ok(Some((s, _))) = sample_sub.take() {
                index.insert(s.header.stamp, s.sequence);
            }
        };
        drain(&mut index);
        loop {
            let js = match state_sub.take() {
                Ok(Some((js, _))) => js,
                Ok(None) => break,
                Err(e) => {
                    bad_states += 1;
                    eprintln!("pendulum-deadbeat: undecodable joint state: {e}");
                    continue;
                }
            };
            let t = js.header.stamp.as_secs_f64();
            let t0 = *t_first.get_or_insert(t);
            while next_setpoint < setpoints.len() && t - t0 >= setpoints[next_setpoint].0 - 1e-9 {
                let (ts, r) = setpoints[next_setpoint];
                ctl.set_arm_setpoint(r)?;
                eprintln!("pendulum-deadbeat: arm set-point {r} rad at {ts} s");
                next_setpoint += 1;
            }
            if exit_after > 0.0 && t - t0 >= exit_after {
                finished = true;
            }
            let out = match ctl.step(&js, t) {
                Ok(o) => o,
                Err(e) => {
                    bad_states += 1;
                    if bad_states <= 10 {
                        eprintln!("pendulum-deadbeat: {e}");
                    }
                    continue;
                }
            };
            if std::mem::discriminant(&out.mode) != std::mem::discriminant(&last_mode) {
                eprintln!(
                    "pendulum-deadbeat: {:.3} s: {:?} -> {:?}",
                    t - t0,
                    last_mode,
                    out.mode
                );
                last_mode = out.mode;
            }
            if index.lookup(js.header.stamp).is_none() {
                drain(&mut index);
            }
            let answers = match index.lookup_or_infer(js.header.stamp, period) {
                Some((a, exact)) => {
                    if !exact {
                        inferred += 1;
                    }
                    a
                }
                None => {
                    inferred += 1;
                    0
                }
            };
            seq = seq.wrapping_add(1);
            let mut cmd = RcpCommand {
                header: js.header.clone(),
                sequence: seq,
                answers_sample: answers,
                flags: RcpCommand::FLAG_ARM,
                ..RcpCommand::default()
            };
            cmd.pwm[map.motor_pwm] = map.volts_to_duty(out.voltage);
            command_pub
                .publish(cmd)
                .map_err(|e| anyhow::anyhow!("publish command: {e}"))?;
            let _ = signals_pub.publish(signals(&js.header, &out, ctl.setpoint()));
            if seq % 1000 == 0 {
                let s = ctl.stats();
                let d = DiagnosticArray {
                    header: js.header.clone(),
                    status: vec![DiagnosticStatus {
                        level: if s.failures > 0 || bad_states > 0 {
                            DiagnosticStatus::WARN
                        } else {
                            DiagnosticStatus::OK
                        },
                        name: "pendulum_deadbeat".into(),
                        message: format!("{:?}", out.mode),
                        hardware_id: topics.namespace().into(),
                        values: vec![
                            KeyValue::new("commands", seq),
                            KeyValue::new("bad_states", bad_states),
                            KeyValue::new("inferred_sequences", inferred),
                            KeyValue::new("episodes", s.episodes),
                            KeyValue::new("solves", s.solves),
                            KeyValue::new("tail_solves", s.tail_solves),
                            KeyValue::new("solve_failures", s.failures),
                            KeyValue::new("catches", s.catches),
                            KeyValue::new("falls", s.falls),
                        ],
                    }],
                };
                let _ = diag_pub.publish(d);
            }
        }
    }
    eprintln!(
        "pendulum-deadbeat: {seq} commands, {bad_states} bad states, {inferred} sample sequences inferred; {:?}",
        ctl.stats()
    );
    std::thread::sleep(Duration::from_millis(200));
    Ok(())
}
