//! `pendulum-bridge`: the LW-RCP02 unit on ROS 2 (see the crate doc for topics, diagnostics
//! and the two modes).

use std::net::UdpSocket;
use std::os::fd::{AsRawFd, OwnedFd};
use std::path::PathBuf;
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};

use anyhow::{bail, Context as _};
use pendulum_bridge::protocol::{self, decode_datagram, CompactSample, Frame, StreamDecoder};
use pendulum_bridge::transport;
use pendulum_bridge::{Bridge, BridgeConfig, DecodeError};
use pendulum_model::Rig;
use pendulum_msgs::{DiagnosticArray, RcpCommand, RcpSample, Time};
use pendulum_ros::args::Args;
use pendulum_ros::shutdown::Shutdown;
use pendulum_ros::topics::{self, RigTopics};
use pendulum_ros::{qos, RosEnv, RosNode};

const USAGE: &str = "\
usage: pendulum-bridge --rig FILE (--serial PATH | --udp ADDR:PORT) [options]
  --rig FILE              rig file (YAML): encoder resolution and rail limits for the cart drive
  --serial PATH           the unit's serial device (USB CDC, e.g. /dev/ttyACM0, or a vunit pty)
  --udp ADDR:PORT         the unit's UDP address
  --bind ADDR:PORT        UDP: local address (default 0.0.0.0:0)
  --config FILE           bridge config (YAML): channel map, scaling, cart drive, watchdog
                          (default: nodes/bridge/config/bldc-drive.yaml's values)
  --ns NAME               topic namespace (default cart_pendulum)
  --rate HZ               ask the unit for this sample rate and insist on it (default: the unit's)
  --wait-subscribers N    wait for N rcp/sample subscribers before the handshake (default 0)
  --wait-timeout S        give up waiting after S seconds (default 20)
  --sample-timeout MS     no sample for this long: the unit is gone, reconnect (default 200)
  --rt-priority N         run the answer path (link, command and main threads) under SCHED_FIFO
                          at priority N (1..99; needs root; default 0: off), the sample
                          publisher at N-2; DDS's own threads stay ordinary
  --latency-out FILE      write the unit-measured sample->command times [us] at exit";

fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("pendulum-bridge: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// Where the bytes go.
#[derive(Clone)]
enum Writer {
    Serial(Arc<OwnedFd>),
    Udp(Arc<UdpSocket>),
}

impl Writer {
    /// A unit command, as many times as the session's link options say (each copy a frame
    /// of its own).
    fn send_command(
        &self,
        bridge: &Bridge,
        c: pendulum_bridge::CommandFrame,
        buf: &mut Vec<u8>,
    ) -> std::io::Result<()> {
        let f = bridge.command_frame(c);
        let mut r = Ok(());
        for _ in 0..bridge.options().repeat.max(1) {
            r = r.and(self.send(&f, buf));
        }
        r
    }

    fn send(&self, f: &Frame, buf: &mut Vec<u8>) -> std::io::Result<()> {
        buf.clear();
        match self {
            Writer::Serial(fd) => {
                protocol::encode_stream_into(f, buf);
                transport::write_all_fd(fd.as_raw_fd(), buf).map(|_| ())
            }
            Writer::Udp(s) => {
                protocol::encode_frame_into(f, buf);
                s.send(buf).map(|_| ())
            }
        }
    }
}

enum Event {
    Connected(Writer, String),
    Bytes(Vec<u8>, Instant),
    Datagram(Vec<u8>, Instant),
    Down(String),
    Command(Box<RcpCommand>, Instant),
}

fn serial_thread(path: PathBuf, tx: mpsc::Sender<Event>, stop: Shutdown) {
    let mut reported = false;
    while !stop.requested() {
        let fd = match transport::open_serial(&path) {
            Ok(fd) => Arc::new(fd),
            Err(e) => {
                if !reported {
                    let _ = tx.send(Event::Down(format!("cannot open {}: {e}", path.display())));
                    reported = true;
                }
                std::thread::sleep(Duration::from_millis(100));
                continue;
            }
        };
        reported = false;
        if tx
            .send(Event::Connected(
                Writer::Serial(fd.clone()),
                path.display().to_string(),
            ))
            .is_err()
        {
            return;
        }
        let mut buf = vec![0u8; 4096];
        let why = loop {
            if stop.requested() {
                return;
            }
            match transport::wait_readable(fd.as_raw_fd(), Duration::from_millis(50)) {
                Ok(false) => continue,
                Ok(true) => {}
                Err(e) => break format!("poll: {e}"),
            }
            match transport::read_fd(fd.as_raw_fd(), &mut buf) {
                Ok(0) => break "the device hung up".to_string(),
                Ok(n) => {
                    if tx
                        .send(Event::Bytes(buf[..n].to_vec(), Instant::now()))
                        .is_err()
                    {
                        return;
                    }
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {}
                Err(e) => break format!("read: {e}"),
            }
        };
        let _ = tx.send(Event::Down(why));
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn udp_thread(sock: Arc<UdpSocket>, tx: mpsc::Sender<Event>, stop: Shutdown) {
    let mut buf = vec![0u8; 2048];
    let mut refused = false;
    while !stop.requested() {
        match sock.recv(&mut buf) {
            Ok(n) => {
                refused = false;
                if tx
                    .send(Event::Datagram(buf[..n].to_vec(), Instant::now()))
                    .is_err()
                {
                    return;
                }
            }
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) => {}
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => {
                if !refused {
                    let _ = tx.send(Event::Down(format!("unit unreachable: {e}")));
                    refused = true;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            Err(e) => {
                let _ = tx.send(Event::Down(format!("recv: {e}")));
                std::thread::sleep(Duration::from_millis(20));
            }
        }
    }
}

/// Gaps between successive unit commands sent, on the host clock: where a unit-side run of
/// ticks without a command starts (the bridge did not send, or the kernel did not deliver).
#[derive(Default)]
struct SendGaps {
    last: Option<Instant>,
    /// Gaps of < 1.5, 1.5..2.5, 2.5..3.5, >= 3.5 periods.
    hist: [u64; 4],
    max_us: u64,
    logged: u32,
}

impl SendGaps {
    fn sent(&mut self, at: Instant, period_us: u32, answers: u32) {
        if let Some(l) = self.last {
            let us = at.saturating_duration_since(l).as_micros() as u64;
            let periods = us as f64 / period_us.max(1) as f64;
            let i = if periods < 1.5 {
                0
            } else if periods < 2.5 {
                1
            } else if periods < 3.5 {
                2
            } else {
                3
            };
            self.hist[i] += 1;
            self.max_us = self.max_us.max(us);
            if i >= 2 && self.logged < 20 {
                self.logged += 1;
                eprintln!(
                    "pendulum-bridge: {us} us without a command sent to the unit (before the answer to sample {answers})"
                );
            }
        }
        self.last = Some(at);
    }
}

/// A histogram of durations: < 250, 250..1000, 1000..3000, >= 3000 µs.
#[derive(Default)]
struct Spread {
    hist: [u64; 4],
    max_us: u64,
}

impl Spread {
    fn add(&mut self, d: Duration) {
        let us = d.as_micros() as u64;
        self.hist[match us {
            0..250 => 0,
            250..1000 => 1,
            1000..3000 => 2,
            _ => 3,
        }] += 1;
        self.max_us = self.max_us.max(us);
    }
}

#[derive(Default)]
struct Timing {
    wake_late: Spread,
    hop: Spread,
    busy: Spread,
    send: Spread,
}

/// The granted link options, for the log.
fn describe(o: &protocol::LinkOptions) -> String {
    let samples = if o.compact_samples {
        format!(
            "compact samples (encoders 0x{:02x}, ADCs 0x{:02x}, {} bytes)",
            o.sample_encoders,
            o.sample_adcs,
            protocol::HEADER_LEN
                + protocol::CRC_LEN
                + CompactSample::new(&Default::default(), o.sample_encoders, o.sample_adcs)
                    .body_len()
        )
    } else {
        "full samples".to_string()
    };
    format!(
        "{samples}, {} commands, each frame sent {}x",
        if o.compact_commands {
            "compact"
        } else {
            "full"
        },
        o.repeat
    )
}

#[derive(PartialEq)]
enum Link {
    /// No device (serial) or no writer yet.
    Closed,
    /// HELLO sent at the instant, waiting for INFO.
    Handshake(Instant),
    /// Session open, last sample at the instant.
    Open(Instant),
}

fn run() -> anyhow::Result<()> {
    let mut args = Args::from_env(&[], USAGE)?;
    let rig_path: String = args.required("rig")?;
    let serial = args.opt("serial");
    let udp = args.opt("udp");
    let bind: String = args.get("bind", "0.0.0.0:0".to_string())?;
    let config_path = args.opt("config");
    let ns: String = args.get("ns", topics::CART_PENDULUM.to_string())?;
    let rate: f64 = args.get("rate", 0.0)?;
    let wait_subscribers: usize = args.get("wait-subscribers", 0)?;
    let wait_timeout: f64 = args.get("wait-timeout", 20.0)?;
    let sample_timeout_ms: u64 = args.get("sample-timeout", 200)?;
    let latency_out = args.opt("latency-out");
    let rt_priority: i32 = args.get("rt-priority", 0)?;
    args.finish()?;
    if serial.is_some() == udp.is_some() {
        bail!("give exactly one of --serial PATH and --udp ADDR:PORT\n{USAGE}");
    }
    let requested_period_us = if rate > 0.0 {
        if rate > 2000.0 {
            bail!("--rate {rate}: the unit samples at most at 2000 Hz");
        }
        (1e6 / rate).round() as u32
    } else {
        0
    };

    let rig = Rig::load(&rig_path)?;
    let n = rig.links.len();
    let cfg = match &config_path {
        None => BridgeConfig::for_links(n),
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("cannot read {p}"))?;
            BridgeConfig::from_yaml(&text, n).with_context(|| p.clone())?
        }
    };
    let topics = RigTopics::new(&ns);
    let drive_mode = cfg.drive.is_some();
    let mut bridge = Bridge::new(
        cfg,
        rig.sensors.cart_counts_per_metre,
        rig.limits.velocity,
        topics.namespace(),
    )?;

    let shutdown = Shutdown::install()?;
    let env = RosEnv::from_env()?;
    let mut node = RosNode::new(&topics.node("bridge"), &env)?;
    let stream = qos::stream();
    let sample_pub = node.publisher::<RcpSample>(&topics.sample(), &stream)?;
    let diag_pub =
        node.publisher::<DiagnosticArray>(topics::DIAGNOSTICS, &qos::default_profile())?;
    let command_sub = node.subscription::<RcpCommand>(&topics.command(), &stream)?;
    let hardware_id = format!(
        "lw-rcp02:{}",
        serial.clone().or(udp.clone()).unwrap_or_default()
    );
    eprintln!(
        "pendulum-bridge: {} on {hardware_id}, {}, domain {}{}",
        rig.name,
        if drive_mode {
            "cart drive (acceleration -> velocity loop -> BLDC duty)"
        } else {
            "pass-through"
        },
        env.domain_id,
        if env.localhost_only {
            ", localhost only"
        } else {
            ""
        }
    );
    if wait_subscribers > 0 {
        let got = node.wait_for_subscribers(
            &sample_pub,
            wait_subscribers,
            Duration::from_secs_f64(wait_timeout),
            || shutdown.requested(),
        );
        eprintln!("pendulum-bridge: {got} sample subscriber(s)");
    }

    transport::tight_timer_slack();
    // Real-time only for the threads of the answer path, created from here on (they inherit
    // it); the DDS threads already exist and stay ordinary, so that they cannot hold a CPU
    // against the answer path.
    if rt_priority > 0 {
        match transport::realtime(rt_priority) {
            Ok(()) => {
                eprintln!("pendulum-bridge: answer path at SCHED_FIFO priority {rt_priority}")
            }
            Err(e) => eprintln!(
                "pendulum-bridge: real-time priority {rt_priority} refused ({e}); running without"
            ),
        }
    }
    let (tx, rx) = mpsc::channel::<Event>();
    // The link.
    if let Some(p) = &serial {
        let (tx, stop, path) = (tx.clone(), shutdown.clone(), PathBuf::from(p));
        std::thread::Builder::new()
            .name("serial".into())
            .spawn(move || {
                transport::tight_timer_slack();
                serial_thread(path, tx, stop)
            })?;
    } else if let Some(a) = &udp {
        let sock = UdpSocket::bind(&bind).with_context(|| format!("bind {bind}"))?;
        sock.connect(a)
            .with_context(|| format!("UDP connect {a}"))?;
        sock.set_read_timeout(Some(Duration::from_millis(50)))?;
        let sock = Arc::new(sock);
        tx.send(Event::Connected(Writer::Udp(sock.clone()), a.clone()))?;
        let (tx, stop) = (tx.clone(), shutdown.clone());
        std::thread::Builder::new()
            .name("udp".into())
            .spawn(move || {
                transport::tight_timer_slack();
                udp_thread(sock, tx, stop)
            })?;
    }
    // Controller commands.
    {
        let tx = tx.clone();
        pendulum_ros::spawn_receiver(
            "commands",
            "pendulum-bridge",
            command_sub,
            shutdown.clone(),
            transport::tight_timer_slack,
            move |c, at| tx.send(Event::Command(Box::new(c), at)).is_ok(),
        )?;
    }
    drop(tx);
    // Samples and diagnostics are published on their own thread: a reliable writer whose
    // window is full may block `publish` for up to 5 ms, and the answer path (the cart drive,
    // the held set-points) must never wait for DDS.
    enum Out {
        Sample(Box<RcpSample>),
        Diag(Box<DiagnosticArray>),
    }
    let (pub_tx, pub_rx) = mpsc::channel::<Out>();
    let publisher = std::thread::Builder::new().name("publish".into()).spawn(
        move || -> anyhow::Result<()> {
            // Below the answer path (it must not delay a command), above ordinary load (the
            // controller's loop starts with this publish).
            if rt_priority > 2 {
                let _ = transport::realtime(rt_priority - 2);
            }
            for o in pub_rx {
                match o {
                    Out::Sample(m) => {
                        let seq = m.sequence;
                        sample_pub
                            .publish(*m)
                            .map_err(|e| anyhow::anyhow!("publish sample {seq}: {e}"))?;
                    }
                    Out::Diag(d) => {
                        let _ = diag_pub.publish(*d);
                    }
                }
            }
            Ok(())
        },
    )?;

    let origin = Instant::now();
    let host_us = |t: Instant| t.saturating_duration_since(origin).as_micros() as u64;
    let mut writer: Option<Writer> = None;
    let mut state = Link::Closed;
    let mut decoder = StreamDecoder::new();
    let mut out = Vec::with_capacity(protocol::MAX_BLOCK_LEN);
    let mut frames: Vec<Result<Frame, DecodeError>> = Vec::new();
    let mut last_diag = Instant::now();
    let mut version_errors = 0u64;
    let mut write_errors = 0u64;
    let mut gaps = SendGaps::default();
    let mut timing = Timing::default();
    let sample_timeout = Duration::from_millis(sample_timeout_ms);
    let hello = Frame::Hello(bridge.hello(requested_period_us));

    while !shutdown.requested() {
        // Wake for the answer deadline, else at least every 10 ms.
        let now = Instant::now();
        let mut wait = Duration::from_millis(10);
        if let Some(d) = bridge.deadline_us() {
            wait = wait.min(Duration::from_micros(d.saturating_sub(host_us(now))));
        }
        let ev = match rx.recv_timeout(wait) {
            Ok(e) => Some(e),
            Err(mpsc::RecvTimeoutError::Timeout) => None,
            Err(mpsc::RecvTimeoutError::Disconnected) => bail!("link and command threads ended"),
        };
        frames.clear();
        let mut at = Instant::now();
        // Scheduling of the answer path: how late a deadline wake-up is, how long an event
        // waits between the link or command thread and this one.
        match &ev {
            None => timing
                .wake_late
                .add(at.saturating_duration_since(now + wait)),
            Some(Event::Datagram(_, t)) | Some(Event::Bytes(_, t)) | Some(Event::Command(_, t)) => {
                timing.hop.add(at.saturating_duration_since(*t))
            }
            _ => {}
        }
        match ev {
            None => {}
            Some(Event::Connected(w, name)) => {
                eprintln!("pendulum-bridge: {name} open; handshake");
                decoder.reset();
                if let Err(e) = w.send(&hello, &mut out) {
                    eprintln!("pendulum-bridge: sending HELLO: {e}");
                }
                writer = Some(w);
                state = Link::Handshake(Instant::now());
            }
            Some(Event::Down(why)) => {
                if state != Link::Closed || bridge.session_open() {
                    eprintln!("pendulum-bridge: unit lost: {why}; reconnecting");
                } else {
                    eprintln!("pendulum-bridge: {why}; retrying");
                }
                bridge.on_link_down(&why);
                if serial.is_some() {
                    writer = None;
                    state = Link::Closed;
                } else {
                    state = Link::Handshake(Instant::now());
                }
            }
            Some(Event::Bytes(b, t)) => {
                at = t;
                decoder.push_with(&b, |r| frames.push(r));
            }
            Some(Event::Datagram(b, t)) => {
                at = t;
                frames.push(decode_datagram(&b));
            }
            Some(Event::Command(c, t)) => match bridge.on_command(&c, host_us(t)) {
                Ok(Some(f)) => {
                    if let Some(w) = &writer {
                        let t0 = Instant::now();
                        if w.send_command(&bridge, f, &mut out).is_err() {
                            write_errors += 1;
                        }
                        timing.send.add(t0.elapsed());
                        gaps.sent(Instant::now(), bridge.period_us(), f.answers_sample);
                    }
                }
                Ok(None) => {}
                Err(e) => {
                    if bridge.stats().rejected_controller_commands <= 10 {
                        eprintln!("pendulum-bridge: {e}");
                    }
                }
            },
        }
        for r in frames.drain(..) {
            match r {
                Ok(Frame::Info(info)) => match bridge.on_info(&info, requested_period_us) {
                    Ok(()) => {
                        eprintln!(
                            "pendulum-bridge: connected: unit period {} us, {} encoders, {} ADCs, watchdog {} ticks, link {} (session {})",
                            info.period_us,
                            info.channels.encoders,
                            info.channels.adcs,
                            info.watchdog_ticks,
                            describe(&info.options),
                            bridge.stats().sessions
                        );
                        state = Link::Open(Instant::now());
                    }
                    Err(e) => eprintln!("pendulum-bridge: handshake refused: {e}"),
                },
                Ok(Frame::Sample(s))
                | Ok(Frame::CompactSample(CompactSample { sample: s, .. })) => {
                    if !bridge.session_open() {
                        // Samples of a session this bridge did not open (e.g. after a restart
                        // of the bridge): ask for a new one.
                        continue;
                    }
                    state = Link::Open(Instant::now());
                    let Some(o) =
                        bridge.on_sample_copy(&s, host_us(at), Time::now_wall().as_nanos())
                    else {
                        continue; // a repeated copy
                    };
                    if pub_tx.send(Out::Sample(Box::new(o.msg))).is_err() {
                        break;
                    }
                }
                Ok(other) => {
                    bridge.on_decode_error(&DecodeError::UnknownType(other.frame_type() as u8));
                }
                Err(e) => {
                    if let DecodeError::UnsupportedVersion { .. } = e {
                        version_errors += 1;
                        if version_errors == 1 || version_errors.is_multiple_of(1000) {
                            eprintln!("pendulum-bridge: ERROR: {e} ({version_errors} such frames)");
                        }
                    }
                    bridge.on_decode_error(&e);
                }
            }
        }
        // The held set-point, when the controller's answer is late.
        let now = Instant::now();
        if let Some(f) = bridge.on_deadline(host_us(now)) {
            if let Some(w) = &writer {
                let t0 = Instant::now();
                if w.send_command(&bridge, f, &mut out).is_err() {
                    write_errors += 1;
                }
                timing.send.add(t0.elapsed());
                gaps.sent(Instant::now(), bridge.period_us(), f.answers_sample);
            }
        }
        // Handshake retries and the silent-unit timeout.
        match state {
            Link::Handshake(t) if now - t > Duration::from_millis(200) => {
                if let Some(w) = &writer {
                    let _ = w.send(&hello, &mut out);
                }
                state = Link::Handshake(now);
            }
            Link::Open(t) if now - t > sample_timeout => {
                eprintln!(
                    "pendulum-bridge: unit lost: no sample for {} ms; reconnecting",
                    sample_timeout.as_millis()
                );
                bridge.on_link_down("no samples");
                state = Link::Handshake(now);
                if let Some(w) = &writer {
                    let _ = w.send(&hello, &mut out);
                }
            }
            _ => {}
        }
        if now - last_diag >= Duration::from_secs(1) {
            last_diag = now;
            let d = bridge.diagnostics(Time::now_wall(), &hardware_id);
            let _ = pub_tx.send(Out::Diag(Box::new(d)));
        }
        timing.busy.add(at.elapsed());
    }

    let _ = pub_tx.send(Out::Diag(Box::new(
        bridge.diagnostics(Time::now_wall(), &hardware_id),
    )));
    drop(pub_tx);
    match publisher.join() {
        Ok(Ok(())) => {}
        Ok(Err(e)) => eprintln!("pendulum-bridge: {e:#}"),
        Err(_) => eprintln!("pendulum-bridge: the publisher thread panicked"),
    }
    eprintln!(
        "pendulum-bridge: answer path (< 250, 250-1000, 1000-3000, >= 3000 us): deadline wake-up late {:?} (max {} us), link/command thread -> main thread {:?} (max {} us), main loop busy {:?} (max {} us), of which sending a command {:?} (max {} us)",
        timing.wake_late.hist,
        timing.wake_late.max_us,
        timing.hop.hist,
        timing.hop.max_us,
        timing.busy.hist,
        timing.busy.max_us,
        timing.send.hist,
        timing.send.max_us
    );
    eprintln!(
        "pendulum-bridge: gaps between commands sent (< 1.5, 1.5-2.5, 2.5-3.5, >= 3.5 periods): {:?}, longest {} us",
        gaps.hist, gaps.max_us
    );
    let s = bridge.stats();
    let fmt = |l: &pendulum_bridge::Latencies| {
        l.percentiles().map_or("n/a".to_string(), |p| {
            format!(
                "p50 {} us, p99 {} us, max {} us over {}",
                p.p50, p.p99, p.max, p.count
            )
        })
    };
    eprintln!(
        "pendulum-bridge: {} sessions, {} samples ({} repeated copies dropped), {} sequence gaps, {} CRC errors, {} rejected frames ({} of another protocol version), {} late, {} bad commands, {} watchdog trips, {} overruns, {} commands sent ({} held set-points, {} stale ticks, {} samples overtaken, {} lost samples answered), {} write errors; unit-measured sample->command {}; controller loop {}",
        s.sessions,
        s.samples,
        s.repeated_samples,
        s.sequence_gaps,
        s.corrupted_frames,
        s.rejected_frames,
        version_errors,
        s.late_commands,
        s.bad_commands,
        s.watchdog_trips,
        s.overruns,
        s.commands_sent,
        s.held_setpoints,
        s.stale_ticks,
        s.overtaken_samples,
        s.lost_sample_answers,
        write_errors,
        fmt(bridge.unit_latency()),
        fmt(bridge.controller_latency())
    );
    if let Some(p) = latency_out {
        let text: String = bridge
            .unit_latency()
            .values()
            .iter()
            .map(|v| format!("{v}\n"))
            .collect();
        std::fs::write(&p, text).with_context(|| format!("writing {p}"))?;
    }
    std::thread::sleep(Duration::from_millis(300));
    Ok(())
}
