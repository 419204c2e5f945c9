//! The virtual LW-RCP02: the unit's tick semantics and watchdog over a [`DrivenPlant`]. Pure:
//! [`VirtualUnit::tick`] takes the frames received since the last tick (with their arrival
//! times on the unit clock) and returns the sample to push; [`crate::vunit::Vunit`] paces it
//! on the time its caller passes in, and the binary `pendulum-vunit` owns the clock and the
//! link.
//!
//! ## Tick k (every `period_us`)
//!
//! 1. Of the frames received since tick k−1: decode errors and rejected commands are counted
//!    (`STATUS_BAD_COMMAND` for a command that was intact but rejected, and for corrupted
//!    bytes); the newest valid command is applied (one that does not answer sample k−1 makes
//!    the tick *late*; none at all keeps the previous command applied, also late).
//! 2. Watchdog: once a session has seen a command, every tick without a valid command counts;
//!    at `watchdog_ticks` (set by each command; 0 = off) the outputs go to zero and stay so —
//!    *latched*, `STATUS_WATCHDOG_TRIPPED` — until a valid command with `CLEAR_WATCHDOG`.
//!    A trip at tick k zeroes the outputs from tick k on: with `watchdog_ticks = 3` the outputs
//!    are zero at most 3 ticks after the last command was applied. A tick flagged `overrun`
//!    (the unit's own clock was late by more than half a period, as in the catch-up after a
//!    stall of the virtual unit's process) restarts the count: the host had no chance to
//!    answer it.
//! 3. Sample at t_k = k·Ts: encoders quantised from the plant state (cart on the motor
//!    encoder, links on theirs, 32-bit wrap), the ADC loopbacks below.
//! 4. Integrate the plant to t_{k+1} with the BLDC duty held.
//!
//! Outputs are enabled only while the applied command has ARM and the watchdog is not
//! tripped. The BLDC duty of the drive is `bldc[bldc_channel]`; the other outputs have no
//! physical effect here.
//!
//! ## ADC loopbacks (the virtual unit's wiring)
//!
//! * `adc[6]`: applied BLDC duty monitor, code = 2048 + round(2047·d) (2048 = zero/disabled).
//! * `adc[7]`: motor current sense (DRV8301 amplifier), code = 2048 + round(2047·i/20 A).

use pendulum_model::{Rig, Sensors};
use pendulum_msgs::io::ChannelMap;
use pendulum_runtime::stats::Histogram;

use crate::plant::{DriveChain, DrivenPlant, PlantError};
use crate::protocol::{
    code_to_duty, flags, status, ChannelCounts, CommandFrame, CompactSample, DecodeError, Frame,
    Hello, Info, LinkOptions, SampleFrame, MIN_PERIOD_US,
};

/// ADC channel of the duty monitor loopback.
pub const ADC_DUTY_MONITOR: usize = 6;
/// ADC channel of the current sense.
pub const ADC_CURRENT_SENSE: usize = 7;
/// Current at full scale of the current sense \[A\].
pub const CURRENT_SENSE_FULL_SCALE_A: f64 = 20.0;

/// Settings of the virtual unit.
#[derive(Debug, Clone, PartialEq)]
pub struct UnitConfig {
    /// Sample period \[µs\] (≥ 500: 2 kHz maximum).
    pub period_us: u32,
    /// Watchdog until a command sets one \[ticks\].
    pub watchdog_ticks: u16,
    /// RK4 steps per tick.
    pub substeps: u32,
    /// Channel map of the rig's wiring (encoders).
    pub channels: ChannelMap,
    /// BLDC output driving the cart.
    pub bldc_channel: usize,
    /// Hold the plant in its initial state until the first armed command is applied (the
    /// operator holds the pendulum up until the controller takes over).
    pub hold_until_armed: bool,
}

impl Default for UnitConfig {
    fn default() -> Self {
        UnitConfig {
            period_us: 1000,
            watchdog_ticks: 3,
            substeps: 2,
            channels: ChannelMap::default(),
            bldc_channel: 0,
            hold_until_armed: false,
        }
    }
}

/// Counters of the unit.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct UnitStats {
    /// Ticks.
    pub ticks: u64,
    /// Valid commands applied.
    pub commands_applied: u64,
    /// Ticks with no command answering the previous sample.
    pub late_commands: u64,
    /// Frames rejected as corrupted (COBS, CRC, length).
    pub corrupted_frames: u64,
    /// Intact frames rejected (version, type, range).
    pub rejected_frames: u64,
    /// Watchdog trips.
    pub watchdog_trips: u64,
    /// Runs of consecutive ticks without a valid command (as the watchdog counts them, once
    /// the session has seen a command): `idle_runs[i]` is the number of runs of i + 1 ticks,
    /// the last entry those of 8 or more.
    pub idle_runs: [u64; 8],
    /// Longest such run \[ticks\] (including one still going on).
    pub longest_idle_run: u32,
    /// Handshakes answered.
    pub sessions: u64,
    /// The last rejection, as text.
    pub last_error: Option<String>,
}

/// What arrived between two ticks.
#[derive(Debug, Clone)]
pub struct Received {
    /// The decoded frame or why not.
    pub frame: Result<Frame, DecodeError>,
    /// Arrival on the unit clock \[µs\].
    pub at_us: u64,
}

/// The virtual unit.
#[derive(Debug, Clone)]
pub struct VirtualUnit {
    plant: DrivenPlant,
    cfg: UnitConfig,
    sensors: Sensors,
    k: u64,
    seq: u32,
    active: Option<CommandFrame>,
    session_has_command: bool,
    idle_ticks: u32,
    watchdog_ticks: u16,
    tripped: bool,
    released: bool,
    x0: Vec<f64>,
    last_latency_us: u32,
    /// (sequence, unit time) of the last samples.
    history: std::collections::VecDeque<(u32, u64)>,
    latency: Histogram,
    stats: UnitStats,
    /// Sample sequence of the tick at which the last command was applied (0: none).
    last_applied_at: u32,
    /// Link options of the session.
    options: LinkOptions,
}

impl VirtualUnit {
    /// A unit wired to `rig` with `drive`, the plant starting at `x0`.
    pub fn new(
        rig: &Rig,
        drive: DriveChain,
        cfg: UnitConfig,
        x0: &[f64],
    ) -> Result<Self, PlantError> {
        if cfg.period_us < MIN_PERIOD_US {
            return Err(PlantError::Param(format!(
                "period {} us: the unit samples at most every {MIN_PERIOD_US} us",
                cfg.period_us
            )));
        }
        if cfg.substeps == 0 || cfg.substeps > 100 {
            return Err(PlantError::Param(format!(
                "substeps = {}: must be 1..=100",
                cfg.substeps
            )));
        }
        if cfg.bldc_channel >= pendulum_msgs::BLDC_CHANNELS {
            return Err(PlantError::Param(format!(
                "bldc_channel = {}: the unit has 2",
                cfg.bldc_channel
            )));
        }
        cfg.channels
            .validate(rig.links.len())
            .map_err(|e| PlantError::Param(e.to_string()))?;
        Ok(VirtualUnit {
            plant: DrivenPlant::new(rig, drive, x0)?,
            sensors: rig.sensors.clone(),
            k: 0,
            seq: 0,
            active: None,
            session_has_command: false,
            idle_ticks: 0,
            watchdog_ticks: cfg.watchdog_ticks,
            tripped: false,
            released: !cfg.hold_until_armed,
            x0: x0.to_vec(),
            last_latency_us: u32::MAX,
            history: std::collections::VecDeque::with_capacity(256),
            latency: Histogram::new(),
            stats: UnitStats::default(),
            last_applied_at: 0,
            options: LinkOptions::default(),
            cfg,
        })
    }

    /// Sample period \[µs\].
    pub fn period_us(&self) -> u32 {
        self.cfg.period_us
    }

    /// Unit time of the next tick \[µs\].
    pub fn next_tick_us(&self) -> u64 {
        self.k * self.cfg.period_us as u64
    }

    /// The plant.
    pub fn plant(&self) -> &DrivenPlant {
        &self.plant
    }

    /// Counters.
    pub fn stats(&self) -> &UnitStats {
        &self.stats
    }

    /// Sample sequence of the tick at which the last valid command was applied (0: none).
    pub fn last_applied_at(&self) -> u32 {
        self.last_applied_at
    }

    /// Whether the watchdog is latched.
    pub fn tripped(&self) -> bool {
        self.tripped
    }

    /// Whether the plant has been released (see [`UnitConfig::hold_until_armed`]).
    pub fn released(&self) -> bool {
        self.released
    }

    /// The unit-measured sample → command times \[µs\] so far (one per command that answered
    /// a known sample), in a bounded histogram.
    pub fn latency(&self) -> &Histogram {
        &self.latency
    }

    /// Answers a handshake at unit time `now_us`: applies a requested period (only before the
    /// first tick: the clock does not change rate while running), restarts the sample sequence
    /// (the first sample of the session is 1). The watchdog latch survives: only
    /// `CLEAR_WATCHDOG` clears it.
    pub fn hello(&mut self, h: &Hello, now_us: u64) -> Info {
        if h.requested_period_us >= MIN_PERIOD_US && self.k == 0 {
            self.cfg.period_us = h.requested_period_us;
        }
        self.seq = 0;
        self.history.clear();
        self.session_has_command = false;
        self.idle_ticks = 0;
        self.stats.sessions += 1;
        // The virtual unit grants every option of protocol 1.1 (the decoder checked ranges).
        self.options = h.options;
        Info {
            period_us: self.cfg.period_us,
            min_period_us: MIN_PERIOD_US,
            channels: ChannelCounts::LW_RCP02,
            watchdog_ticks: self.watchdog_ticks,
            unit_time_us: now_us,
            options: self.options,
        }
    }

    /// The link options of the session (granted in the last [`VirtualUnit::hello`]).
    pub fn options(&self) -> LinkOptions {
        self.options
    }

    /// The frame that carries `s` under the session's options: a SAMPLE, or a COMPACT_SAMPLE
    /// with the negotiated channels. (The binary sends it [`LinkOptions::repeat`] times.)
    pub fn sample_frame(&self, s: &SampleFrame) -> Frame {
        let o = &self.options;
        if o.compact_samples {
            Frame::CompactSample(CompactSample::new(s, o.sample_encoders, o.sample_adcs))
        } else {
            Frame::Sample(*s)
        }
    }

    /// Applied BLDC duty now (0 when disabled).
    pub fn applied_duty(&self) -> f64 {
        match &self.active {
            Some(c) if self.enabled() => code_to_duty(c.bldc[self.cfg.bldc_channel]) as f64,
            _ => 0.0,
        }
    }

    fn enabled(&self) -> bool {
        !self.tripped && self.active.is_some_and(|c| c.flags & flags::ARM != 0)
    }

    /// One tick: see the module doc. `overrun`: the clock was late for this tick by more than
    /// half a period (sets `STATUS_OVERRUN`; the tick does not count for the watchdog).
    pub fn tick(&mut self, received: &[Received], overrun: bool) -> SampleFrame {
        let mut st = if overrun { status::OVERRUN } else { 0 };
        let mut newest: Option<(CommandFrame, u64)> = None;
        for r in received {
            match &r.frame {
                Ok(Frame::Command(c)) | Ok(Frame::CompactCommand(c)) => {
                    // A repeated copy of the newest command keeps its first arrival time.
                    newest = match newest {
                        Some((n, at)) if n.sequence == c.sequence => Some((n, at)),
                        _ => Some((*c, r.at_us)),
                    };
                }
                Ok(other) => {
                    self.stats.rejected_frames += 1;
                    self.stats.last_error = Some(format!(
                        "unexpected {:?} frame from the host",
                        other.frame_type()
                    ));
                }
                Err(e) => {
                    if e.is_corruption() {
                        self.stats.corrupted_frames += 1;
                    } else {
                        self.stats.rejected_frames += 1;
                    }
                    self.stats.last_error = Some(e.to_string());
                    st |= status::BAD_COMMAND;
                }
            }
        }
        let answered = newest.is_some_and(|(c, _)| c.answers_sample == self.seq);
        if self.seq > 0 && !answered {
            self.stats.late_commands += 1;
            st |= status::LATE_COMMAND;
        }
        if let Some((c, at)) = newest {
            if let Some(&(_, t)) = self.history.iter().find(|(s, _)| *s == c.answers_sample) {
                let l = at.saturating_sub(t).min(u32::MAX as u64 - 1) as u32;
                self.last_latency_us = l;
                self.latency.record(l as u64);
            }
            self.watchdog_ticks = c.watchdog_ticks;
            if c.flags & flags::CLEAR_WATCHDOG != 0 {
                self.tripped = false;
            }
            self.active = Some(c);
            self.session_has_command = true;
            self.end_idle_run();
            self.stats.commands_applied += 1;
            self.last_applied_at = self.seq.wrapping_add(1);
        } else if overrun {
            // A tick the unit itself was late for (and the catch-up burst after a stall of
            // its clock) gave the host no chance to answer: the count starts again after it.
            self.end_idle_run();
        } else if self.session_has_command {
            self.idle_ticks = self.idle_ticks.saturating_add(1);
            self.stats.longest_idle_run = self.stats.longest_idle_run.max(self.idle_ticks);
            if self.watchdog_ticks > 0 && self.idle_ticks >= self.watchdog_ticks as u32 {
                if !self.tripped {
                    self.stats.watchdog_trips += 1;
                }
                self.tripped = true;
            }
        }
        if self.tripped {
            st |= status::WATCHDOG_TRIPPED;
        }
        let enabled = self.enabled();
        if enabled {
            st |= status::ARMED;
            self.released = true;
        }
        let duty = self.applied_duty();

        // Sample.
        let t_us = self.next_tick_us();
        self.seq = self.seq.wrapping_add(1);
        if self.history.len() == 256 {
            self.history.pop_front();
        }
        self.history.push_back((self.seq, t_us));
        let x = self.plant.state();
        let n = self.sensors.link_counts_per_rev.len();
        let map = &self.cfg.channels;
        let mut s = SampleFrame {
            sequence: self.seq,
            unit_time_us: t_us,
            status: st,
            last_command_sequence: self.active.map_or(0, |c| c.sequence),
            command_latency_us: self.last_latency_us,
            ..SampleFrame::default()
        };
        s.encoder[map.cart_encoder] =
            self.sensors.cart_counts(x[0], map.cart_zero_m).round() as i64 as i32;
        for i in 0..n {
            let c = self.sensors.link_counts(i, x[1 + i], map.link_zero_rad[i]);
            s.encoder[map.link_encoders[i]] = c.round() as i64 as i32;
        }
        s.adc = [2048; 8];
        s.adc[ADC_DUTY_MONITOR] = adc_code(duty);
        let i = self.plant.drive().current(duty, enabled, x[n + 1]);
        s.adc[ADC_CURRENT_SENSE] = adc_code(i / CURRENT_SENSE_FULL_SCALE_A);

        // Integrate to the next tick.
        if self.released {
            let h = self.cfg.period_us as f64 * 1e-6 / self.cfg.substeps as f64;
            for _ in 0..self.cfg.substeps {
                self.plant.step(duty, enabled, h);
            }
        } else {
            // Held by hand: the state stays at x0 (cannot fail: same length).
            let x0 = self.x0.clone();
            let _ = self.plant.set_state(&x0);
        }
        self.k += 1;
        self.stats.ticks += 1;
        s
    }
}

impl VirtualUnit {
    /// The idle count restarts: record the run that ended.
    fn end_idle_run(&mut self) {
        if self.idle_ticks > 0 {
            let i = (self.idle_ticks as usize).min(8) - 1;
            self.stats.idle_runs[i] += 1;
        }
        self.idle_ticks = 0;
    }
}

/// A signed fraction −1..1 as a 12-bit code around mid-scale 2048.
fn adc_code(f: f64) -> u16 {
    (2048.0 + 2047.0 * f.clamp(-1.0, 1.0)).round() as u16
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::Frame;

    fn unit() -> VirtualUnit {
        let rig = Rig::from_yaml_str(pendulum_model::rig::builtin::TRIPLE_TABLE2).unwrap();
        // Hanging at rest: a stable state, so nothing moves without a duty.
        let x0 = [
            0.0,
            -std::f64::consts::PI,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
        ];
        VirtualUnit::new(&rig, DriveChain::default(), UnitConfig::default(), &x0).unwrap()
    }

    fn cmd(seq: u32, answers: u32, duty: f32, fl: u8) -> Received {
        let mut c = CommandFrame {
            sequence: seq,
            answers_sample: answers,
            flags: fl,
            watchdog_ticks: 3,
            ..Default::default()
        };
        c.bldc[0] = crate::protocol::duty_to_code(duty).unwrap();
        Received {
            frame: Ok(Frame::Command(c)),
            at_us: 0,
        }
    }

    #[test]
    fn compact_link_options_are_granted_and_repeated_commands_count_once() {
        let mut u = unit();
        let o = LinkOptions {
            compact_samples: true,
            sample_encoders: 0x0F,
            sample_adcs: 0x40,
            compact_commands: true,
            repeat: 2,
        };
        let info = u.hello(
            &Hello {
                requested_period_us: 0,
                options: o,
            },
            0,
        );
        assert_eq!(info.options, o);
        let s = u.tick(&[], false);
        let Frame::CompactSample(c) = u.sample_frame(&s) else {
            panic!("compact")
        };
        assert_eq!(c.sample.encoder[..4], s.encoder[..4]);
        assert_eq!(c.sample.adc[6], s.adc[6]);
        // The same command twice (two copies): applied once, latency from the first copy.
        let mut a = cmd(1, 1, 0.3, flags::ARM);
        a.at_us = 300;
        let mut b = a.clone();
        b.at_us = 450;
        if let Ok(Frame::Command(c)) = b.frame {
            b.frame = Ok(Frame::CompactCommand(crate::protocol::compact_command(&c)));
        }
        let s = u.tick(&[a, b], false);
        assert!(s.status & status::ARMED != 0);
        assert_eq!(u.stats().commands_applied, 1);
        let l = u.latency().percentiles().unwrap();
        assert_eq!((l.count, l.max), (1, 300));
        // A HELLO of protocol 1.0 ends the options.
        u.hello(&Hello::default(), 0);
        assert!(matches!(u.sample_frame(&s), Frame::Sample(_)));
    }

    #[test]
    fn idle_runs_are_counted_as_the_watchdog_sees_them() {
        let mut u = unit();
        u.hello(&Hello::default(), 0);
        u.tick(&[], false); // before any command: not counted
        u.tick(&[cmd(1, 1, 0.0, flags::ARM)], false);
        u.tick(&[], false);
        u.tick(&[cmd(2, 2, 0.0, flags::ARM)], false); // a run of 1
        u.tick(&[], false);
        u.tick(&[], false);
        u.tick(&[], true); // the unit's own overrun ends the count: a run of 2
        u.tick(&[], false);
        u.tick(&[], false);
        u.tick(&[], false);
        u.tick(&[cmd(3, 9, 0.0, flags::ARM)], false); // a run of 3 (and a trip)
        let st = u.stats();
        assert_eq!(st.idle_runs, [1, 1, 1, 0, 0, 0, 0, 0]);
        assert_eq!(st.longest_idle_run, 3);
        assert_eq!(st.watchdog_trips, 1);
    }

    #[test]
    fn watchdog_trips_after_three_idle_ticks_and_latches_until_cleared() {
        let mut u = unit();
        u.hello(&Hello::default(), 0);
        let s = u.tick(&[], false);
        assert_eq!(s.sequence, 1);
        let s = u.tick(&[cmd(1, 1, 0.3, flags::ARM)], false);
        assert!(s.status & status::ARMED != 0);
        assert_eq!(s.adc[ADC_DUTY_MONITOR], adc_code(0.3f32 as f64));
        // Three ticks without a command: late, late, tripped at the third.
        let s1 = u.tick(&[], false);
        let s2 = u.tick(&[], false);
        assert!(s1.status & status::ARMED != 0 && s2.status & status::ARMED != 0);
        let s3 = u.tick(&[], false);
        assert!(s3.status & status::WATCHDOG_TRIPPED != 0);
        assert!(s3.status & status::ARMED == 0);
        assert_eq!(s3.adc[ADC_DUTY_MONITOR], 2048);
        assert_eq!(u.stats().watchdog_trips, 1);
        // New armed commands do not re-enable the outputs.
        for k in 0..10 {
            let s = u.tick(&[cmd(2 + k, 4 + k, 0.3, flags::ARM)], false);
            assert!(s.status & status::WATCHDOG_TRIPPED != 0);
            assert_eq!(s.adc[ADC_DUTY_MONITOR], 2048);
        }
        // A handshake does not clear it either.
        u.hello(&Hello::default(), 0);
        let s = u.tick(&[], false);
        assert!(s.status & status::WATCHDOG_TRIPPED != 0);
        // CLEAR_WATCHDOG does.
        let s = u.tick(
            &[cmd(20, 1, 0.2, flags::ARM | flags::CLEAR_WATCHDOG)],
            false,
        );
        assert_eq!(s.status & status::WATCHDOG_TRIPPED, 0);
        assert!(s.status & status::ARMED != 0);
        assert_eq!(u.stats().watchdog_trips, 1);
    }

    #[test]
    fn overrun_ticks_do_not_count_for_the_watchdog() {
        let mut u = unit();
        u.hello(&Hello::default(), 0);
        u.tick(&[], false);
        u.tick(&[cmd(1, 1, 0.3, flags::ARM)], false);
        for _ in 0..10 {
            let s = u.tick(&[], true);
            assert!(s.status & status::OVERRUN != 0);
            assert_eq!(s.status & status::WATCHDOG_TRIPPED, 0);
        }
        u.tick(&[], false);
        u.tick(&[], false);
        let s = u.tick(&[], false);
        assert!(s.status & status::WATCHDOG_TRIPPED != 0);
    }

    #[test]
    fn late_and_bad_commands_are_flagged() {
        let mut u = unit();
        u.hello(&Hello::default(), 0);
        u.tick(&[], false);
        let s = u.tick(&[cmd(1, 0, 0.0, flags::ARM)], false);
        assert!(s.status & status::LATE_COMMAND != 0);
        let bad = Received {
            frame: Err(DecodeError::Crc {
                stated: 1,
                computed: 2,
            }),
            at_us: 0,
        };
        let s = u.tick(&[bad, cmd(2, 2, 0.0, flags::ARM)], false);
        assert!(s.status & status::BAD_COMMAND != 0);
        assert_eq!(s.status & status::LATE_COMMAND, 0);
        assert_eq!(u.stats().corrupted_frames, 1);
        assert_eq!(s.last_command_sequence, 2);
    }

    #[test]
    fn positive_duty_moves_the_cart_forward() {
        let mut u = unit();
        u.hello(&Hello::default(), 0);
        let mut s = u.tick(&[], false);
        for k in 0..100 {
            s = u.tick(&[cmd(k + 1, s.sequence, 0.2, flags::ARM)], false);
        }
        let y = u.plant().state()[0];
        assert!(y > 0.005, "y = {y}");
        assert!(s.encoder[0] > 500, "{:?}", s.encoder);
    }
}
