//! `pendulum-exciter`: drives the cart for identification experiments. Answers every
//! `rcp/sample` with one `rcp/command` (armed), the cart acceleration from the chosen signal:
//! `hold` (u = 0: the cart held still by the ideal drive while released links swing freely) or
//! `multisine` (a windowed multisine of the cart position within the rail, velocity and
//! acceleration limits, `pendulum_identify::excite`).
//!
//! | topic | type | direction | QoS |
//! |---|---|---|---|
//! | `/<ns>/rcp/sample` | `pendulum_msgs/msg/RcpSample` | sub | reliable, volatile, keep-last 1000 |
//! | `/<ns>/rcp/command` | `pendulum_msgs/msg/RcpCommand` | pub | same |

use std::time::Duration;

use anyhow::Context as _;
use pendulum_identify::{Multisine, MultisineSpec};
use pendulum_model::Rig;
use pendulum_msgs::io::ChannelMap;
use pendulum_msgs::{RcpCommand, RcpSample};
use pendulum_ros::args::Args;
use pendulum_ros::mio1::{Events, Interest, Poll, Token};
use pendulum_ros::shutdown::Shutdown;
use pendulum_ros::topics::{self, RigTopics};
use pendulum_ros::{qos, RosEnv, RosNode};

const USAGE: &str = "\
usage: pendulum-exciter --rig FILE [options]
  --rig FILE          rig file (YAML): number of links and the cart limits
  --channels FILE     channel map (YAML); default: acceleration on DAC 0, 3 (m/s^2)/V
  --ns NAME           topic namespace (default cart_pendulum)
  --rate HZ           the unit's sample rate (default 1000)
  --signal S          hold (u = 0, default) or multisine
 multisine (cart position y(t) = window * sum of sines, u = y''; starts and ends at rest):
  --duration S        length (default 10)
  --f-min HZ          lowest frequency (default 0.3)
  --f-max HZ          highest frequency (default 4)
  --components K      number of sines (default 10)
  --ramp S            ramp in and out (default 0.8)
  --max-position M    |y| bound (default 0.6 x the rig's rail limit)
  --max-velocity V    |y'| bound (default 0.75 x the rig's limit)
  --max-accel A       |u| bound (default 8, at most the rig's limit)";

const SAMPLES: Token = Token(0);

fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("pendulum-exciter: {e:#}");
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
    let signal: String = args.get("signal", "hold".to_string())?;
    let rig = Rig::load(&rig_path)?;
    let spec = MultisineSpec {
        duration_s: args.get("duration", 10.0)?,
        f_min_hz: args.get("f-min", 0.3)?,
        f_max_hz: args.get("f-max", 4.0)?,
        components: args.get("components", 10)?,
        ramp_s: args.get("ramp", 0.8)?,
        max_position_m: args.get("max-position", 0.6 * rig.limits.position)?,
        max_velocity_m_s: args.get("max-velocity", 0.75 * rig.limits.velocity)?,
        max_accel_m_s2: args.get("max-accel", 8.0f64.min(rig.limits.acceleration))?,
    };
    args.finish()?;
    if !(rate > 0.0 && rate <= 2000.0) {
        anyhow::bail!("--rate {rate}: the unit samples at up to 2000 Hz");
    }
    if spec.max_position_m > rig.limits.position
        || spec.max_velocity_m_s > rig.limits.velocity
        || spec.max_accel_m_s2 > rig.limits.acceleration
    {
        anyhow::bail!(
            "the multisine bounds exceed the rig's limits {:?}",
            rig.limits
        );
    }
    let ms = match signal.as_str() {
        "hold" => None,
        "multisine" => Some(Multisine::new(spec.clone()).context("--signal multisine")?),
        other => anyhow::bail!("--signal {other:?}: hold or multisine"),
    };
    let period = 1.0 / rate;
    let map = ChannelMap::load_or_default(channels_path.as_deref(), rig.links.len())?;
    match &ms {
        None => eprintln!("pendulum-exciter: hold (u = 0, armed)"),
        Some(m) => eprintln!(
            "pendulum-exciter: multisine {:.1} s, {}..{} Hz, {} sines, |y| <= {} m, |y'| <= {} m/s, |u| <= {} m/s^2",
            m.spec().duration_s,
            m.spec().f_min_hz,
            m.spec().f_max_hz,
            m.spec().components,
            m.spec().max_position_m,
            m.spec().max_velocity_m_s,
            m.spec().max_accel_m_s2
        ),
    }

    let shutdown = Shutdown::install()?;
    let env = RosEnv::from_env()?;
    let topics = RigTopics::new(&ns);
    let mut node = RosNode::new(&topics.node("exciter"), &env)?;
    let stream = qos::stream();
    let mut sample_sub = node.subscription::<RcpSample>(&topics.sample(), &stream)?;
    let command_pub = node.publisher::<RcpCommand>(&topics.command(), &stream)?;
    let mut poll = Poll::new()?;
    poll.registry()
        .register(&mut sample_sub, SAMPLES, Interest::READABLE)?;
    let mut events = Events::with_capacity(8);
    let mut seq = 0u32;
    let mut t0_us: Option<u64> = None;
    let mut done_reported = false;
    while !shutdown.requested() {
        if let Err(e) = poll.poll(&mut events, Some(Duration::from_millis(100))) {
            if e.kind() == std::io::ErrorKind::Interrupted {
                continue;
            }
            return Err(e.into());
        }
        while let Ok(Some((s, _))) = sample_sub.take() {
            let t0 = *t0_us.get_or_insert(s.unit_time_us);
            let t = s.unit_time_us.saturating_sub(t0) as f64 * 1e-6;
            // The answer to this sample is applied over the next sample interval: its midpoint.
            let u = ms
                .as_ref()
                .map_or(0.0, |m| m.acceleration(t + 1.5 * period));
            if let Some(m) = &ms {
                if t > m.spec().duration_s && !done_reported {
                    eprintln!("pendulum-exciter: multisine finished at t = {t:.3} s; holding");
                    done_reported = true;
                }
            }
            seq = seq.wrapping_add(1);
            let mut c = RcpCommand {
                header: s.header.clone(),
                sequence: seq,
                answers_sample: s.sequence,
                flags: RcpCommand::FLAG_ARM,
                ..RcpCommand::default()
            };
            c.dac[map.accel_dac] = map.accel_to_volts(u);
            command_pub
                .publish(c)
                .map_err(|e| anyhow::anyhow!("publish command: {e}"))?;
        }
    }
    eprintln!("pendulum-exciter: {seq} commands sent");
    Ok(())
}
