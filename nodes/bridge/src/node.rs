//! The bridge as a [`Node`]: every decision of `pendulum-bridge` on the node's clock.
//!
//! - **Link state machine.** The node asks its executor's binary to open the link
//!   ([`BridgeNode::take_open_request`]); the binary reports the outcome
//!   ([`BridgeNode::link_up`], [`BridgeNode::link_open_failed`]), the bytes or datagrams it
//!   reads ([`BridgeNode::on_bytes`], [`BridgeNode::on_datagram`]) and a loss of the link
//!   ([`BridgeNode::link_down`]), each with the handler's [`Context`]. Once up, the node sends
//!   HELLO and resends it every `handshake_retry_s` until INFO comes; with a session open, no
//!   sample for `sample_timeout_s` means the unit went away: a new handshake. A byte-stream
//!   link that was lost (the USB device unplugged, the virtual unit's pty gone) is reopened
//!   every `reopen_retry_s`; a datagram link stays and goes back to the handshake.
//! - **Answer path** ([`Bridge`]): samples become `RcpSample`s, controller `RcpCommand`s
//!   become unit commands, the cart drive answers every sample, with the held set-point at the
//!   answer deadline (a timer) when the controller's answer is late.
//! - **Frames out** are queued in the node ([`BridgeNode::outgoing`]), each command as many
//!   times as the session's link options say; the binary writes them after every handler.
//! - **Statistics** in bounded histograms: the unit-measured and host-measured loop times,
//!   how late the answer-deadline timer ran, gaps between commands; in `/diagnostics` and,
//!   every `stats_every_s`, as a log line over that window.

use pendulum_msgs::{RcpCommand, RcpSample, Time};
use pendulum_runtime::stats::Histogram;
use pendulum_runtime::topics::RigTopics;
use pendulum_runtime::{Context, Message, Node, ParamDecl, ParamValue, Ports, Qos, Report};

use crate::bridge::{describe, percentiles, Bridge};
use crate::protocol::{
    decode_datagram, CommandFrame, CompactSample, DecodeError, Frame, LinkOptions, StreamDecoder,
    CRC_LEN, HEADER_LEN,
};

/// Input: the controller's commands.
pub const IN_COMMAND: usize = 0;
/// Output: the samples.
pub const OUT_SAMPLE: usize = 0;

/// Timer: the answer deadline of the pending sample (or of a sample that did not come).
const T_DEADLINE: usize = 0;
/// Timer: handshake retry, sample timeout or reopening the link, by link state.
const T_LINK: usize = 1;
/// Timer: the periodic statistics line.
const T_STATS: usize = 2;

/// Controller commands that cannot go on the wire are logged this many times.
const BAD_COMMAND_LOGS: u64 = 10;
/// Gaps of 2.5 periods or more between commands are logged this many times.
const GAP_LOGS: u32 = 20;
/// Frames of another protocol version are logged at the first and then every this many.
const VERSION_LOG_EVERY: u64 = 1000;

/// What carries the frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkKind {
    /// A byte stream (the unit's USB CDC serial port, a pty): it can vanish and is reopened.
    Stream,
    /// Datagrams (UDP): the socket stays; the unit may be unreachable for a while.
    Datagram,
}

/// Settings of the bridge node besides the [`BridgeConfig`](crate::BridgeConfig).
#[derive(Debug, Clone, PartialEq)]
pub struct BridgeNodeConfig {
    /// Topic namespace.
    pub ns: String,
    /// The link's kind.
    pub link: LinkKind,
    /// The link's name for logs and diagnostics (device path or UDP address).
    pub link_name: String,
    /// Sample period to ask the unit for and insist on \[µs\]; 0: the unit's.
    pub requested_period_us: u32,
    /// No sample for this long \[s\] with a session open: the unit is gone, handshake again.
    pub sample_timeout_s: f64,
    /// HELLO is resent this often \[s\] until INFO comes.
    pub handshake_retry_s: f64,
    /// A lost byte-stream link is reopened this often \[s\].
    pub reopen_retry_s: f64,
    /// Log the loop statistics of the last window this often \[s\]; `None`: never.
    pub stats_every_s: Option<f64>,
}

impl BridgeNodeConfig {
    /// The protocol's timing (200 ms handshake retry and sample timeout, 100 ms reopen) for a
    /// link `link_name` of kind `link` under namespace `ns`.
    pub fn new(ns: &str, link: LinkKind, link_name: &str) -> Self {
        BridgeNodeConfig {
            ns: ns.to_string(),
            link,
            link_name: link_name.to_string(),
            requested_period_us: 0,
            sample_timeout_s: 0.2,
            handshake_retry_s: 0.2,
            reopen_retry_s: 0.1,
            stats_every_s: None,
        }
    }
}

/// Where the link is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkState {
    /// Not open (a byte stream before it opened or after it was lost).
    Closed,
    /// HELLO sent, waiting for INFO.
    Handshake,
    /// A session is open.
    Open,
}

/// Counters of the link, beside [`BridgeStats`](crate::BridgeStats).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct LinkStats {
    /// Frames of another protocol version received.
    pub version_errors: u64,
    /// Frames the link did not take (write errors, full buffers).
    pub write_errors: u64,
    /// Times the link was lost or could not be opened.
    pub link_failures: u64,
    /// Gaps between successive commands of < 1.5, 1.5..2.5, 2.5..3.5 and >= 3.5 periods.
    pub command_gaps: [u64; 4],
    /// Longest gap between successive commands \[µs\].
    pub command_gap_max_us: u64,
}

/// The window of the periodic statistics line.
#[derive(Debug, Clone)]
struct Window {
    since: Time,
    deadline_late: Histogram,
    late_commands: u64,
    held_setpoints: u64,
    lost_sample_answers: u64,
    stale_ticks: u64,
}

/// The bridge node (see the module doc and the crate doc for its topics and diagnostics).
pub struct BridgeNode {
    name: String,
    topics: RigTopics,
    cfg: BridgeNodeConfig,
    bridge: Bridge,
    hello: Frame,
    decoder: StreamDecoder,
    decoded: Vec<Result<Frame, DecodeError>>,
    state: LinkState,
    open_requested: bool,
    /// A loss of the link was logged and the link has not come back since.
    down_logged: bool,
    /// An open failure was logged since the link was last up.
    open_failure_logged: bool,
    outgoing: Vec<Frame>,
    /// When [`T_DEADLINE`] is armed for.
    deadline_at: Option<Time>,
    /// How late the answer deadline was acted on \[µs\].
    deadline_late: Histogram,
    last_command_at: Option<Time>,
    gaps_logged: u32,
    link: LinkStats,
    window: Window,
}

/// Node time in µs, the host clock of [`Bridge`].
fn host_us(t: Time) -> u64 {
    (t.as_nanos().max(0) / 1000) as u64
}

fn after(t: Time, s: f64) -> Time {
    Time::from_nanos(t.as_nanos() + (s * 1e9).round() as i64)
}

impl BridgeNode {
    /// A bridge node with the protocol logic `bridge` and the link settings `cfg`.
    pub fn new(bridge: Bridge, cfg: BridgeNodeConfig) -> Self {
        let topics = RigTopics::new(&cfg.ns);
        BridgeNode {
            name: topics.node("bridge"),
            topics,
            hello: Frame::Hello(bridge.hello(cfg.requested_period_us)),
            bridge,
            cfg,
            decoder: StreamDecoder::new(),
            decoded: Vec::new(),
            state: LinkState::Closed,
            open_requested: false,
            down_logged: false,
            open_failure_logged: false,
            outgoing: Vec::new(),
            deadline_at: None,
            deadline_late: Histogram::new(),
            last_command_at: None,
            gaps_logged: 0,
            link: LinkStats::default(),
            window: Window {
                since: Time::default(),
                deadline_late: Histogram::new(),
                late_commands: 0,
                held_setpoints: 0,
                lost_sample_answers: 0,
                stale_ticks: 0,
            },
        }
    }

    /// The protocol logic and its counters.
    pub fn bridge(&self) -> &Bridge {
        &self.bridge
    }

    /// The link's kind.
    pub fn link_kind(&self) -> LinkKind {
        self.cfg.link
    }

    /// The link's state.
    pub fn link_state(&self) -> LinkState {
        self.state
    }

    /// The link's counters.
    pub fn link_stats(&self) -> &LinkStats {
        &self.link
    }

    /// How late the answer deadline was acted on \[µs\].
    pub fn deadline_late(&self) -> &Histogram {
        &self.deadline_late
    }

    /// Whether the node waits for the link to be opened (the binary opens it and reports
    /// [`link_up`](Self::link_up) or [`link_open_failed`](Self::link_open_failed)).
    pub fn open_requested(&self) -> bool {
        self.open_requested
    }

    /// Takes the request to open the link.
    pub fn take_open_request(&mut self) -> bool {
        std::mem::take(&mut self.open_requested)
    }

    /// The frames to put on the link, in order (drained).
    pub fn outgoing(&mut self) -> std::vec::Drain<'_, Frame> {
        self.outgoing.drain(..)
    }

    /// The link did not take a frame.
    pub fn on_write_error(&mut self) {
        self.link.write_errors += 1;
    }

    /// The link is open: start the handshake.
    pub fn link_up(&mut self, ctx: &mut Context<'_>) {
        log::info!("{} open; handshake", self.cfg.link_name);
        self.decoder.reset();
        self.down_logged = false;
        self.open_failure_logged = false;
        self.begin_handshake(ctx);
    }

    /// The link could not be opened: try again in `reopen_retry_s` (logged once per loss).
    pub fn link_open_failed(&mut self, why: &str, ctx: &mut Context<'_>) {
        self.link.link_failures += 1;
        if !self.open_failure_logged {
            self.open_failure_logged = true;
            log::warn!(
                "cannot open {}: {why}; retrying every {} ms",
                self.cfg.link_name,
                (self.cfg.reopen_retry_s * 1e3).round()
            );
        }
        self.bridge.on_link_down(why);
        self.state = LinkState::Closed;
        ctx.set_timer(T_LINK, after(ctx.now(), self.cfg.reopen_retry_s));
        self.arm_deadline(ctx);
    }

    /// The link was lost (`why`): drop the session; reopen a byte stream in
    /// `reopen_retry_s`, handshake again on a datagram link. Logged once until the link is
    /// back.
    pub fn link_down(&mut self, why: &str, ctx: &mut Context<'_>) {
        self.link.link_failures += 1;
        if !self.down_logged {
            self.down_logged = true;
            if self.state != LinkState::Closed || self.bridge.session_open() {
                log::warn!("unit lost: {why}; reconnecting");
            } else {
                log::warn!("{why}; retrying");
            }
        }
        self.bridge.on_link_down(why);
        match self.cfg.link {
            LinkKind::Stream => {
                self.state = LinkState::Closed;
                self.outgoing.clear();
                ctx.set_timer(T_LINK, after(ctx.now(), self.cfg.reopen_retry_s));
            }
            LinkKind::Datagram => {
                self.state = LinkState::Handshake;
                ctx.set_timer(T_LINK, after(ctx.now(), self.cfg.handshake_retry_s));
            }
        }
        self.arm_deadline(ctx);
    }

    /// Bytes read from a byte-stream link.
    pub fn on_bytes(&mut self, bytes: &[u8], ctx: &mut Context<'_>) {
        self.down_logged = false;
        self.fire_due_deadline(ctx);
        let mut decoded = std::mem::take(&mut self.decoded);
        self.decoder.push_with(bytes, |r| decoded.push(r));
        for r in decoded.drain(..) {
            self.on_frame(r, ctx);
        }
        self.decoded = decoded;
        self.arm_deadline(ctx);
    }

    /// One datagram from a datagram link.
    pub fn on_datagram(&mut self, bytes: &[u8], ctx: &mut Context<'_>) {
        self.down_logged = false;
        self.fire_due_deadline(ctx);
        self.on_frame(decode_datagram(bytes), ctx);
        self.arm_deadline(ctx);
    }

    fn begin_handshake(&mut self, ctx: &mut Context<'_>) {
        self.state = LinkState::Handshake;
        self.outgoing.push(self.hello);
        ctx.set_timer(T_LINK, after(ctx.now(), self.cfg.handshake_retry_s));
    }

    fn on_frame(&mut self, r: Result<Frame, DecodeError>, ctx: &mut Context<'_>) {
        let now = ctx.now();
        match r {
            Ok(Frame::Info(info)) => match self.bridge.on_info(&info, self.cfg.requested_period_us)
            {
                Ok(()) => {
                    log::info!(
                        "connected: unit period {} us, {} encoders, {} ADCs, watchdog {} ticks, link {} (session {})",
                        info.period_us,
                        info.channels.encoders,
                        info.channels.adcs,
                        info.watchdog_ticks,
                        describe_options(&info.options),
                        self.bridge.stats().sessions
                    );
                    self.state = LinkState::Open;
                    self.last_command_at = None;
                    ctx.set_timer(T_LINK, after(now, self.cfg.sample_timeout_s));
                }
                Err(e) => log::warn!("handshake refused: {e}"),
            },
            Ok(Frame::Sample(s)) | Ok(Frame::CompactSample(CompactSample { sample: s, .. })) => {
                if !self.bridge.session_open() {
                    // A session this bridge did not open (e.g. before a restart of the
                    // bridge): the handshake asks for a new one.
                    return;
                }
                self.state = LinkState::Open;
                ctx.set_timer(T_LINK, after(now, self.cfg.sample_timeout_s));
                if let Some(o) = self.bridge.on_sample_copy(&s, host_us(now), now.as_nanos()) {
                    ctx.publish(OUT_SAMPLE, o.msg);
                }
            }
            Ok(other) => {
                self.bridge
                    .on_decode_error(&DecodeError::UnknownType(other.frame_type() as u8));
            }
            Err(e) => {
                if let DecodeError::UnsupportedVersion { .. } = e {
                    self.link.version_errors += 1;
                    let n = self.link.version_errors;
                    if n == 1 || n.is_multiple_of(VERSION_LOG_EVERY) {
                        log::error!("{e} ({n} such frames)");
                    }
                }
                self.bridge.on_decode_error(&e);
            }
        }
    }

    fn on_command(&mut self, c: &RcpCommand, ctx: &mut Context<'_>) {
        self.fire_due_deadline(ctx);
        match self.bridge.on_command(c, host_us(ctx.now())) {
            Ok(Some(f)) => self.send_command(f, ctx.now()),
            Ok(None) => {}
            Err(e) => {
                if self.bridge.stats().rejected_controller_commands <= BAD_COMMAND_LOGS {
                    log::warn!("{e}");
                }
            }
        }
        self.arm_deadline(ctx);
    }

    /// Queues a unit command (copies as the link options say) and accounts for the gap since
    /// the last one.
    fn send_command(&mut self, f: CommandFrame, now: Time) {
        if self.state == LinkState::Closed {
            self.link.write_errors += 1;
            return;
        }
        let frame = self.bridge.command_frame(f);
        for _ in 0..self.bridge.options().repeat.max(1) {
            self.outgoing.push(frame);
        }
        if let Some(last) = self.last_command_at {
            let us = ((now.as_nanos() - last.as_nanos()).max(0) / 1000) as u64;
            let periods = us as f64 / self.bridge.period_us().max(1) as f64;
            let i = match periods {
                p if p < 1.5 => 0,
                p if p < 2.5 => 1,
                p if p < 3.5 => 2,
                _ => 3,
            };
            self.link.command_gaps[i] += 1;
            self.link.command_gap_max_us = self.link.command_gap_max_us.max(us);
            if i >= 2 && self.gaps_logged < GAP_LOGS {
                self.gaps_logged += 1;
                log::info!(
                    "{us} us without a command sent to the unit (before the answer to sample {})",
                    f.answers_sample
                );
            }
        }
        self.last_command_at = Some(now);
    }

    /// Acts on the answer deadline if it has passed (before an event that came after it).
    fn fire_due_deadline(&mut self, ctx: &mut Context<'_>) {
        if self.deadline_at.is_some_and(|at| ctx.now() >= at) {
            self.deadline(ctx);
        }
    }

    fn deadline(&mut self, ctx: &mut Context<'_>) {
        let now = ctx.now();
        if let Some(at) = self.deadline_at.take() {
            let late = ((now.as_nanos() - at.as_nanos()).max(0) / 1000) as u64;
            self.deadline_late.record(late);
            self.window.deadline_late.record(late);
        }
        ctx.cancel_timer(T_DEADLINE);
        if let Some(f) = self.bridge.on_deadline(host_us(now)) {
            self.send_command(f, now);
        }
    }

    /// Arms [`T_DEADLINE`] for the bridge's next answer deadline.
    fn arm_deadline(&mut self, ctx: &mut Context<'_>) {
        match self.bridge.deadline_us() {
            Some(us) => {
                let at = Time::from_nanos(us as i64 * 1000);
                self.deadline_at = Some(at);
                ctx.set_timer(T_DEADLINE, at);
            }
            None => {
                self.deadline_at = None;
                ctx.cancel_timer(T_DEADLINE);
            }
        }
    }

    fn on_link_timer(&mut self, ctx: &mut Context<'_>) {
        match self.state {
            LinkState::Closed => self.open_requested = true,
            LinkState::Handshake => {
                self.outgoing.push(self.hello);
                ctx.set_timer(T_LINK, after(ctx.now(), self.cfg.handshake_retry_s));
            }
            LinkState::Open => {
                self.link.link_failures += 1;
                log::warn!(
                    "unit lost: no sample for {} ms; reconnecting",
                    (self.cfg.sample_timeout_s * 1e3).round()
                );
                self.bridge.on_link_down("no samples");
                self.begin_handshake(ctx);
                self.arm_deadline(ctx);
            }
        }
    }

    /// Logs the statistics of the window that ends at `now` and starts the next.
    fn log_window(&mut self, now: Time) {
        let s = self.bridge.stats();
        let w = &self.window;
        let (unit, ctrl) = self.bridge.window_latencies();
        log::info!(
            "stats: last {:.1} s: controller loop {}; unit-measured sample->command {}; deadline timer late {}; {} late commands ({} in all), {} held set-points, {} lost samples answered, {} stale ticks",
            (now.as_nanos() - w.since.as_nanos()) as f64 * 1e-9,
            describe(ctrl),
            describe(unit),
            describe(&w.deadline_late),
            s.late_commands - w.late_commands,
            s.late_commands,
            s.held_setpoints - w.held_setpoints,
            s.lost_sample_answers - w.lost_sample_answers,
            s.stale_ticks - w.stale_ticks,
        );
        self.start_window(now);
    }

    fn start_window(&mut self, now: Time) {
        let s = self.bridge.stats();
        self.window.since = now;
        self.window.deadline_late.clear();
        self.window.late_commands = s.late_commands;
        self.window.held_setpoints = s.held_setpoints;
        self.window.lost_sample_answers = s.lost_sample_answers;
        self.window.stale_ticks = s.stale_ticks;
        self.bridge.clear_window();
    }
}

impl Node for BridgeNode {
    fn name(&self) -> &str {
        &self.name
    }

    fn ports(&self) -> Ports {
        let mut p = Ports::new();
        p.input::<RcpCommand>(self.topics.command(), Qos::STREAM);
        p.output::<RcpSample>(self.topics.sample(), Qos::STREAM);
        p.timers = 3;
        p
    }

    fn start(&mut self, ctx: &mut Context<'_>) {
        self.open_requested = true;
        self.start_window(ctx.now());
        if let Some(s) = self.cfg.stats_every_s {
            ctx.set_timer(T_STATS, after(ctx.now(), s));
        }
    }

    fn on_message(&mut self, input: usize, msg: &Message, ctx: &mut Context<'_>) {
        if let (IN_COMMAND, Message::RcpCommand(c)) = (input, msg) {
            self.on_command(c, ctx);
        }
    }

    fn on_timer(&mut self, timer: usize, ctx: &mut Context<'_>) {
        match timer {
            T_DEADLINE => {
                self.deadline(ctx);
                self.arm_deadline(ctx);
            }
            T_LINK => self.on_link_timer(ctx),
            T_STATS => {
                self.log_window(ctx.now());
                if let Some(s) = self.cfg.stats_every_s {
                    ctx.set_timer(T_STATS, after(ctx.now(), s));
                }
            }
            _ => {}
        }
    }

    /// What the link runs with, as read-only parameters: the link, the timing, the unit's
    /// watchdog, the host-side drive, the link options asked for and (`granted_*`) those the
    /// unit granted in the current session. All fixed at start or by the handshake.
    fn parameters(&self) -> Vec<ParamDecl> {
        let c = self.bridge.config();
        let granted = self.bridge.options();
        let ro = ParamDecl::read_only;
        let b = ParamValue::Bool;
        let d = ParamValue::Double;
        let i = |v: i64| ParamValue::Integer(v);
        vec![
            ro("link", ParamValue::String(self.cfg.link_name.clone()), "the unit's serial device or UDP address"),
            ro("link_kind", ParamValue::String(match self.cfg.link {
                LinkKind::Stream => "stream".into(),
                LinkKind::Datagram => "datagram".into(),
            }), "stream (COBS-framed byte stream) or datagram (UDP)"),
            ro("requested_period_us", i(self.cfg.requested_period_us.into()), "sample period asked of the unit [µs] (0: the unit's)"),
            ro("sample_timeout_s", d(self.cfg.sample_timeout_s), "no sample for this long with a session open: handshake again [s]"),
            ro("watchdog_ticks", i(c.watchdog_ticks.into()), "the unit's command watchdog, sent in every command [ticks] (0: off)"),
            ro("host_drive", b(c.drive.is_some()), "the cart's velocity loop runs in the bridge (the controller's acceleration becomes a BLDC duty)"),
            ro("setpoint_timeout_ms", d(c.setpoint_timeout_ms), "with the drive: the last set-point is held this long without a new one [ms]"),
            ro("answer_deadline_fraction", d(c.answer_deadline_fraction), "with the drive: a sample unanswered after this fraction of a period gets the held set-point"),
            ro("compact_samples", b(c.link.compact_samples), "asked for: COMPACT_SAMPLE frames (protocol 1.1)"),
            ro("compact_commands", b(c.link.compact_commands), "asked for: COMPACT_COMMAND frames (protocol 1.1)"),
            ro("repeat", i(c.link.repeat.into()), "asked for: copies of every frame on the link"),
            ro("granted_compact_samples", b(granted.compact_samples), "granted by the unit in this session"),
            ro("granted_compact_commands", b(granted.compact_commands), "granted by the unit in this session"),
            ro("granted_repeat", i(granted.repeat.into()), "granted by the unit in this session"),
        ]
    }

    fn diagnostics(&self, r: &mut Report) {
        self.bridge.report(r);
        r.value("link", format!("lw-rcp02:{}", self.cfg.link_name));
        r.value(
            "link_state",
            match self.state {
                LinkState::Closed => "closed",
                LinkState::Handshake => "handshake",
                LinkState::Open => "open",
            },
        );
        r.value("version_errors", self.link.version_errors);
        r.value("write_errors", self.link.write_errors);
        r.value("link_failures", self.link.link_failures);
        percentiles(r, "deadline_late", &self.deadline_late);
        r.value("command_gap_max_us", self.link.command_gap_max_us);
    }

    fn stop(&mut self, ctx: &mut Context<'_>) {
        if self.cfg.stats_every_s.is_some() {
            self.log_window(ctx.now());
        }
        log::info!(
            "answer path: deadline timer late {}; gaps between commands sent (< 1.5, 1.5-2.5, 2.5-3.5, >= 3.5 periods): {:?}, longest {} us",
            describe(&self.deadline_late),
            self.link.command_gaps,
            self.link.command_gap_max_us
        );
        let s = self.bridge.stats();
        let fmt = |h: &Histogram| {
            h.percentiles().map_or("n/a".to_string(), |p| {
                format!(
                    "p50 {} us, p99 {} us, max {} us over {}",
                    p.p50, p.p99, p.max, p.count
                )
            })
        };
        log::info!(
            "{} sessions, {} samples ({} repeated copies dropped), {} sequence gaps, {} CRC errors, {} rejected frames ({} of another protocol version), {} late, {} bad commands, {} watchdog trips, {} overruns, {} commands sent ({} held set-points, {} stale ticks, {} samples overtaken, {} lost samples answered), {} write errors; unit-measured sample->command {}; controller loop {}",
            s.sessions,
            s.samples,
            s.repeated_samples,
            s.sequence_gaps,
            s.corrupted_frames,
            s.rejected_frames,
            self.link.version_errors,
            s.late_commands,
            s.bad_commands,
            s.watchdog_trips,
            s.overruns,
            s.commands_sent,
            s.held_setpoints,
            s.stale_ticks,
            s.overtaken_samples,
            s.lost_sample_answers,
            self.link.write_errors,
            fmt(self.bridge.unit_latency()),
            fmt(self.bridge.controller_latency())
        );
    }
}

/// The granted link options, for the log.
pub fn describe_options(o: &LinkOptions) -> String {
    let samples = if o.compact_samples {
        format!(
            "compact samples (encoders 0x{:02x}, ADCs 0x{:02x}, {} bytes)",
            o.sample_encoders,
            o.sample_adcs,
            HEADER_LEN
                + CRC_LEN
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
