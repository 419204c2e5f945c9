//! The command lines of `pendulum-bridge` and `pendulum-vunit` (feature `cli`): their
//! arguments, the bridge node they launch and the virtual unit they build.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{bail, Context as _};
use pendulum_model::Rig;
use pendulum_msgs::io::ChannelMap;
use pendulum_runtime::cli as parse;
use pendulum_runtime::topics::{self, RigTopics};
use pendulum_runtime::{Launch, Wait};

use crate::node::{BridgeNode, BridgeNodeConfig};
use crate::plant::DriveChain;
use crate::protocol;
use crate::transport::{LinkSpec, UnitLinkSpec};
use crate::unit::{UnitConfig, VirtualUnit};
use crate::vunit::{Framing, Vunit, VunitConfig};
use crate::{Bridge, BridgeConfig};

/// Where the unit is: exactly one of a serial device and a UDP address.
#[derive(clap::Args, Debug, Clone)]
#[group(required = true, multiple = false)]
pub struct UnitAddress {
    /// The unit's serial device (USB CDC, e.g. /dev/ttyACM0, or a pendulum-vunit pty); it is
    /// reopened whenever it vanishes.
    #[arg(long, value_name = "PATH")]
    pub serial: Option<PathBuf>,
    /// The unit's UDP address.
    #[arg(long, value_name = "ADDR:PORT")]
    pub udp: Option<String>,
}

/// The LW-RCP02 unit on ROS 2: samples to rcp/sample, rcp/command to the unit (through the
/// host-side cart drive unless the config says pass-through), /diagnostics.
#[derive(clap::Args, Debug, Clone)]
pub struct BridgeArgs {
    /// Rig file (YAML): encoder resolution and rail limits for the cart drive.
    #[arg(long)]
    pub rig: String,
    /// Where the unit is.
    #[command(flatten)]
    pub unit: UnitAddress,
    /// UDP: local address to bind.
    #[arg(long, default_value = "0.0.0.0:0", value_name = "ADDR:PORT")]
    pub bind: String,
    /// Bridge config (YAML): channel map, scaling, cart drive, watchdog, link options
    /// (default: the values of nodes/bridge/config/bldc-drive.yaml without its link options).
    #[arg(long)]
    pub config: Option<String>,
    /// Topic namespace.
    #[arg(long, default_value = topics::CART_PENDULUM)]
    pub ns: String,
    /// Ask the unit for this sample rate [Hz] and insist on it (at most 2000; 0: the
    /// unit's).
    #[arg(long, default_value_t = 0.0, value_parser = parse::non_negative)]
    pub rate: f64,
    /// Wait for this many rcp/sample subscribers before the handshake.
    #[arg(long, default_value_t = 0)]
    pub wait_subscribers: usize,
    /// Give up waiting after this many seconds and start anyway.
    #[arg(long, default_value = "20", value_parser = parse::seconds)]
    pub wait_timeout: Duration,
    /// No sample for this many milliseconds: the unit is gone, handshake again.
    #[arg(long, default_value_t = 200, value_name = "MS",
          value_parser = clap::value_parser!(u64).range(1..))]
    pub sample_timeout: u64,
    /// Log the loop statistics (controller loop and unit-measured sample->command times,
    /// deadline timer lateness, late commands, held set-points) over each window of this
    /// many seconds.
    #[arg(long, value_name = "S", value_parser = parse::positive)]
    pub stats_every: Option<f64>,
}

impl BridgeArgs {
    /// The link these arguments name.
    pub fn link(&self) -> LinkSpec {
        match (&self.unit.serial, &self.unit.udp) {
            (Some(p), _) => LinkSpec::Serial(p.clone()),
            (None, Some(a)) => LinkSpec::Udp {
                unit: a.clone(),
                bind: self.bind.clone(),
            },
            // clap's group requires one of them.
            (None, None) => LinkSpec::Udp {
                unit: String::new(),
                bind: self.bind.clone(),
            },
        }
    }
}

/// Reads a YAML file into `T` with `parse`, naming the file in errors.
fn load<T, E>(path: &str, parse: impl FnOnce(&str) -> Result<T, E>) -> anyhow::Result<T>
where
    E: std::error::Error + Send + Sync + 'static,
{
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {path}"))?;
    parse(&text).with_context(|| path.to_string())
}

/// The bridge node of `a`, waiting for `--wait-subscribers` sample subscribers.
pub fn launch(a: &BridgeArgs) -> anyhow::Result<Launch> {
    if a.rate > 2000.0 {
        bail!("--rate {}: the unit samples at most at 2000 Hz", a.rate);
    }
    let rig = Rig::load(&a.rig)?;
    let n = rig.links.len();
    let cfg = match &a.config {
        None => BridgeConfig::for_links(n),
        Some(p) => load(p, |t| BridgeConfig::from_yaml(t, n))?,
    };
    let mode = if cfg.drive.is_some() {
        "cart drive (acceleration -> velocity loop -> BLDC duty)"
    } else {
        "pass-through"
    };
    let topics = RigTopics::new(&a.ns);
    let bridge = Bridge::new(
        cfg,
        rig.sensors.cart_counts_per_metre,
        rig.limits.velocity,
        topics.namespace(),
    )?;
    let (kind, name) = a.link().kind_and_name();
    let mut nc = BridgeNodeConfig::new(&a.ns, kind, &name);
    if a.rate > 0.0 {
        nc.requested_period_us = (1e6 / a.rate).round() as u32;
    }
    nc.sample_timeout_s = a.sample_timeout as f64 * 1e-3;
    nc.stats_every_s = a.stats_every;
    let mut l = Launch::new(
        BridgeNode::new(bridge, nc),
        format!("{} on lw-rcp02:{name}, {mode}", rig.name),
    );
    if a.wait_subscribers > 0 {
        l.wait = vec![Wait::Subscribers {
            topic: topics.sample(),
            count: a.wait_subscribers,
        }];
        l.wait_timeout_s = a.wait_timeout.as_secs_f64();
    }
    Ok(l)
}

/// A sample rate the unit can run at: 1..=2000 Hz.
fn unit_rate(s: &str) -> Result<f64, String> {
    let v = parse::positive(s)?;
    if !(1.0..=2000.0).contains(&v) {
        return Err(format!("{s}: the unit samples at 1..=2000 Hz"));
    }
    Ok(v)
}

/// A probability 0..=1.
fn probability(s: &str) -> Result<f64, String> {
    let v = parse::non_negative(s)?;
    if v > 1.0 {
        return Err(format!("{s}: a probability 0..1"));
    }
    Ok(v)
}

/// A virtual LW-RCP02 on a pty (the default; like the unit's USB CDC port) or UDP: the plant
/// with the BLDC drive chain, the unit's clock and latching watchdog. Not a ROS node.
#[derive(clap::Args, Debug, Clone)]
pub struct VunitArgs {
    /// Rig file (YAML): links, encoders, rail.
    #[arg(long)]
    pub rig: String,
    /// Speak on a new pty (the default) and symlink PATH to it (a stable name, as udev's
    /// /dev/serial/by-id links are); the pty path is printed.
    #[arg(long, value_name = "PATH", conflicts_with = "udp")]
    pub pty_link: Option<PathBuf>,
    /// Speak UDP on this local address instead (e.g. 127.0.0.1:47100).
    #[arg(long, value_name = "ADDR:PORT")]
    pub udp: Option<String>,
    /// Sample rate [Hz], 1..=2000 (a HELLO may ask for another before the first tick).
    #[arg(long, default_value_t = 1000.0, value_parser = unit_rate)]
    pub rate: f64,
    /// Watchdog [ticks] until a command sets one.
    #[arg(long, default_value_t = 3)]
    pub watchdog: u16,
    /// Initial joint angles [deg] (paper coordinates; default 0,..: upright).
    #[arg(long, value_parser = parse::numbers, allow_hyphen_values = true, value_name = "DEG,DEG,..")]
    pub theta: Option<std::vec::Vec<f64>>,
    /// Initial cart position [m].
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub cart: f64,
    /// Hold the plant at its initial state until the first armed command.
    #[arg(long)]
    pub hold_until_armed: bool,
    /// Exit this many seconds of unit time after the plant was released (0: run until
    /// SIGINT/SIGTERM).
    #[arg(long, default_value_t = 0.0, value_parser = parse::non_negative, value_name = "S")]
    pub duration: f64,
    /// Drive-chain parameters (YAML, pendulum_bridge::plant::DriveChain).
    #[arg(long)]
    pub drive: Option<String>,
    /// Channel map (YAML); default: cart on encoder 0, links on 1..
    #[arg(long)]
    pub channels: Option<String>,
    /// BLDC output driving the cart.
    #[arg(long, default_value_t = 0)]
    pub bldc: usize,
    /// RK4 steps per tick.
    #[arg(long, default_value_t = 2)]
    pub substeps: u32,
    /// Flip one bit in each byte sent or received with this probability (fault tests).
    #[arg(long, default_value_t = 0.0, value_parser = probability, value_name = "P")]
    pub corrupt: f64,
    /// Seed of the corruption.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Put this in the version byte of every frame sent (testing receivers).
    #[arg(long, default_value_t = protocol::VERSION)]
    pub protocol_version: u8,
}

impl VunitArgs {
    /// The link these arguments name.
    pub fn link(&self) -> UnitLinkSpec {
        match &self.udp {
            Some(a) => UnitLinkSpec::Udp(a.clone()),
            None => UnitLinkSpec::Pty(self.pty_link.clone()),
        }
    }

    /// The virtual unit of these arguments speaking with `framing`, its first tick due at
    /// `t0_ns` on the caller's clock, and a line that describes it.
    pub fn unit(&self, framing: Framing, t0_ns: i64) -> anyhow::Result<(Vunit, String)> {
        let rig = Rig::load(&self.rig)?;
        let n = rig.links.len();
        let channels = match &self.channels {
            None => ChannelMap::for_links(n),
            Some(p) => load(p, |t| ChannelMap::from_yaml(t, n))?,
        };
        let drive: DriveChain = match &self.drive {
            None => DriveChain::default(),
            Some(p) => load(p, |t| serde_yaml_ng::from_str(t))?,
        };
        let mut x0 = vec![0.0; 2 * n + 3];
        x0[0] = self.cart;
        if let Some(t) = &self.theta {
            if t.len() != n {
                bail!("--theta: {} angles for a rig of {n} links", t.len());
            }
            for (x, d) in x0[1..=n].iter_mut().zip(t) {
                *x = d.to_radians();
            }
        }
        let cfg = UnitConfig {
            period_us: (1e6 / self.rate).round() as u32,
            watchdog_ticks: self.watchdog,
            substeps: self.substeps,
            channels,
            bldc_channel: self.bldc,
            hold_until_armed: self.hold_until_armed,
        };
        let unit = VirtualUnit::new(&rig, drive, cfg, &x0)?;
        let what = format!(
            "{} ({n} links), {} us period, watchdog {} ticks{}{}",
            rig.name,
            unit.period_us(),
            self.watchdog,
            if self.hold_until_armed {
                ", held until armed"
            } else {
                ""
            },
            if self.corrupt > 0.0 {
                format!(", corrupting {:.3} % of bytes", self.corrupt * 100.0)
            } else {
                String::new()
            }
        );
        let cfg = VunitConfig {
            framing,
            protocol_version: self.protocol_version,
            corrupt: self.corrupt,
            seed: self.seed,
            duration_s: (self.duration > 0.0).then_some(self.duration),
        };
        Ok((Vunit::new(unit, cfg, t0_ns), what))
    }
}
