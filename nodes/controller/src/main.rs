//! `pendulum-controller`: LQ balancing (`--mode balance`) or the 2-DOF swing-up
//! (`--mode swingup`) as a ROS 2 node (see the crate doc for topics).

use std::time::{Duration, Instant};

use anyhow::Context as _;
use pendulum_controller::two_dof::{Mode, Reference, TwoDof, TwoDofLimits, TwoDofOutput};
use pendulum_controller::{command, ControlOutput, LqBalance, LqConfig, LqWeights, SampleIndex};
use pendulum_model::{rig, CartPendulum, Equilibrium, Rig};
use pendulum_msgs::io::ChannelMap;
use pendulum_msgs::{
    ControllerStatus, DiagnosticArray, DiagnosticStatus, Header, JointState, KeyValue, Plan,
    RcpCommand, RcpSample, StringMsg,
};
use pendulum_ros::args::Args;
use pendulum_ros::mio1::{Events, Interest, Poll, Token};
use pendulum_ros::shutdown::Shutdown;
use pendulum_ros::topics::{self, RigTopics};
use pendulum_ros::{qos, Publisher, RosEnv, RosNode};

const USAGE: &str = "\
usage: pendulum-controller --rig FILE [options]
  --rig FILE             rig file (YAML): the model the gains are designed on
  --channels FILE        channel map (YAML); default: acceleration on DAC 0, 3 (m/s^2)/V
  --ns NAME              topic namespace (default cart_pendulum)
  --rate HZ              the unit's sample rate (default 1000)
  --mode M               balance (default: LQR at an equilibrium) or swingup (2-DOF along the
                         plan on /<ns>/plan, then balance with the LQR)
 balance:
  --equilibrium E        e.g. up-up-up (default: all up)
  --q Q1,..,Q9           diagonal of Q (default 100 on positions, 1 on rates, 10 on int y)
  --r R                  input weight (default 1)
  --max-angle DEG        disarm when a joint is further from the equilibrium (default 30)
 swingup (--q/--r also set the balance LQR after T):
  --balance-gain G       lqr (default: the LQR of --q/--r at the plan's target; with R = 1
                         it halves the rate gains of the plan's final gain, R = 0.1, and
                         u RMS after T fell from 15.7 to 6.6 m/s^2 in the sweep at the same
                         success rate) or plan (the TVLQR's terminal gain)
 (nothing moves until started: `start` / `start-feedforward` on
 /<ns>/controller/command, std_msgs/String, or --autostart):
  --autostart M          two-dof or feedforward: start by itself S seconds after a usable plan
                         arrived (--start-after S, default 1)
  --max-tracking-error R safe stop while tracking when an angle is R rad off the plan (default 0.5)
  --state-timeout-ms MS  safe stop when no joint state came for MS ms of sample time (default
                         20: at 5 ms, DDS jitter in real time on a 2-core machine stopped a
                         healthy run; 5 ms holds in lockstep)
  --ff-lead-periods P    evaluate u* P sample periods ahead (default 1.5: the command acts one
                         tick after its sample)
  --exit-after-balance S exit S seconds (sample time) after reaching balance, or 0.5 s after a
                         safe stop came to rest (default: run until SIGINT); prints
                         \"pendulum-controller: run finished ...\" first
  --hold-after-finish    with --exit-after-balance: print the line but keep controlling
                         until SIGINT (a launch script stops the simulator first, so the
                         recording ends with the pendulum still balanced)";

/// Wall-clock wait for a joint state before a sample is answered with the last command
/// (see the loop).
const HOLD_AFTER: Duration = Duration::from_millis(50);

const SAMPLES: Token = Token(0);
const STATES: Token = Token(1);
const PLANS: Token = Token(2);
const OPERATOR: Token = Token(3);

fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("pendulum-controller: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// The LQR gain at the equilibrium named `eq` of `rig` with weights `w`.
fn balance_gain(rig: &Rig, eq: &str, w: &LqWeights) -> anyhow::Result<Vec<f64>> {
    let n = rig.links.len();
    let mut cfg = LqConfig::upright(n);
    cfg.equilibrium = Equilibrium::parse_for(eq, n)?;
    cfg.weights = w.clone();
    Ok(LqBalance::new(rig, cfg)?.gain().to_vec())
}

/// The swing-up law with its plan handling.
struct Swingup {
    ctrl: Option<TwoDof>,
    limits: TwoDofLimits,
    rig_hash: String,
    /// The rig's model: x*(τ) is interpolated with its dynamics ([`Reference::with_model`]).
    model: CartPendulum,
    rig: Rig,
    /// Weights of the balance LQR after T (`--balance-gain lqr`), or None for the plan's
    /// final gain (`--balance-gain plan`).
    balance_weights: Option<LqWeights>,
    autostart: Option<bool>,
    start_after: Duration,
    plan_at: Option<Instant>,
    state_timeout_s: f64,
    plans_refused: u64,
    /// Exit this long [s of sample time] after reaching balance, or once stopped at rest.
    exit_after: Option<f64>,
    /// Sample time at which the current balance or disarmed safe stop began.
    settled_since: Option<f64>,
}

impl Swingup {
    /// Whether the run is over (with `--exit-after-balance`), given the last decision at `t`.
    fn finished(&mut self, t: f64, o: &TwoDofOutput) -> bool {
        let Some(after) = self.exit_after else {
            return false;
        };
        let settled = o.mode == Mode::Balance || (o.mode == Mode::SafeStop && !o.armed);
        if !settled {
            self.settled_since = None;
            return false;
        }
        let since = *self.settled_since.get_or_insert(t);
        let wait = if o.mode == Mode::Balance { after } else { 0.5 };
        t - since >= wait
    }
}

impl Swingup {
    fn plan(&mut self, p: &Plan) {
        if self.ctrl.as_ref().is_some_and(|c| c.mode() != Mode::Idle) {
            eprintln!("pendulum-controller: a new plan arrived while running; ignored");
            return;
        }
        match Reference::from_plan(p, Some(&self.rig_hash)).and_then(|r| r.with_model(&self.model))
        {
            Ok(r) => {
                eprintln!(
                    "pendulum-controller: plan {} -> {} accepted: T = {:.3} s, {} points",
                    p.from_equilibrium,
                    p.to_equilibrium,
                    r.duration(),
                    p.times.len()
                );
                let mut c = TwoDof::new(r, self.limits.clone());
                if let Some(w) = &self.balance_weights {
                    match balance_gain(&self.rig, &p.to_equilibrium, w) {
                        Ok(k) if c.set_balance_gain(k.clone()) => {
                            eprintln!(
                                "pendulum-controller: balance after T with the LQR (R = {}), K = {:?}",
                                w.r,
                                k.iter().map(|v| (v * 10.0).round() / 10.0).collect::<Vec<_>>()
                            );
                        }
                        Ok(_) => {
                            self.plans_refused += 1;
                            eprintln!(
                                "pendulum-controller: plan refused: balance gain does not fit"
                            );
                            return;
                        }
                        Err(e) => {
                            self.plans_refused += 1;
                            eprintln!("pendulum-controller: plan refused: balance LQR: {e}");
                            return;
                        }
                    }
                }
                self.ctrl = Some(c);
                self.plan_at = Some(Instant::now());
            }
            Err(e) => {
                self.plans_refused += 1;
                eprintln!("pendulum-controller: plan refused: {e}");
            }
        }
    }

    fn operator(&mut self, cmd: &str) {
        let Some(c) = self.ctrl.as_mut() else {
            eprintln!("pendulum-controller: {cmd:?} ignored: no usable plan yet");
            return;
        };
        let ok = match cmd.trim() {
            "start" => c.start(false),
            "start-feedforward" => c.start(true),
            "stop" => {
                c.stop("stop requested");
                true
            }
            "reset" => {
                c.reset();
                true
            }
            other => {
                eprintln!("pendulum-controller: unknown command {other:?} (start, start-feedforward, stop, reset)");
                return;
            }
        };
        eprintln!(
            "pendulum-controller: {cmd:?} -> {}{}",
            c.mode().name(),
            if ok { "" } else { " (not from this mode)" }
        );
    }

    fn maybe_autostart(&mut self) {
        if let (Some(ff), Some(at), Some(c)) = (self.autostart, self.plan_at, self.ctrl.as_mut()) {
            if at.elapsed() >= self.start_after && c.mode() == Mode::Idle {
                c.start(ff);
                eprintln!("pendulum-controller: autostart -> {}", c.mode().name());
                self.autostart = None;
            }
        }
    }
}

enum Law {
    Balance(Box<LqBalance>),
    Swingup(Box<Swingup>),
}

/// The cart position and velocity from the cart encoder of the samples, for braking when the
/// estimator is gone.
#[derive(Default)]
struct CartTracker {
    last: Option<(f64, f64)>,
    velocity: f64,
}

impl CartTracker {
    fn update(&mut self, t: f64, y: f64) {
        if let Some((lt, ly)) = self.last {
            let dt = t - lt;
            if dt > 0.0 {
                // First-order smoothing, 5 ms.
                let a = (dt / 0.005).min(1.0);
                self.velocity += a * ((y - ly) / dt - self.velocity);
            }
        }
        self.last = Some((t, y));
    }
}

fn status_msg(header: &Header, o: &TwoDofOutput, c: &TwoDof) -> ControllerStatus {
    ControllerStatus {
        header: header.clone(),
        mode: o.mode.name().into(),
        plan_time: o.plan_time,
        plan_duration: c.reference().duration(),
        tracking_error: o.tracking_error,
        u: o.u,
        armed: o.armed,
        reason: c.reason().into(),
    }
}

fn run() -> anyhow::Result<()> {
    let mut args = Args::from_env(&["hold-after-finish"], USAGE)?;
    let rig_path: String = args.required("rig")?;
    let channels_path = args.opt("channels");
    let ns: String = args.get("ns", topics::CART_PENDULUM.to_string())?;
    let rate: f64 = args.get("rate", 1000.0)?;
    let mode: String = args.get("mode", "balance".to_string())?;
    let eq = args.opt("equilibrium");
    let q = args.opt("q");
    let balance_gain_mode: String = args.get("balance-gain", "lqr".to_string())?;
    let r: Option<f64> = args
        .opt("r")
        .map(|s| s.parse())
        .transpose()
        .context("--r")?;
    let max_angle: f64 = args.get("max-angle", 30.0)?;
    let autostart = args.opt("autostart");
    let start_after: f64 = args.get("start-after", 1.0)?;
    let max_tracking: f64 = args.get("max-tracking-error", 0.5)?;
    let timeout_ms: f64 = args.get("state-timeout-ms", 20.0)?;
    let lead_periods: f64 = args.get("ff-lead-periods", 1.5)?;
    let exit_after: Option<f64> = args
        .opt("exit-after-balance")
        .map(|s| s.parse())
        .transpose()
        .context("--exit-after-balance")?;
    let hold_after_finish = args.flag("hold-after-finish");
    args.finish()?;
    if !(rate > 0.0 && rate <= 2000.0) {
        anyhow::bail!("--rate {rate}: the unit samples at up to 2000 Hz");
    }
    let period = 1.0 / rate;

    let rig_text =
        std::fs::read_to_string(&rig_path).with_context(|| format!("cannot read {rig_path}"))?;
    let rig = Rig::load(&rig_path)?;
    let n = rig.links.len();
    let map = ChannelMap::load_or_default(channels_path.as_deref(), n)?;
    let mut law = match mode.as_str() {
        "balance" => {
            let mut cfg = LqConfig::upright(n);
            cfg.max_angle_deg = max_angle;
            if let Some(e) = eq {
                cfg.equilibrium = Equilibrium::parse_for(&e, n)?;
            }
            if let Some(q) = q {
                cfg.weights.q = LqWeights::parse_q(&q)?;
            }
            if let Some(r) = r {
                cfg.weights.r = r;
            }
            let eq_name = cfg.equilibrium.to_string();
            let ctrl = LqBalance::new(&rig, cfg)?;
            eprintln!(
                "pendulum-controller: LQR at {eq_name}, K = {:?}, Riccati residual {:.1e}",
                ctrl.gain()
                    .iter()
                    .map(|k| (k * 1000.0).round() / 1000.0)
                    .collect::<Vec<_>>(),
                ctrl.riccati_residual()
            );
            Law::Balance(Box::new(ctrl))
        }
        "swingup" => {
            let autostart = match autostart.as_deref() {
                None => None,
                Some("two-dof") => Some(false),
                Some("feedforward") => Some(true),
                Some(o) => anyhow::bail!("--autostart {o:?}: two-dof or feedforward"),
            };
            let mut limits = TwoDofLimits::for_rig(rig.limits.acceleration, rig.limits.position);
            limits.max_tracking_error = max_tracking;
            limits.max_balance_angle = max_angle.to_radians();
            limits.feedforward_lead = lead_periods * period;
            eprintln!(
                "pendulum-controller: 2-DOF swing-up, waiting for a plan for rig {} (file hash {})",
                rig.name,
                rig::text_hash(&rig_text)
            );
            Law::Swingup(Box::new(Swingup {
                ctrl: None,
                limits,
                rig_hash: rig::text_hash(&rig_text),
                model: CartPendulum::new(&rig).context("model of the rig")?,
                rig: rig.clone(),
                balance_weights: match balance_gain_mode.as_str() {
                    "plan" => None,
                    "lqr" => {
                        let mut w = LqConfig::upright(n).weights;
                        if let Some(q) = &q {
                            w.q = LqWeights::parse_q(q)?;
                        }
                        if let Some(r) = r {
                            w.r = r;
                        }
                        Some(w)
                    }
                    other => anyhow::bail!("--balance-gain {other:?}: plan or lqr"),
                },
                autostart,
                start_after: Duration::from_secs_f64(start_after.max(0.0)),
                plan_at: None,
                state_timeout_s: timeout_ms * 1e-3,
                plans_refused: 0,
                exit_after,
                settled_since: None,
            }))
        }
        other => anyhow::bail!("--mode {other:?}: balance or swingup"),
    };

    let shutdown = Shutdown::install()?;
    let env = RosEnv::from_env()?;
    let topics = RigTopics::new(&ns);
    let mut node = RosNode::new(&topics.node("controller"), &env)?;
    let stream = qos::stream();
    let mut sample_sub = node.subscription::<RcpSample>(&topics.sample(), &stream)?;
    let mut state_sub = node.subscription::<JointState>(&topics.joint_states(), &stream)?;
    let command_pub = node.publisher::<RcpCommand>(&topics.command(), &stream)?;
    let diag_pub =
        node.publisher::<DiagnosticArray>(topics::DIAGNOSTICS, &qos::default_profile())?;
    let mut poll = Poll::new()?;
    poll.registry()
        .register(&mut sample_sub, SAMPLES, Interest::READABLE)?;
    poll.registry()
        .register(&mut state_sub, STATES, Interest::READABLE)?;
    let mut swingup_io = None;
    if matches!(law, Law::Swingup(_)) {
        let mut plan_sub = node.subscription::<Plan>(&topics.plan(), &qos::latched())?;
        let mut op_sub =
            node.subscription::<StringMsg>(&topics.controller_command(), &qos::default_profile())?;
        let status_pub =
            node.publisher::<ControllerStatus>(&topics.controller_status(), &stream)?;
        poll.registry()
            .register(&mut plan_sub, PLANS, Interest::READABLE)?;
        poll.registry()
            .register(&mut op_sub, OPERATOR, Interest::READABLE)?;
        swingup_io = Some((plan_sub, op_sub, status_pub));
    }

    let mut events = Events::with_capacity(8);
    let mut index = SampleIndex::new(256);
    let mut cart = CartTracker::default();
    let (mut seq, mut bad_states, mut inferred) = (0u32, 0u64, 0u64);
    let mut newest_sample: Option<(Header, u32)> = None;
    let mut last_state_t: Option<f64> = None;
    let mut answered: u32 = 0;
    let mut reported_fault = false;
    let mut finished = false;
    // The last command sent, and since when (wall clock) the newest sample has waited for an
    // answer: see the hold below.
    let mut last_out = ControlOutput {
        u: 0.0,
        armed: false,
    };
    let mut pending: Option<(u32, Instant)> = None;
    let publish =
        |out: ControlOutput, answers: u32, header: &Header, seq: &mut u32| -> anyhow::Result<()> {
            *seq = seq.wrapping_add(1);
            command_pub
                .publish(command(&map, out, *seq, answers, header))
                .map_err(|e| anyhow::anyhow!("publish command: {e}"))
        };
    while (hold_after_finish || !finished) && !shutdown.requested() {
        if let Err(e) = poll.poll(&mut events, Some(Duration::from_millis(20))) {
            if e.kind() == std::io::ErrorKind::Interrupted {
                continue;
            }
            return Err(e.into());
        }
        if let (Law::Swingup(s), Some((plan_sub, op_sub, _))) = (&mut law, &mut swingup_io) {
            while let Ok(Some((p, _))) = plan_sub.take() {
                s.plan(&p);
            }
            while let Ok(Some((c, _))) = op_sub.take() {
                s.operator(&c.data);
            }
            s.maybe_autostart();
        }
        // Samples first: a state's sample is (nearly always) already here, one hop away.
        let drain_samples = |index: &mut SampleIndex,
                             cart: &mut CartTracker,
                             newest: &mut Option<(Header, u32)>| {
            while let Ok(Some((s, _))) = sample_sub.take() {
                index.insert(s.header.stamp, s.sequence);
                let y = map.cart_zero_m
                    + s.encoder[map.cart_encoder] as f64 / rig.sensors.cart_counts_per_metre;
                cart.update(s.header.stamp.as_secs_f64(), y);
                *newest = Some((s.header.clone(), s.sequence));
            }
        };
        drain_samples(&mut index, &mut cart, &mut newest_sample);
        loop {
            let js = match state_sub.take() {
                Ok(Some((js, _))) => js,
                Ok(None) => break,
                Err(e) => {
                    bad_states += 1;
                    eprintln!("pendulum-controller: undecodable joint state: {e}");
                    continue;
                }
            };
            let out = match &mut law {
                Law::Balance(c) => c.step(&js).map_err(|e| e.to_string()),
                Law::Swingup(s) => match s.ctrl.as_mut() {
                    None => Ok(ControlOutput {
                        u: 0.0,
                        armed: false,
                    }),
                    Some(c) => match c.step(&js) {
                        Ok(o) => {
                            if let Some((_, _, status_pub)) = &swingup_io {
                                let _ = status_pub.publish(status_msg(&js.header, &o, c));
                            }
                            if !finished && s.finished(js.header.stamp.as_secs_f64(), &o) {
                                finished = true;
                                eprintln!(
                                    "pendulum-controller: run finished at t = {:.3} s in mode {}{}",
                                    js.header.stamp.as_secs_f64(),
                                    o.mode.name(),
                                    if hold_after_finish {
                                        "; holding until SIGINT"
                                    } else {
                                        ""
                                    }
                                );
                            }
                            Ok(ControlOutput {
                                u: o.u,
                                armed: o.armed,
                            })
                        }
                        Err(e) => Err(e.to_string()),
                    },
                },
            };
            let out = match out {
                Ok(o) => o,
                Err(e) => {
                    bad_states += 1;
                    if bad_states <= 10 {
                        eprintln!("pendulum-controller: {e}");
                    }
                    continue;
                }
            };
            last_state_t = Some(js.header.stamp.as_secs_f64());
            if let (Law::Balance(c), false) = (&law, reported_fault) {
                if let Some(f) = c.fault() {
                    eprintln!("pendulum-controller: FAULT, outputs disarmed: {f}");
                    reported_fault = true;
                }
            }
            if index.lookup(js.header.stamp).is_none() {
                drain_samples(&mut index, &mut cart, &mut newest_sample);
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
            answered = answers;
            last_out = out;
            publish(out, answers, &js.header, &mut seq)?;
        }
        // No joint state for the newest sample for too long: the estimator is gone.
        if let (Law::Swingup(s), Some((h, sample_seq))) = (&mut law, &newest_sample) {
            let t = h.stamp.as_secs_f64();
            let stale = last_state_t.is_none_or(|ls| t - ls > s.state_timeout_s);
            if let Some(c) = s.ctrl.as_mut() {
                if c.mode() != Mode::Idle && stale && *sample_seq != answered {
                    let y = cart.last.map_or(0.0, |(_, y)| y);
                    let o =
                        c.state_timeout(t, y, cart.velocity, "no joint state from the estimator");
                    if let Some((_, _, status_pub)) = &swingup_io {
                        let _ = status_pub.publish(status_msg(h, &o, c));
                    }
                    if !finished && s.finished(t, &o) {
                        finished = true;
                        eprintln!(
                            "pendulum-controller: run finished at t = {t:.3} s in mode {} (no joint state)",
                            o.mode.name()
                        );
                    }
                    answered = *sample_seq;
                    last_out = ControlOutput {
                        u: o.u,
                        armed: o.armed,
                    };
                    publish(last_out, *sample_seq, h, &mut seq)?;
                }
            }
        }
        // A sample that has waited HOLD_AFTER (wall clock) without a joint state: answer it
        // with the last command, as the unit would hold it. On a unit or a real-time
        // simulator the next samples keep coming and the stale check above acts (in sample
        // time) long before; in lockstep the simulator waits for this answer, so without it
        // a dead estimator would stop the clock and the state timeout could never expire.
        if let (Law::Swingup(s), Some((h, sample_seq))) = (&law, &newest_sample) {
            if *sample_seq == answered || s.ctrl.as_ref().is_none_or(|c| c.mode() == Mode::Idle) {
                pending = None;
            } else {
                match pending {
                    Some((p, since)) if p == *sample_seq => {
                        if since.elapsed() >= HOLD_AFTER {
                            answered = *sample_seq;
                            publish(last_out, *sample_seq, h, &mut seq)?;
                            pending = None;
                        }
                    }
                    _ => pending = Some((*sample_seq, Instant::now())),
                }
            }
        }
        if seq > 0 && seq % 1000 == 0 {
            diagnostics(&diag_pub, &law, &topics, seq, bad_states, inferred);
        }
    }
    eprintln!(
        "pendulum-controller: {seq} commands, {bad_states} bad states, {inferred} sample sequences inferred{}",
        match &law {
            Law::Balance(c) => c.fault().map(|f| format!(", fault: {f}")).unwrap_or_default(),
            Law::Swingup(s) => s
                .ctrl
                .as_ref()
                .map(|c| format!(", mode {}: {}", c.mode().name(), c.reason()))
                .unwrap_or_else(|| ", no plan received".into()),
        }
    );
    std::thread::sleep(Duration::from_millis(200));
    Ok(())
}

fn diagnostics(
    diag_pub: &Publisher<DiagnosticArray>,
    law: &Law,
    topics: &RigTopics,
    seq: u32,
    bad_states: u64,
    inferred: u64,
) {
    let (level, message, name) = match law {
        Law::Balance(c) => (
            if c.fault().is_some() {
                DiagnosticStatus::ERROR
            } else if bad_states > 0 {
                DiagnosticStatus::WARN
            } else {
                DiagnosticStatus::OK
            },
            c.fault().unwrap_or("balancing").to_string(),
            "pendulum_controller: lq",
        ),
        Law::Swingup(s) => (
            if s.plans_refused > 0 || bad_states > 0 {
                DiagnosticStatus::WARN
            } else {
                DiagnosticStatus::OK
            },
            s.ctrl
                .as_ref()
                .map_or("no plan".to_string(), |c| c.mode().name().to_string()),
            "pendulum_controller: 2dof",
        ),
    };
    let d = DiagnosticArray {
        header: Header {
            stamp: pendulum_msgs::Time::now_wall(),
            frame_id: topics.namespace().into(),
        },
        status: vec![DiagnosticStatus {
            level,
            name: name.into(),
            message,
            hardware_id: topics.namespace().into(),
            values: vec![
                KeyValue::new("commands", seq),
                KeyValue::new("bad_states", bad_states),
                KeyValue::new("inferred_sample_sequences", inferred),
            ],
        }],
    };
    let _ = diag_pub.publish(d);
}
