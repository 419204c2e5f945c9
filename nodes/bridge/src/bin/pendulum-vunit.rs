//! `pendulum-vunit`: a virtual LW-RCP02 that speaks protocol version 1 on a pseudo-terminal
//! (like the unit's USB CDC port) or on UDP, backed by the plant model with the BLDC drive
//! chain (see `pendulum_bridge::unit` and `pendulum_bridge::plant`). Not a ROS node.

use std::net::{SocketAddr, UdpSocket};
use std::os::fd::AsRawFd;
use std::time::{Duration, Instant};

use anyhow::{bail, Context as _};
use pendulum_bridge::plant::DriveChain;
use pendulum_bridge::protocol::{self, decode_datagram, Frame, StreamDecoder};
use pendulum_bridge::transport::{self, Corrupter, Pty};
use pendulum_bridge::unit::{Received, UnitConfig, VirtualUnit};
use pendulum_model::Rig;
use pendulum_msgs::io::ChannelMap;
use pendulum_ros::args::Args;
use pendulum_ros::shutdown::Shutdown;

const USAGE: &str = "\
usage: pendulum-vunit --rig FILE [options]
  --rig FILE              rig file (YAML): links, encoders, rail
  --pty-link PATH         speak on a new pty (the default) and symlink PATH to it (a stable name,
                          as udev's /dev/serial/by-id links are); the pty path is printed
  --udp ADDR:PORT         speak UDP on this local address instead (e.g. 127.0.0.1:47100)
  --rate HZ               sample rate, 1..=2000 (default 1000; a HELLO may ask for another)
  --watchdog TICKS        watchdog until a command sets one (default 3)
  --theta DEG,DEG,..      initial joint angles [deg] (paper coordinates; default 0,..: upright)
  --cart M                initial cart position [m] (default 0)
  --hold-until-armed      hold the plant at its initial state until the first armed command
  --duration S            exit S seconds of unit time after the plant is released (default 0: run)
  --drive FILE            drive-chain parameters (YAML, pendulum_bridge::plant::DriveChain)
  --channels FILE         channel map (YAML); default: cart on encoder 0, links on 1..
  --bldc N                BLDC output driving the cart (default 0)
  --substeps N            RK4 steps per tick (default 2)
  --corrupt P             flip one bit in each byte sent or received with probability P (faults)
  --seed N                seed of the corruption (default 1)
  --protocol-version V    put V in the version byte of every frame sent (testing receivers)
  --rt-priority N         run under SCHED_FIFO at priority N (1..99; needs root; default 0: off)
  --latency-out FILE      write every unit-measured sample->command time [us] at exit";

fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("pendulum-vunit: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

enum Link {
    Pty(Pty),
    Udp {
        sock: UdpSocket,
        host: Option<SocketAddr>,
    },
}

impl Link {
    fn fd(&self) -> i32 {
        match self {
            Link::Pty(p) => p.master.as_raw_fd(),
            Link::Udp { sock, .. } => sock.as_raw_fd(),
        }
    }
}

fn run() -> anyhow::Result<()> {
    let mut args = Args::from_env(&["hold-until-armed"], USAGE)?;
    let rig_path: String = args.required("rig")?;
    let pty_link = args.opt("pty-link");
    let udp = args.opt("udp");
    let rate: f64 = args.get("rate", 1000.0)?;
    let watchdog: u16 = args.get("watchdog", 3)?;
    let theta = args.opt("theta");
    let cart: f64 = args.get("cart", 0.0)?;
    let hold = args.flag("hold-until-armed");
    let duration: f64 = args.get("duration", 0.0)?;
    let drive_path = args.opt("drive");
    let channels_path = args.opt("channels");
    let bldc: usize = args.get("bldc", 0)?;
    let substeps: u32 = args.get("substeps", 2)?;
    let corrupt: f64 = args.get("corrupt", 0.0)?;
    let seed: u64 = args.get("seed", 1)?;
    let version: u8 = args.get("protocol-version", protocol::VERSION)?;
    let latency_out = args.opt("latency-out");
    let rt_priority: i32 = args.get("rt-priority", 0)?;
    args.finish()?;
    if rt_priority > 0 {
        // Before any thread is created, so that all of them inherit it.
        match transport::realtime(rt_priority) {
            Ok(()) => eprintln!("pendulum-vunit: SCHED_FIFO priority {rt_priority}"),
            Err(e) => eprintln!(
                "pendulum-vunit: real-time priority {rt_priority} refused ({e}); running without"
            ),
        }
    }
    if !(1.0..=2000.0).contains(&rate) {
        bail!("--rate {rate}: the unit samples at 1..=2000 Hz");
    }
    if !(0.0..=1.0).contains(&corrupt) {
        bail!("--corrupt {corrupt}: a probability 0..1");
    }

    let rig = Rig::load(&rig_path)?;
    let n = rig.links.len();
    let channels = match &channels_path {
        None => ChannelMap::for_links(n),
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("cannot read {p}"))?;
            ChannelMap::from_yaml(&text, n).with_context(|| p.clone())?
        }
    };
    let drive: DriveChain = match &drive_path {
        None => DriveChain::default(),
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("cannot read {p}"))?;
            serde_yaml_ng::from_str(&text).with_context(|| p.clone())?
        }
    };
    let mut x0 = vec![0.0; 2 * n + 3];
    x0[0] = cart;
    if let Some(t) = theta {
        let a: Vec<f64> = t
            .split(',')
            .map(|p| p.trim().parse::<f64>().map(f64::to_radians))
            .collect::<Result<_, _>>()
            .with_context(|| format!("--theta {t:?}"))?;
        if a.len() != n {
            bail!("--theta: {} angles for a rig of {n} links", a.len());
        }
        x0[1..=n].copy_from_slice(&a);
    }
    let cfg = UnitConfig {
        period_us: (1e6 / rate).round() as u32,
        watchdog_ticks: watchdog,
        substeps,
        channels,
        bldc_channel: bldc,
        hold_until_armed: hold,
    };
    let mut unit = VirtualUnit::new(&rig, drive, cfg, &x0)?;

    let mut link = match &udp {
        Some(a) => {
            let sock = UdpSocket::bind(a).with_context(|| format!("bind UDP {a}"))?;
            sock.set_nonblocking(true)?;
            eprintln!("pendulum-vunit: udp {}", sock.local_addr()?);
            Link::Udp { sock, host: None }
        }
        None => {
            let p = Pty::open().context("openpty")?;
            if let Some(l) = &pty_link {
                let _ = std::fs::remove_file(l);
                std::os::unix::fs::symlink(&p.path, l)
                    .with_context(|| format!("symlink {l} -> {}", p.path))?;
            }
            eprintln!(
                "pendulum-vunit: pty {}{}",
                p.path,
                pty_link
                    .as_ref()
                    .map(|l| format!(" (linked as {l})"))
                    .unwrap_or_default()
            );
            Link::Pty(p)
        }
    };
    eprintln!(
        "pendulum-vunit: {} ({n} links), {} us period, watchdog {watchdog} ticks{}{}",
        rig.name,
        unit.period_us(),
        if hold { ", held until armed" } else { "" },
        if corrupt > 0.0 {
            format!(", corrupting {:.3} % of bytes", corrupt * 100.0)
        } else {
            String::new()
        }
    );

    let shutdown = Shutdown::install()?;
    transport::tight_timer_slack();
    let mut corrupter = Corrupter::new(corrupt, seed);
    let mut decoder = StreamDecoder::new();
    let mut received: Vec<Received> = Vec::new();
    let mut buf = vec![0u8; 4096];
    let mut out = Vec::with_capacity(protocol::MAX_BLOCK_LEN);
    let mut session = false;
    let mut dropped = 0u64;
    let mut overruns = 0u64;
    let origin = Instant::now();
    let mut next_tick = origin;
    let mut released_at_us: Option<u64> = None;
    // Arrivals on the unit clock: the unit time of the last tick plus the real time since it
    // (the clock re-anchors after a long stall, so k·Ts and the wall clock may drift apart).
    let mut last_tick = (0u64, origin);
    // Frames the corrupter touched, per direction (UDP: one frame per datagram).
    let (mut bad_out, mut bad_in) = (0u64, 0u64);
    // Largest |y| [m] and |θ_i| [deg] from 5 s after the release on (the balance check).
    let mut max_after_5s: Option<(f64, Vec<f64>)> = None;
    let mut worst_late = Duration::ZERO;
    let mut idle_logged = 0u32;
    // Lateness of the ticks [us]: < 100, 100..250, 250..500, 500..1000, 1000..3000, >= 3000.
    let mut late_hist = [0u64; 6];

    let send =
        |link: &mut Link, f: &Frame, c: &mut Corrupter, out: &mut Vec<u8>, bad: &mut u64| -> bool {
            out.clear();
            match link {
                Link::Pty(p) => {
                    let mut raw = Vec::new();
                    protocol::encode_versioned_into(version, f, &mut raw);
                    pendulum_bridge::cobs::encode_into(&raw, out);
                    out.push(0);
                    *bad += c.apply(out) as u64;
                    transport::write_all_fd(p.master.as_raw_fd(), out).unwrap_or(false)
                }
                Link::Udp { sock, host } => {
                    protocol::encode_versioned_into(version, f, out);
                    *bad += c.apply(out) as u64;
                    match host {
                        Some(h) => sock.send_to(out, *h).is_ok(),
                        None => false,
                    }
                }
            }
        };

    while !shutdown.requested() {
        // Receive until the tick.
        loop {
            let now = Instant::now();
            if now >= next_tick {
                break;
            }
            if !transport::wait_readable(link.fd(), next_tick - now)? {
                continue;
            }
            let at = last_tick.0 + last_tick.1.elapsed().as_micros() as u64;
            let mut frames: Vec<Result<Frame, protocol::DecodeError>> = Vec::new();
            match &mut link {
                Link::Pty(p) => match transport::read_fd(p.master.as_raw_fd(), &mut buf) {
                    Ok(0) => std::thread::sleep(Duration::from_micros(100)),
                    Ok(k) => {
                        corrupter.apply(&mut buf[..k]);
                        decoder.push_with(&buf[..k], |r| frames.push(r));
                    }
                    Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {}
                    Err(e) => return Err(e).context("reading the pty"),
                },
                Link::Udp { sock, host } => loop {
                    match sock.recv_from(&mut buf) {
                        Ok((k, from)) => {
                            bad_in += corrupter.apply(&mut buf[..k]) as u64;
                            let r = decode_datagram(&buf[..k]);
                            if matches!(r, Ok(Frame::Hello(_))) {
                                *host = Some(from);
                            }
                            frames.push(r);
                        }
                        Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                        Err(_) => break,
                    }
                },
            }
            for r in frames {
                match r {
                    Ok(Frame::Hello(h)) => {
                        let info = unit.hello(&h, at);
                        session = true;
                        eprintln!(
                            "pendulum-vunit: session {} opened, period {} us",
                            unit.stats().sessions,
                            info.period_us
                        );
                        send(
                            &mut link,
                            &Frame::Info(info),
                            &mut corrupter,
                            &mut out,
                            &mut bad_out,
                        );
                        received.clear();
                    }
                    other => received.push(Received {
                        frame: other,
                        at_us: at,
                    }),
                }
            }
        }
        // The tick.
        let period = Duration::from_micros(unit.period_us() as u64);
        let tick_at = Instant::now();
        let late = tick_at.saturating_duration_since(next_tick);
        worst_late = worst_late.max(late);
        let lu = late.as_micros();
        late_hist[match lu {
            0..100 => 0,
            100..250 => 1,
            250..500 => 2,
            500..1000 => 3,
            1000..3000 => 4,
            _ => 5,
        }] += 1;
        let overrun = late > period / 2;
        if overrun {
            overruns += 1;
        }
        let was_tripped = unit.tripped();
        let runs_before = unit.stats().idle_runs;
        let sample = unit.tick(&received, overrun);
        let runs = unit.stats().idle_runs;
        if runs[2..] != runs_before[2..] && idle_logged < 20 {
            idle_logged += 1;
            eprintln!(
                "pendulum-vunit: a run of >= 3 ticks without a command ended at sample {} (this tick {} us late)",
                sample.sequence,
                late.as_micros()
            );
        }
        last_tick = (sample.unit_time_us, tick_at);
        if unit.tripped() != was_tripped {
            eprintln!(
                "pendulum-vunit: watchdog {} at sample {} (unit time {:.6} s; last command {} applied at sample {}, {} us late for this tick)",
                if unit.tripped() { "TRIPPED, outputs zero and latched" } else { "cleared" },
                sample.sequence,
                sample.unit_time_us as f64 * 1e-6,
                sample.last_command_sequence,
                unit.last_applied_at(),
                late.as_micros()
            );
        }
        received.clear();
        if session {
            // Protocol 1.1: compact samples and repeated copies, as negotiated.
            let f = unit.sample_frame(&sample);
            let mut delivered = false;
            for _ in 0..unit.options().repeat.max(1) {
                delivered |= send(&mut link, &f, &mut corrupter, &mut out, &mut bad_out);
            }
            if !delivered {
                dropped += 1;
            }
        }
        next_tick += period;
        if Instant::now() > next_tick + 10 * period {
            next_tick = Instant::now() + period;
        }
        if unit.released() && released_at_us.is_none() {
            released_at_us = Some(sample.unit_time_us);
            eprintln!(
                "pendulum-vunit: plant released at sample {}",
                sample.sequence
            );
        }
        if let Some(r) = released_at_us {
            if sample.unit_time_us >= r + 5_000_000 {
                let x = unit.plant().state();
                let m = max_after_5s.get_or_insert((0.0, vec![0.0; n]));
                m.0 = m.0.max(x[0].abs());
                for i in 0..n {
                    let deg = (x[1 + i].to_degrees() + 180.0).rem_euclid(360.0) - 180.0;
                    m.1[i] = m.1[i].max(deg.abs());
                }
            }
            if duration > 0.0 && (sample.unit_time_us - r) as f64 * 1e-6 >= duration - 1e-9 {
                break;
            }
        }
    }

    eprintln!(
        "pendulum-vunit: tick lateness (< 100, 100-250, 250-500, 500-1000, 1000-3000, >= 3000 us): {late_hist:?}"
    );
    eprintln!(
        "pendulum-vunit: runs of ticks without a command (1, 2, .., 7, >=8 ticks): {:?}, longest {}",
        unit.stats().idle_runs,
        unit.stats().longest_idle_run
    );
    let s = unit.stats();
    let mut lat = unit.latencies().to_vec();
    lat.sort_unstable();
    let pct = |p: f64| {
        if lat.is_empty() {
            0
        } else {
            lat[((p * lat.len() as f64).ceil() as usize).clamp(1, lat.len()) - 1]
        }
    };
    eprintln!(
        "pendulum-vunit: {} ticks, {} commands applied, {} late, {} corrupted and {} rejected frames, {} watchdog trips, {} overruns (worst {} us late), {} samples dropped, {} bytes corrupted, {} end-stop steps; sample->command p50 {} us, p99 {} us, max {} us over {}",
        s.ticks,
        s.commands_applied,
        s.late_commands,
        s.corrupted_frames,
        s.rejected_frames,
        s.watchdog_trips,
        overruns,
        worst_late.as_micros(),
        dropped,
        corrupter.corrupted,
        unit.plant().end_stop_steps,
        pct(0.5),
        pct(0.99),
        lat.last().copied().unwrap_or(0),
        lat.len()
    );
    if corrupt > 0.0 {
        eprintln!(
            "pendulum-vunit: corrupted frames: {bad_out} sent{}",
            if udp.is_some() {
                format!(", {bad_in} received")
            } else {
                String::new()
            }
        );
    }
    if let Some((y, th)) = &max_after_5s {
        eprintln!(
            "pendulum-vunit: from 5 s after the release: max |y| {y:.4} m, max |theta| {} deg",
            th.iter()
                .map(|t| format!("{t:.3}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    if let Some(p) = latency_out {
        let text: String = unit.latencies().iter().map(|v| format!("{v}\n")).collect();
        std::fs::write(&p, text).with_context(|| format!("writing {p}"))?;
    }
    if let Some(l) = &pty_link {
        let _ = std::fs::remove_file(l);
    }
    Ok(())
}
