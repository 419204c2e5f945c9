//! The bridge's protocol logic, sans-io: unit frames and controller commands in, ROS samples
//! and unit commands out. Times are passed in (`host_us`: the host clock \[µs\]; `wall_ns`: ROS
//! time \[ns\]); [`BridgeNode`](crate::node::BridgeNode) drives it with its node clock and adds
//! the link state machine, and the binary `pendulum-bridge` owns the link and DDS.
//!
//! ## Two modes (config `drive`)
//!
//! * **Pass-through** (`drive: null`): every controller `RcpCommand` becomes one unit command at
//!   once, outputs quantised to the wire codes, `answers_sample` kept.
//! * **Cart drive** (default): the controller's acceleration (`dac[accel_dac]` ×
//!   `accel_per_volt`) is the set-point of the host-side [`CartDrive`], which answers *every*
//!   sample with a BLDC duty: at once when the controller's answer to that sample arrives, or,
//!   if it has not arrived `answer_deadline_fraction`·Ts after the sample, with the last
//!   set-point held (counted as `held_setpoints`). A set-point older than
//!   `setpoint_timeout_ms` is not held: the bridge stops commanding (`stale_ticks`), and the
//!   unit's watchdog (`watchdog_ticks`) zeroes and latches the outputs. The DAC channel that
//!   carried the acceleration is sent as 0 V; all other outputs pass through.
//!
//! `RcpSample.last_command_sequence` is mapped back to the controller command the applied
//! unit command carried. `RcpSample.header.stamp` is the unit's sampling instant mapped to
//! wall time (offset fixed at the first sample of a session), so stamps are exactly periodic.

use std::collections::VecDeque;

use pendulum_msgs::{DiagnosticStatus, Header, RcpCommand, RcpSample, Time};
use pendulum_runtime::stats::Histogram;
use pendulum_runtime::Report;

use crate::config::BridgeConfig;
use crate::drive::{CartDrive, DriveConfigError};
use crate::protocol::{
    self, flags, status, ChannelCounts, CommandFrame, DecodeError, Frame, Info, LinkOptions,
    SampleFrame,
};

/// Errors of the bridge logic.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BridgeError {
    /// The unit is not the one the config is for.
    #[error("unit reports {what}; this bridge needs {need}")]
    Unit {
        /// What the unit has.
        what: String,
        /// What is needed.
        need: String,
    },
    /// A controller command that cannot go on the wire.
    #[error("controller command {seq}: {reason}")]
    BadCommand {
        /// Its sequence.
        seq: u32,
        /// Why.
        reason: String,
    },
    /// The drive settings.
    #[error("{0}")]
    Drive(#[from] DriveConfigError),
}

/// Counters, all since start (across sessions).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BridgeStats {
    /// Samples received.
    pub samples: u64,
    /// Samples missing between consecutive ones (sequence gaps) within a session.
    pub sequence_gaps: u64,
    /// Frames rejected as damaged (CRC, COBS, length) — the CRC errors.
    pub corrupted_frames: u64,
    /// Intact frames rejected (version, type, range).
    pub rejected_frames: u64,
    /// Samples with the unit's LATE_COMMAND bit.
    pub late_commands: u64,
    /// Samples with the unit's BAD_COMMAND bit.
    pub bad_commands: u64,
    /// Samples with the unit's OVERRUN bit.
    pub overruns: u64,
    /// Rising edges of the unit's WATCHDOG_TRIPPED bit.
    pub watchdog_trips: u64,
    /// Unit commands sent.
    pub commands_sent: u64,
    /// Controller commands received.
    pub controller_commands: u64,
    /// Controller commands that could not be sent (NaN, out of range).
    pub rejected_controller_commands: u64,
    /// Samples answered with a held set-point (controller answer missed the deadline).
    pub held_setpoints: u64,
    /// Samples not answered because the set-point was stale.
    pub stale_ticks: u64,
    /// Samples not answered because the next one arrived first (a burst after a stall).
    pub overtaken_samples: u64,
    /// Ticks whose sample did not arrive (lost or corrupted) answered with the held set-point.
    pub lost_sample_answers: u64,
    /// Repeated copies of a sample already received (link option `repeat`), dropped.
    pub repeated_samples: u64,
    /// Handshakes completed.
    pub sessions: u64,
    /// The last error, as text.
    pub last_error: Option<String>,
}

#[derive(Debug, Clone, Copy)]
struct Pending {
    seq: u32,
    unit_time_us: u64,
    deadline_us: u64,
}

#[derive(Debug, Clone, Copy)]
struct Setpoint {
    u: f64,
    armed: bool,
    clear: bool,
    answers: u32,
    ctrl_seq: u32,
    frame: CommandFrame,
}

/// What a sample produced.
#[derive(Debug, Clone)]
pub struct SampleOut {
    /// The ROS sample to publish.
    pub msg: RcpSample,
}

/// The bridge.
#[derive(Debug, Clone)]
pub struct Bridge {
    cfg: BridgeConfig,
    drive: Option<CartDrive>,
    frame_id: String,
    period_us: u32,
    timeout_ticks: u32,
    link_seq: u32,
    epoch_ns: Option<i64>,
    last_seq: Option<u32>,
    last_status: u16,
    last_unit_cmd: u32,
    pending: Option<Pending>,
    setpoint: Option<Setpoint>,
    /// (link sequence, controller sequence) of the last unit commands.
    seq_map: VecDeque<(u32, u32)>,
    /// (sample sequence, host µs at receipt) of the last samples.
    received: VecDeque<(u32, u64)>,
    stats: BridgeStats,
    /// (sequence, unit time, host µs) of the last sample received, and how many ticks since
    /// have been answered without their sample.
    last_rx: Option<(u32, u64, u64)>,
    missing_answered: u32,
    unit_latency: Histogram,
    controller_latency: Histogram,
    /// The same since [`Bridge::clear_window`] (periodic reports).
    window_unit_latency: Histogram,
    window_controller_latency: Histogram,
    session_open: bool,
    /// Link options the unit granted in the last handshake.
    options: LinkOptions,
}

impl Bridge {
    /// A bridge with `cfg`, for a cart encoder of `counts_per_metre` and a rail velocity limit
    /// \[m/s\] (from the rig file), stamping samples with `frame_id`.
    pub fn new(
        cfg: BridgeConfig,
        counts_per_metre: f64,
        velocity_limit: f64,
        frame_id: &str,
    ) -> Result<Self, BridgeError> {
        let drive = match &cfg.drive {
            Some(d) => Some(CartDrive::new(d.clone(), counts_per_metre, velocity_limit)?),
            None => None,
        };
        Ok(Bridge {
            cfg,
            drive,
            frame_id: frame_id.to_string(),
            period_us: 1000,
            timeout_ticks: 1,
            link_seq: 0,
            epoch_ns: None,
            last_seq: None,
            last_status: 0,
            last_unit_cmd: 0,
            pending: None,
            setpoint: None,
            seq_map: VecDeque::with_capacity(256),
            received: VecDeque::with_capacity(256),
            stats: BridgeStats::default(),
            last_rx: None,
            missing_answered: 0,
            unit_latency: Histogram::new(),
            controller_latency: Histogram::new(),
            window_unit_latency: Histogram::new(),
            window_controller_latency: Histogram::new(),
            session_open: false,
            options: LinkOptions::default(),
        })
    }

    /// Counters.
    pub fn stats(&self) -> &BridgeStats {
        &self.stats
    }

    /// Unit-measured sample → command times \[µs\], one per applied command.
    pub fn unit_latency(&self) -> &Histogram {
        &self.unit_latency
    }

    /// Host-measured sample received → controller command received \[µs\].
    pub fn controller_latency(&self) -> &Histogram {
        &self.controller_latency
    }

    /// [`unit_latency`](Self::unit_latency) and
    /// [`controller_latency`](Self::controller_latency) since the last
    /// [`clear_window`](Self::clear_window).
    pub fn window_latencies(&self) -> (&Histogram, &Histogram) {
        (&self.window_unit_latency, &self.window_controller_latency)
    }

    /// Starts a new window of [`window_latencies`](Self::window_latencies).
    pub fn clear_window(&mut self) {
        self.window_unit_latency.clear();
        self.window_controller_latency.clear();
    }

    /// The unit's sample period \[µs\] (from the last handshake).
    pub fn period_us(&self) -> u32 {
        self.period_us
    }

    /// Whether a handshake completed and the link has not been reported down since.
    pub fn session_open(&self) -> bool {
        self.session_open
    }

    /// Accepts the unit's handshake answer; `expected_period_us` (0 = any) is what the host
    /// asked for. Starts a new session.
    pub fn on_info(&mut self, info: &Info, expected_period_us: u32) -> Result<(), BridgeError> {
        if info.channels != ChannelCounts::LW_RCP02 {
            let e = BridgeError::Unit {
                what: format!("channels {:?}", info.channels),
                need: format!("{:?}", ChannelCounts::LW_RCP02),
            };
            self.stats.last_error = Some(e.to_string());
            return Err(e);
        }
        if expected_period_us != 0 && info.period_us != expected_period_us {
            let e = BridgeError::Unit {
                what: format!("a sample period of {} us", info.period_us),
                need: format!("{expected_period_us} us"),
            };
            self.stats.last_error = Some(e.to_string());
            return Err(e);
        }
        self.options = info.options;
        self.period_us = info.period_us;
        self.timeout_ticks =
            ((self.cfg.setpoint_timeout_ms * 1000.0 / info.period_us as f64).ceil() as u32).max(1);
        self.epoch_ns = None;
        self.last_seq = None;
        self.last_status = 0;
        self.pending = None;
        self.setpoint = None;
        self.received.clear();
        self.last_rx = None;
        if let Some(d) = &mut self.drive {
            d.reset();
        }
        self.stats.sessions += 1;
        self.session_open = true;
        Ok(())
    }

    /// The link went away (the binary noticed): drop the session.
    pub fn on_link_down(&mut self, why: &str) {
        self.session_open = false;
        self.pending = None;
        self.last_rx = None;
        self.stats.last_error = Some(format!("link down: {why}"));
    }

    /// Counts a frame that did not decode.
    pub fn on_decode_error(&mut self, e: &DecodeError) {
        if e.is_corruption() {
            self.stats.corrupted_frames += 1;
        } else {
            self.stats.rejected_frames += 1;
        }
        self.stats.last_error = Some(e.to_string());
    }

    /// The HELLO to send: the configured period request and link options.
    pub fn hello(&self, requested_period_us: u32) -> protocol::Hello {
        protocol::Hello {
            requested_period_us,
            options: self.cfg.link_options(),
        }
    }

    /// The configuration it runs with.
    pub fn config(&self) -> &BridgeConfig {
        &self.cfg
    }

    /// Link options the unit granted in the last handshake (the default until one).
    pub fn options(&self) -> LinkOptions {
        self.options
    }

    /// A unit command as the frame to put on the link: a COMPACT_COMMAND when granted and
    /// lossless, else a COMMAND. The binary sends it [`LinkOptions::repeat`] times.
    pub fn command_frame(&self, f: CommandFrame) -> Frame {
        if self.options.compact_commands && protocol::fits_compact_command(&f) {
            Frame::CompactCommand(f)
        } else {
            Frame::Command(f)
        }
    }

    /// A sample frame from the link: a repeated copy of a sample already received (same or
    /// older sequence in this session) is counted and dropped (`None`); anything else is
    /// [`Bridge::on_sample`].
    pub fn on_sample_copy(
        &mut self,
        s: &SampleFrame,
        host_us: u64,
        wall_ns: i64,
    ) -> Option<SampleOut> {
        if let Some(l) = self.last_seq {
            if (s.sequence.wrapping_sub(l) as i32) <= 0 {
                self.stats.repeated_samples += 1;
                return None;
            }
        }
        Some(self.on_sample(s, host_us, wall_ns))
    }

    /// A sample from the unit, received at `host_us` (wall time `wall_ns`).
    pub fn on_sample(&mut self, s: &SampleFrame, host_us: u64, wall_ns: i64) -> SampleOut {
        self.stats.samples += 1;
        if let Some(l) = self.last_seq {
            self.stats.sequence_gaps += s.sequence.wrapping_sub(l).saturating_sub(1) as u64;
        }
        self.last_seq = Some(s.sequence);
        let st = s.status;
        if st & status::LATE_COMMAND != 0 {
            self.stats.late_commands += 1;
        }
        if st & status::BAD_COMMAND != 0 {
            self.stats.bad_commands += 1;
        }
        if st & status::OVERRUN != 0 {
            self.stats.overruns += 1;
        }
        if st & status::WATCHDOG_TRIPPED != 0 && self.last_status & status::WATCHDOG_TRIPPED == 0 {
            self.stats.watchdog_trips += 1;
        }
        self.last_status = st;
        if s.last_command_sequence != self.last_unit_cmd {
            self.last_unit_cmd = s.last_command_sequence;
            if s.command_latency_us != u32::MAX {
                self.unit_latency.record(s.command_latency_us as u64);
                self.window_unit_latency.record(s.command_latency_us as u64);
            }
        }
        let epoch = *self
            .epoch_ns
            .get_or_insert(wall_ns - s.unit_time_us as i64 * 1000);
        if self.received.len() == 256 {
            self.received.pop_front();
        }
        self.received.push_back((s.sequence, host_us));
        self.last_rx = Some((s.sequence, s.unit_time_us, host_us));
        self.missing_answered = 0;
        let ctrl_seq = self
            .seq_map
            .iter()
            .rev()
            .find(|(l, _)| *l == s.last_command_sequence)
            .map_or(0, |&(_, c)| c);
        let map = &self.cfg.channels;
        if let Some(d) = &mut self.drive {
            d.observe(s.encoder[map.cart_encoder], s.unit_time_us);
            let deadline =
                host_us + (self.cfg.answer_deadline_fraction * self.period_us as f64) as u64;
            if self.pending.is_some() {
                self.stats.overtaken_samples += 1;
            }
            self.pending = Some(Pending {
                seq: s.sequence,
                unit_time_us: s.unit_time_us,
                deadline_us: deadline,
            });
        }
        SampleOut {
            msg: RcpSample {
                header: Header {
                    stamp: Time::from_nanos(epoch + s.unit_time_us as i64 * 1000),
                    frame_id: self.frame_id.clone(),
                },
                sequence: s.sequence,
                unit_time_us: s.unit_time_us,
                status: st as u32,
                last_command_sequence: ctrl_seq,
                encoder: s.encoder,
                adc: s.adc,
                digital_in: s.digital_in,
                capture_period_us: s.capture_period_us,
                capture_high_us: s.capture_high_us,
            },
        }
    }

    /// A controller command received at `host_us`. Returns the unit command to send now, if
    /// any.
    pub fn on_command(
        &mut self,
        c: &RcpCommand,
        host_us: u64,
    ) -> Result<Option<CommandFrame>, BridgeError> {
        self.stats.controller_commands += 1;
        if let Some(&(_, t)) = self.received.iter().find(|(s, _)| *s == c.answers_sample) {
            let us = host_us.saturating_sub(t);
            self.controller_latency.record(us);
            self.window_controller_latency.record(us);
        }
        let frame = match to_frame(c, self.cfg.watchdog_ticks) {
            Ok(f) => f,
            Err(reason) => {
                self.stats.rejected_controller_commands += 1;
                let e = BridgeError::BadCommand {
                    seq: c.sequence,
                    reason,
                };
                self.stats.last_error = Some(e.to_string());
                return Err(e);
            }
        };
        if !self.session_open {
            return Ok(None);
        }
        if self.drive.is_none() {
            return Ok(Some(self.send(frame, c.sequence)));
        }
        let map = &self.cfg.channels;
        let sp = Setpoint {
            u: map.volts_to_accel(c.dac[map.accel_dac]),
            armed: c.flags & RcpCommand::FLAG_ARM != 0,
            clear: c.flags & RcpCommand::FLAG_CLEAR_WATCHDOG != 0,
            answers: c.answers_sample,
            ctrl_seq: c.sequence,
            frame,
        };
        // Keep a pending clear until a unit command carries it.
        let clear = sp.clear || self.setpoint.is_some_and(|s| s.clear);
        self.setpoint = Some(Setpoint { clear, ..sp });
        match self.pending {
            Some(p) if p.seq == c.answers_sample => Ok(self.answer(p)),
            _ => Ok(None),
        }
    }

    /// The answer deadline of the tick after the last sample received, if its sample does
    /// not come (host µs): one period after the last receipt plus the answer deadline.
    fn missing_deadline(&self) -> Option<u64> {
        let (_, _, rx) = self.last_rx?;
        if self.drive.is_none() || !self.session_open {
            return None;
        }
        let p = self.period_us as f64;
        Some(
            rx + ((self.missing_answered as f64 + 1.0 + self.cfg.answer_deadline_fraction) * p)
                as u64,
        )
    }

    /// When the bridge must act without a new event (host µs): the pending sample's answer
    /// deadline, or that of a tick whose sample has not arrived.
    pub fn deadline_us(&self) -> Option<u64> {
        self.pending
            .map(|p| p.deadline_us)
            .or_else(|| self.missing_deadline())
    }

    /// A deadline passed: answer the pending sample with the held set-point, or — with the
    /// cart drive — answer a tick whose sample was lost (corrupted on the link) so that the
    /// unit's watchdog sees the host alive; both unless the set-point is stale.
    pub fn on_deadline(&mut self, host_us: u64) -> Option<CommandFrame> {
        if let Some(p) = self.pending {
            if host_us < p.deadline_us {
                return None;
            }
            let r = self.answer(p);
            if r.is_some() {
                self.stats.held_setpoints += 1;
            }
            return r;
        }
        let d = self.missing_deadline()?;
        if host_us < d {
            return None;
        }
        let (seq, t, _) = self.last_rx?;
        self.missing_answered += 1;
        let m = self.missing_answered;
        let p = Pending {
            seq: seq.wrapping_add(m),
            unit_time_us: t + m as u64 * self.period_us as u64,
            deadline_us: d,
        };
        let r = self.answer(p);
        if r.is_some() {
            self.stats.lost_sample_answers += 1;
        }
        r
    }

    fn answer(&mut self, p: Pending) -> Option<CommandFrame> {
        self.pending = None;
        let sp = self.setpoint?;
        let drive = self.drive.as_mut()?;
        if p.seq.wrapping_sub(sp.answers) > self.timeout_ticks {
            self.stats.stale_ticks += 1;
            drive.reset();
            return None;
        }
        let out = drive.step(sp.u, sp.armed, p.unit_time_us);
        let mut f = sp.frame;
        let map = &self.cfg.channels;
        f.dac[map.accel_dac] = 0;
        let ch = drive.config().bldc_channel;
        // |duty| ≤ duty_limit ≤ 1, finite: the conversion cannot fail.
        f.bldc[ch] = protocol::duty_to_code(out.duty as f32).unwrap_or(0);
        f.answers_sample = p.seq;
        f.flags = (if sp.armed { flags::ARM } else { 0 })
            | (if sp.clear { flags::CLEAR_WATCHDOG } else { 0 });
        if sp.clear {
            if let Some(s) = &mut self.setpoint {
                s.clear = false;
            }
        }
        Some(self.send(f, sp.ctrl_seq))
    }

    fn send(&mut self, mut f: CommandFrame, ctrl_seq: u32) -> CommandFrame {
        self.link_seq = self.link_seq.wrapping_add(1);
        if self.link_seq == 0 {
            self.link_seq = 1;
        }
        f.sequence = self.link_seq;
        f.watchdog_ticks = self.cfg.watchdog_ticks;
        if self.seq_map.len() == 256 {
            self.seq_map.pop_front();
        }
        self.seq_map.push_back((self.link_seq, ctrl_seq));
        self.stats.commands_sent += 1;
        f
    }

    /// The `/diagnostics` status: level (ERROR while no session is open or after a watchdog
    /// trip, WARN after damaged or rejected frames, gaps or bad commands), a one-line summary,
    /// the counters and the latency percentiles (`unit_latency_*`, `controller_latency_*`:
    /// p50, p99, p99.9, max and count, from bounded histograms).
    pub fn report(&self, r: &mut Report) {
        let s = &self.stats;
        let level = if !self.session_open || s.watchdog_trips > 0 {
            DiagnosticStatus::ERROR
        } else if s.corrupted_frames + s.rejected_frames + s.sequence_gaps + s.bad_commands > 0 {
            DiagnosticStatus::WARN
        } else {
            DiagnosticStatus::OK
        };
        let message = if self.session_open {
            format!(
                "{} samples, {} CRC errors, {} gaps, {} watchdog trips",
                s.samples, s.corrupted_frames, s.sequence_gaps, s.watchdog_trips
            )
        } else {
            format!(
                "unit not connected: {}",
                s.last_error
                    .as_deref()
                    .unwrap_or("waiting for the handshake")
            )
        };
        r.status(level, message);
        r.value("connected", self.session_open);
        r.value("sessions", s.sessions);
        r.value("sample_period_us", self.period_us);
        r.value("samples", s.samples);
        r.value("sequence_gaps", s.sequence_gaps);
        r.value("crc_errors", s.corrupted_frames);
        r.value("rejected_frames", s.rejected_frames);
        r.value("late_commands", s.late_commands);
        r.value("bad_commands", s.bad_commands);
        r.value("overruns", s.overruns);
        r.value("watchdog_trips", s.watchdog_trips);
        r.value(
            "watchdog_tripped",
            self.last_status & status::WATCHDOG_TRIPPED != 0,
        );
        r.value("commands_sent", s.commands_sent);
        r.value("controller_commands", s.controller_commands);
        r.value(
            "rejected_controller_commands",
            s.rejected_controller_commands,
        );
        r.value("held_setpoints", s.held_setpoints);
        r.value("stale_ticks", s.stale_ticks);
        r.value("overtaken_samples", s.overtaken_samples);
        r.value("lost_sample_answers", s.lost_sample_answers);
        r.value("repeated_samples", s.repeated_samples);
        r.value("link_repeat", self.options.repeat);
        r.value("compact_samples", self.options.compact_samples);
        r.value("compact_commands", self.options.compact_commands);
        percentiles(r, "unit_latency", &self.unit_latency);
        percentiles(r, "controller_latency", &self.controller_latency);
        if let Some(e) = &s.last_error {
            r.value("last_error", e);
        }
    }
}

/// `<name>_p50_us`, `_p99_us`, `_p999_us`, `_max_us` and `_count` of `h`, if it has values.
pub fn percentiles(r: &mut Report, name: &str, h: &Histogram) {
    if let Some(p) = h.percentiles() {
        r.value(&format!("{name}_p50_us"), p.p50);
        r.value(&format!("{name}_p99_us"), p.p99);
        r.value(&format!("{name}_p999_us"), p.p999);
        r.value(&format!("{name}_max_us"), p.max);
        r.value(&format!("{name}_count"), p.count);
    }
}

/// `p50 X us, p99 Y us, p99.9 Z us, max W us over N` of `h` (`n/a` if empty), for logs.
pub fn describe(h: &Histogram) -> String {
    h.percentiles().map_or("n/a".to_string(), |p| {
        format!(
            "p50 {} us, p99 {} us, p99.9 {} us, max {} us over {}",
            p.p50, p.p99, p.p999, p.max, p.count
        )
    })
}

/// A controller command as a unit command frame (sequence and watchdog filled in later).
/// Errors name the first output that is NaN or out of range.
pub fn to_frame(c: &RcpCommand, watchdog_ticks: u16) -> Result<CommandFrame, String> {
    if c.flags & !(RcpCommand::FLAG_ARM | RcpCommand::FLAG_CLEAR_WATCHDOG) != 0 {
        return Err(format!("unknown flag bits 0x{:x}", c.flags));
    }
    let mut f = CommandFrame {
        sequence: c.sequence,
        answers_sample: c.answers_sample,
        flags: c.flags as u8,
        watchdog_ticks,
        digital_out: c.digital_out,
        ..CommandFrame::default()
    };
    for (i, &d) in c.pwm.iter().enumerate() {
        f.pwm[i] = protocol::duty_to_code(d).ok_or(format!("pwm[{i}] = {d}: must be in -1..1"))?;
    }
    for (i, &d) in c.bldc.iter().enumerate() {
        f.bldc[i] =
            protocol::duty_to_code(d).ok_or(format!("bldc[{i}] = {d}: must be in -1..1"))?;
    }
    for (i, &v) in c.dac.iter().enumerate() {
        f.dac[i] = protocol::volts_to_dac_code(v)
            .ok_or(format!("dac[{i}] = {v} V: must be in -10..10"))?;
    }
    for (i, &h) in c.frequency_hz.iter().enumerate() {
        if !(h.is_finite() && (0.0..=protocol::FREQUENCY_MAX_HZ as f32).contains(&h)) {
            return Err(format!("frequency_hz[{i}] = {h}: must be in 0..40000"));
        }
        f.frequency_hz[i] = h.round() as u16;
    }
    Ok(f)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::BridgeConfig;

    fn info() -> Info {
        Info {
            period_us: 1000,
            min_period_us: 500,
            channels: ChannelCounts::LW_RCP02,
            watchdog_ticks: 3,
            unit_time_us: 0,
            options: LinkOptions::default(),
        }
    }

    fn sample(seq: u32) -> SampleFrame {
        SampleFrame {
            sequence: seq,
            unit_time_us: seq as u64 * 1000,
            command_latency_us: u32::MAX,
            ..SampleFrame::default()
        }
    }

    fn ctrl(seq: u32, answers: u32, u: f64) -> RcpCommand {
        let mut c = RcpCommand {
            sequence: seq,
            answers_sample: answers,
            flags: RcpCommand::FLAG_ARM,
            ..RcpCommand::default()
        };
        c.dac[0] = (u / 3.0) as f32;
        c
    }

    #[test]
    fn drive_mode_answers_every_sample_and_goes_silent_when_stale() {
        let mut b = Bridge::new(BridgeConfig::for_links(3), 100_000.0, 2.0, "r").unwrap();
        b.on_info(&info(), 1000).unwrap();
        let mut sent = 0;
        // The controller answers samples 1..=10 on time.
        for k in 1..=10u32 {
            b.on_sample(&sample(k), k as u64 * 1000, 0);
            let f = b
                .on_command(&ctrl(k, k, 1.0), k as u64 * 1000 + 200)
                .unwrap();
            let f = f.expect("answered at once");
            assert_eq!(f.answers_sample, k);
            assert_eq!(f.flags, flags::ARM);
            assert_eq!(f.dac[0], 0);
            assert!(f.bldc[0] > 0, "positive u gives positive duty: {f:?}");
            sent += 1;
        }
        // Then goes quiet: the bridge holds for 100 ms (100 ticks), then stops.
        for k in 11..=120u32 {
            let t = k as u64 * 1000;
            b.on_sample(&sample(k), t, 0);
            assert!(b.on_deadline(t + 100).is_none(), "not before the deadline");
            if b.on_deadline(t + 800).is_some() {
                sent += 1;
            }
        }
        assert_eq!(b.stats().held_setpoints, 100);
        assert_eq!(b.stats().stale_ticks, 10);
        assert_eq!(b.stats().commands_sent, sent);
    }

    #[test]
    fn a_lost_sample_is_answered_at_its_expected_time() {
        let mut b = Bridge::new(BridgeConfig::for_links(3), 100_000.0, 2.0, "r").unwrap();
        b.on_info(&info(), 1000).unwrap();
        b.on_sample(&sample(1), 1000, 0);
        assert!(b.on_command(&ctrl(1, 1, 1.0), 1200).unwrap().is_some());
        // Sample 2 (due at ~2000) never comes: answered 0.75 Ts after its expected arrival.
        assert_eq!(b.deadline_us(), Some(2750));
        assert!(b.on_deadline(2700).is_none());
        let f = b.on_deadline(2750).expect("answered");
        assert_eq!(f.answers_sample, 2);
        let f = b.on_deadline(3750).expect("and the next");
        assert_eq!(f.answers_sample, 3);
        assert_eq!(b.stats().lost_sample_answers, 2);
        // A sample re-anchors the schedule.
        b.on_sample(&sample(4), 4100, 0);
        assert_eq!(b.deadline_us(), Some(4850));
    }

    #[test]
    fn repeated_copies_are_dropped_and_commands_go_compact_when_granted() {
        let cfg = BridgeConfig::from_yaml(include_str!("../config/bldc-drive.yaml"), 3).unwrap();
        let mut b = Bridge::new(cfg, 100_000.0, 2.0, "r").unwrap();
        let hello = b.hello(1000);
        assert_eq!(hello.options.repeat, 2);
        // A unit of protocol 1.0 grants nothing: full commands.
        b.on_info(&info(), 1000).unwrap();
        assert_eq!(b.options(), LinkOptions::default());
        assert!(matches!(
            b.command_frame(CommandFrame::default()),
            Frame::Command(_)
        ));
        b.on_info(
            &Info {
                options: hello.options,
                ..info()
            },
            1000,
        )
        .unwrap();
        assert!(matches!(
            b.command_frame(CommandFrame::default()),
            Frame::CompactCommand(_)
        ));
        let c = CommandFrame {
            digital_out: 1,
            ..CommandFrame::default()
        };
        assert!(
            matches!(b.command_frame(c), Frame::Command(_)),
            "lossless only"
        );
        // Two copies of each sample: the second is dropped, gaps count only lost ones.
        assert!(b.on_sample_copy(&sample(1), 1000, 0).is_some());
        assert!(b.on_sample_copy(&sample(1), 1010, 0).is_none());
        assert!(b.on_sample_copy(&sample(3), 3000, 0).is_some());
        assert!(
            b.on_sample_copy(&sample(2), 3010, 0).is_none(),
            "older: dropped"
        );
        assert!(b.on_sample_copy(&sample(3), 3020, 0).is_none());
        let st = b.stats();
        assert_eq!(
            (st.samples, st.repeated_samples, st.sequence_gaps),
            (2, 3, 1)
        );
    }

    #[test]
    fn passthrough_forwards_and_maps_sequences() {
        let cfg = BridgeConfig {
            drive: None,
            ..BridgeConfig::for_links(3)
        };
        let mut b = Bridge::new(cfg, 100_000.0, 2.0, "r").unwrap();
        assert_eq!(
            b.on_command(&ctrl(7, 1, 3.0), 0).unwrap(),
            None,
            "no session"
        );
        b.on_info(&info(), 0).unwrap();
        b.on_sample(&sample(1), 1000, 5_000_000);
        let f = b.on_command(&ctrl(7, 1, 3.0), 1100).unwrap().unwrap();
        assert_eq!(f.answers_sample, 1);
        assert_eq!(f.dac[0], protocol::volts_to_dac_code(1.0).unwrap());
        let mut s = sample(2);
        s.last_command_sequence = f.sequence;
        s.command_latency_us = 140;
        let out = b.on_sample(&s, 2000, 0);
        assert_eq!(out.msg.last_command_sequence, 7);
        // Stamps: unit time on the wall-time offset of the first sample.
        assert_eq!(out.msg.header.stamp.as_nanos(), 5_000_000 + 1_000_000);
        let l = b.unit_latency().percentiles().unwrap();
        assert_eq!((l.count, l.max), (1, 140));
        let mut nan = ctrl(8, 2, 0.0);
        nan.pwm[3] = f32::NAN;
        let e = b.on_command(&nan, 0).unwrap_err();
        assert!(e.to_string().contains("pwm[3]"), "{e}");
    }

    #[test]
    fn gaps_trips_and_errors_are_counted() {
        let mut b = Bridge::new(BridgeConfig::for_links(3), 100_000.0, 2.0, "r").unwrap();
        b.on_info(&info(), 0).unwrap();
        b.on_sample(&sample(1), 0, 0);
        let mut s = sample(5);
        s.status = status::WATCHDOG_TRIPPED;
        b.on_sample(&s, 0, 0);
        b.on_sample(&s, 0, 0);
        b.on_decode_error(&DecodeError::Crc {
            stated: 0,
            computed: 1,
        });
        b.on_decode_error(&DecodeError::UnsupportedVersion { got: 2 });
        let st = b.stats();
        assert_eq!(st.sequence_gaps, 3); // 1→5; a repeated 5 is no gap
        assert_eq!(st.watchdog_trips, 1);
        assert_eq!((st.corrupted_frames, st.rejected_frames), (1, 1));
        let mut r = Report::default();
        b.report(&mut r);
        assert_eq!(r.level, DiagnosticStatus::ERROR);
        let value = |k: &str| {
            r.values
                .iter()
                .find(|kv| kv.key == k)
                .unwrap()
                .value
                .clone()
        };
        assert_eq!(value("crc_errors"), "1");
        assert_eq!(value("sequence_gaps"), "3");
        assert!(b
            .on_info(
                &Info {
                    period_us: 500,
                    ..info()
                },
                1000
            )
            .is_err());
    }
}
