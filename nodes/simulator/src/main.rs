//! `pendulum-sim`: the plant simulator as a ROS 2 node (see the crate doc for topics and
//! semantics).

use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context as _};
use pendulum_model::rotary::{is_rotary_rig_file, RotaryRig};
use pendulum_model::{CartPendulum, Rig};
use pendulum_msgs::io::ChannelMap;
use pendulum_msgs::rotary_io::RotaryChannelMap;
use pendulum_msgs::DiagnosticArray;
use pendulum_msgs::{Clock, KeyValue, RcpCommand, Time};
use pendulum_ros::args::Args;
use pendulum_ros::shutdown::Shutdown;
use pendulum_ros::topics::{self, RigTopics};
use pendulum_ros::{qos, RosEnv, RosNode};
use pendulum_sim::rotary::{RotarySimConfig, RotarySimulator};
use pendulum_sim::{initial_state, LatencyStats, SimConfig, SimStats, Simulator, TickOutput};

/// The cart or the rotary rig, behind the same tick loop.
enum Sim {
    Cart(Box<Simulator>),
    Rotary(Box<RotarySimulator>),
}

impl Sim {
    fn period(&self) -> f64 {
        match self {
            Sim::Cart(s) => s.period(),
            Sim::Rotary(s) => s.period(),
        }
    }
    fn time(&self) -> f64 {
        match self {
            Sim::Cart(s) => s.time(),
            Sim::Rotary(s) => s.time(),
        }
    }
    fn last_sequence(&self) -> u32 {
        match self {
            Sim::Cart(s) => s.last_sequence(),
            Sim::Rotary(s) => s.last_sequence(),
        }
    }
    fn stats(&self) -> &SimStats {
        match self {
            Sim::Cart(s) => s.stats(),
            Sim::Rotary(s) => s.stats(),
        }
    }
    fn tick(&mut self, received: &[RcpCommand], stamp: Time) -> TickOutput {
        match self {
            Sim::Cart(s) => s.tick(received, stamp),
            Sim::Rotary(s) => s.tick(received, stamp),
        }
    }
    fn diagnostics(&self, stamp: Time, extra: Vec<KeyValue>) -> DiagnosticArray {
        match self {
            Sim::Cart(s) => s.diagnostics(stamp, extra),
            Sim::Rotary(s) => s.diagnostics(stamp, extra),
        }
    }
}

/// `S:RADPS,S:RADPS,…`: pendulum-rate impulses at sim times (rotary rig).
fn parse_impulses(s: &str) -> anyhow::Result<Vec<(f64, f64)>> {
    s.split(',')
        .map(|p| {
            let (t, v) = p
                .split_once(':')
                .with_context(|| format!("--impulse {p:?}: expected SECONDS:RAD_PER_S"))?;
            let t: f64 = t
                .trim()
                .parse()
                .with_context(|| format!("--impulse time {t:?}"))?;
            let v: f64 = v
                .trim()
                .parse()
                .with_context(|| format!("--impulse rate {v:?}"))?;
            if !(t.is_finite() && t >= 0.0 && v.is_finite()) {
                bail!("--impulse {p:?}: time must be >= 0 and both finite");
            }
            Ok((t, v))
        })
        .collect()
}

const USAGE: &str = "\
usage: pendulum-sim --rig FILE [options]
  --rig FILE              rig file (YAML), e.g. nodes/model/rigs/triple-table2.yaml, or a rotary
                          rig (nodes/model/rigs/rotary-qube2.yaml: recognised by its `motor:`)
  --channels FILE         channel map (YAML); default: cart on encoder 0, links on 1.., accel on
                          DAC 0; rotary: arm on encoder 0, pendulum on 1, motor on PWM 0 (10 V)
  --ns NAME               topic namespace (default cart_pendulum; rotary_pendulum for a rotary rig)
 rotary rig only:
  --arm DEG               initial arm angle (default 0)
  --alpha DEG             initial pendulum angle from upright (default 180: hanging)
  --impulse S:R,..        add R rad/s to the pendulum rate at sim time S (disturbance taps)
  --rate HZ               sample rate, 1..2000 (default 1000)
  --lockstep              advance one sample per command and publish /clock (default: real time)
  --duration S            stop after S seconds of sim time (default 0: until SIGINT/SIGTERM)
  --theta DEG,DEG,..      initial joint angles [deg] (paper coordinates; default 0,..: upright)
  --cart M                initial cart position [m] (default 0)
  --noise COUNTS          std of additive encoder noise [counts] (default 0)
  --seed N                noise seed (default 1)
  --substeps N            RK4 steps per sample (default 2)
  --param-error F         simulate a plant whose link masses, lengths, centres of mass and
                          inertias each differ from the rig file by a uniform +-F (default 0)
  --param-seed N          seed of that draw (default 1)
  --wait-subscribers N    wait for N subscribers of rcp/sample and a command publisher before
                          the first tick (default 2: estimator and recorder)
  --wait-timeout S        give up waiting after S seconds and start anyway (default 20)
  --start-delay S         after the subscribers matched, wait S seconds more before the first
                          tick, so that every reader is ready for sample 1 (default 0.5)
  --step-timeout S        lockstep: wait at most S seconds for a command (default 2)
  --latency-out FILE      write every measured loop latency [us], one per line, at exit";

fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("pendulum-sim: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn parse_angles(s: &str) -> anyhow::Result<Vec<f64>> {
    s.split(',')
        .map(|p| {
            p.trim()
                .parse::<f64>()
                .map(f64::to_radians)
                .with_context(|| format!("--theta: {p:?} is not a number of degrees"))
        })
        .collect()
}

/// A command and when it arrived.
struct Arrival {
    cmd: RcpCommand,
    at: Instant,
}

/// Commands received since the last tick, and the loop latency of those that answer the last
/// published sample.
#[derive(Default)]
struct Inbox {
    pending: Vec<RcpCommand>,
    latency: LatencyStats,
    /// (sequence, publish instant) of the last samples, oldest first.
    published: std::collections::VecDeque<(u32, Instant)>,
}

impl Inbox {
    /// How many published samples are remembered for matching late answers.
    const HISTORY: usize = 256;

    fn published(&mut self, seq: u32, at: Instant) {
        if self.published.len() == Self::HISTORY {
            self.published.pop_front();
        }
        self.published.push_back((seq, at));
    }

    fn take(&mut self, a: Arrival) {
        // The first answer to a sample counts (late ones too, so that the tail is measured).
        if let Some(i) = self
            .published
            .iter()
            .rposition(|(s, _)| *s == a.cmd.answers_sample)
        {
            let (_, t) = self.published.remove(i).expect("index from rposition");
            self.latency
                .record(a.at.saturating_duration_since(t).as_micros() as u32);
        }
        self.pending.push(a.cmd);
    }
}

fn run() -> anyhow::Result<()> {
    let mut args = Args::from_env(&["lockstep"], USAGE)?;
    let rig_path: String = args.required("rig")?;
    let channels_path = args.opt("channels");
    let rotary = is_rotary_rig_file(&rig_path);
    let ns: String = args.get(
        "ns",
        if rotary {
            topics::ROTARY_PENDULUM.to_string()
        } else {
            topics::CART_PENDULUM.to_string()
        },
    )?;
    let arm_deg: f64 = args.get("arm", 0.0)?;
    let alpha_deg: f64 = args.get("alpha", 180.0)?;
    let mut impulses = match args.opt("impulse") {
        None => vec![],
        Some(s) => parse_impulses(&s)?,
    };
    let rate: f64 = args.get("rate", 1000.0)?;
    let lockstep = args.flag("lockstep");
    let duration: f64 = args.get("duration", 0.0)?;
    let theta = args.opt("theta");
    let cart: f64 = args.get("cart", 0.0)?;
    let noise: f64 = args.get("noise", 0.0)?;
    let seed: u64 = args.get("seed", 1)?;
    let substeps: u32 = args.get("substeps", 2)?;
    let param_error: f64 = args.get("param-error", 0.0)?;
    let param_seed: u64 = args.get("param-seed", 1)?;
    let wait_subscribers: usize = args.get("wait-subscribers", 2)?;
    let wait_timeout: f64 = args.get("wait-timeout", 20.0)?;
    let step_timeout: f64 = args.get("step-timeout", 2.0)?;
    let start_delay: f64 = args.get("start-delay", 0.5)?;
    let latency_out = args.opt("latency-out");
    args.finish()?;

    let topics = RigTopics::new(&ns);
    let (mut sim, rig_name, links) = if rotary {
        if theta.is_some() || cart != 0.0 || param_error != 0.0 {
            bail!("--theta, --cart and --param-error are for cart rigs; use --arm/--alpha");
        }
        let rig = RotaryRig::load(&rig_path)?;
        let channels = RotaryChannelMap::load_or_default(channels_path.as_deref())
            .map_err(|e| anyhow::anyhow!(e))?;
        let cfg = RotarySimConfig {
            rate_hz: rate,
            substeps,
            encoder_noise_counts: noise,
            seed,
            channels,
            frame_id: topics.namespace().to_string(),
        };
        let x0 = [arm_deg.to_radians(), alpha_deg.to_radians(), 0.0, 0.0];
        let name = rig.name.clone();
        (
            Sim::Rotary(Box::new(RotarySimulator::new(&rig, cfg, x0)?)),
            name,
            "rotary".to_string(),
        )
    } else {
        if !impulses.is_empty() {
            bail!("--impulse is for rotary rigs");
        }
        cart_sim(
            &rig_path,
            channels_path.as_deref(),
            &topics,
            theta,
            cart,
            (rate, substeps, noise, seed),
            (param_error, param_seed),
        )?
    };
    impulses.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut impulses = std::collections::VecDeque::from(impulses);
    let period = Duration::from_secs_f64(sim.period());

    let shutdown = Shutdown::install()?;
    let env = RosEnv::from_env()?;
    let mut node = RosNode::new(&topics.node("sim"), &env)?;
    let stream = qos::stream();
    let sample_pub = node.publisher(&topics.sample(), &stream)?;
    let truth_pub = node.publisher(&topics.true_state(), &stream)?;
    let clock_pub = node.publisher::<Clock>(topics::CLOCK, &qos::default_profile())?;
    let diag_pub = node.publisher(topics::DIAGNOSTICS, &qos::default_profile())?;
    let command_sub = node.subscription::<RcpCommand>(&topics.command(), &stream)?;

    eprintln!(
        "pendulum-sim: {} ({}) at {rate} Hz, {}, domain {}{}",
        rig_name,
        links,
        if lockstep { "lockstep" } else { "real time" },
        env.domain_id,
        if env.localhost_only {
            ", localhost only"
        } else {
            ""
        }
    );
    let stop = || shutdown.requested();
    let wait = Duration::from_secs_f64(wait_timeout);
    let got = node.wait_for_subscribers(&sample_pub, wait_subscribers, wait, stop);
    let cmd_pubs = node.wait_for_publishers(&command_sub, 1, wait, stop);
    // A writer counts a reader as matched before the reader has finished matching the writer;
    // a sample published in between is lost to a volatile reader (SPEC §7).
    std::thread::sleep(Duration::from_secs_f64(start_delay.clamp(0.0, 60.0)));
    eprintln!(
        "pendulum-sim: {got} sample subscriber(s), {cmd_pubs} command publisher(s); starting"
    );

    // Commands are received on their own thread so that their arrival time is exact while the
    // main thread sleeps until the next tick.
    let (tx, rx) = mpsc::channel::<Arrival>();
    pendulum_ros::spawn_receiver(
        "commands",
        "pendulum-sim",
        command_sub,
        shutdown.clone(),
        || {},
        move |cmd, at| tx.send(Arrival { cmd, at }).is_ok(),
    )?;

    let mut inbox = Inbox::default();
    let mut overruns = 0u64;
    let start = Instant::now();
    let mut next_tick = start;
    let step_timeout = Duration::from_secs_f64(step_timeout);
    let diag_every = (rate.round() as u64).max(1);

    while !shutdown.requested() && (duration <= 0.0 || sim.time() < duration - 1e-9) {
        if lockstep {
            // Wait for the answer to the last sample (none is owed before the first).
            if sim.last_sequence() > 0 {
                let deadline = Instant::now() + step_timeout;
                let want = sim.last_sequence();
                while !inbox.pending.iter().any(|c| c.answers_sample == want) {
                    let left = deadline.saturating_duration_since(Instant::now());
                    if left.is_zero() || shutdown.requested() {
                        break;
                    }
                    match rx.recv_timeout(left.min(Duration::from_millis(100))) {
                        Ok(a) => inbox.take(a),
                        Err(mpsc::RecvTimeoutError::Timeout) => {}
                        Err(mpsc::RecvTimeoutError::Disconnected) => bail!("command thread ended"),
                    }
                }
            }
        } else {
            let now = Instant::now();
            if next_tick > now {
                std::thread::sleep(next_tick - now);
            } else if now - next_tick > period {
                overruns += 1;
            }
            next_tick += period;
            if Instant::now() > next_tick + 10 * period {
                // Far behind (suspended?): re-anchor instead of bursting.
                next_tick = Instant::now() + period;
            }
        }
        while let Ok(a) = rx.try_recv() {
            inbox.take(a);
        }
        let stamp = if lockstep {
            Time::from_secs_f64(sim.time())
        } else {
            Time::now_wall()
        };
        if let Sim::Rotary(r) = &mut sim {
            while impulses.front().is_some_and(|(t, _)| *t <= r.time() + 1e-9) {
                if let Some((t, v)) = impulses.pop_front() {
                    eprintln!("pendulum-sim: impulse {v} rad/s on the pendulum at {t} s");
                    r.kick(v);
                }
            }
        }
        let out = sim.tick(&inbox.pending, stamp);
        inbox.pending.clear();
        if lockstep {
            clock_pub
                .publish(Clock { clock: stamp })
                .map_err(|e| anyhow::anyhow!("publish /clock: {e}"))?;
        }
        let seq = out.sample.sequence;
        sample_pub
            .publish(out.sample)
            .map_err(|e| anyhow::anyhow!("publish sample {seq}: {e}"))?;
        inbox.published(seq, Instant::now());
        truth_pub
            .publish(out.true_state)
            .map_err(|e| anyhow::anyhow!("publish true state: {e}"))?;
        if sim.stats().ticks % diag_every == 0 {
            let d = sim.diagnostics(stamp, latency_values(&inbox.latency, overruns));
            let _ = diag_pub.publish(d);
        }
    }
    // Collect the answer to the last sample, so that the count is complete.
    let end = Instant::now() + Duration::from_millis(200);
    while let Ok(a) = rx.recv_timeout(end.saturating_duration_since(Instant::now())) {
        inbox.take(a);
    }
    let stamp = if lockstep {
        Time::from_secs_f64(sim.time())
    } else {
        Time::now_wall()
    };
    let _ = diag_pub.publish(sim.diagnostics(stamp, latency_values(&inbox.latency, overruns)));
    let s = sim.stats();
    let p = inbox.latency.percentiles();
    eprintln!(
        "pendulum-sim: {} ticks ({:.3} s sim time, {:.3} s wall), {} late, {} bad commands, {} overruns, {} end-stop ticks; loop latency {}",
        s.ticks,
        sim.time(),
        start.elapsed().as_secs_f64(),
        s.late_commands,
        s.bad_commands,
        overruns,
        s.end_stop_ticks,
        p.map_or("n/a".to_string(), |p| format!(
            "p50 {} us, p99 {} us, max {} us over {}",
            p.p50, p.p99, p.max, p.count
        ))
    );
    if let Some(path) = latency_out {
        inbox
            .latency
            .write_lines(std::path::Path::new(&path))
            .with_context(|| format!("writing {path}"))?;
    }
    // Give the last messages time to be acknowledged before the participant goes away.
    std::thread::sleep(Duration::from_millis(300));
    Ok(())
}

fn latency_values(latency: &LatencyStats, overruns: u64) -> Vec<KeyValue> {
    let mut v = vec![KeyValue::new("overruns", overruns)];
    if let Some(p) = latency.percentiles() {
        v.push(KeyValue::new("loop_latency_count", p.count));
        v.push(KeyValue::new("loop_latency_p50_us", p.p50));
        v.push(KeyValue::new("loop_latency_p99_us", p.p99));
        v.push(KeyValue::new("loop_latency_max_us", p.max));
    }
    v
}

/// The cart simulator of `--rig` (the path before rotary rigs existed, unchanged).
fn cart_sim(
    rig_path: &str,
    channels_path: Option<&str>,
    topics: &RigTopics,
    theta: Option<String>,
    cart: f64,
    (rate, substeps, noise, seed): (f64, u32, f64, u64),
    (param_error, param_seed): (f64, u64),
) -> anyhow::Result<(Sim, String, String)> {
    let rig = Rig::load(rig_path)?;
    if !(0.0..0.5).contains(&param_error) {
        bail!("--param-error {param_error}: must be in [0, 0.5)");
    }
    let rig = if param_error > 0.0 {
        let mut g = pendulum_sim::rng::SplitMix64::new(param_seed);
        let p = rig.perturbed(param_error, || g.uniform());
        p.validate()
            .map_err(|e| anyhow::anyhow!("perturbed rig: {e}"))?;
        eprintln!(
            "pendulum-sim: plant differs from {rig_path} by up to {param_error}: {:?}",
            p.links
        );
        p
    } else {
        rig
    };
    let n = rig.links.len();
    let channels = ChannelMap::load_or_default(channels_path, n)?;
    let angles = match theta {
        None => vec![0.0; n],
        Some(s) => parse_angles(&s)?,
    };
    let model = CartPendulum::new(&rig)?;
    let x0 = initial_state(&model, &angles, cart)?;
    let cfg = SimConfig {
        rate_hz: rate,
        substeps,
        encoder_noise_counts: noise,
        seed,
        channels,
        frame_id: topics.namespace().to_string(),
    };
    let sim = Simulator::new(&rig, cfg, &x0)?;
    let name = rig.name.clone();
    Ok((Sim::Cart(Box::new(sim)), name, format!("{n} links")))
}
