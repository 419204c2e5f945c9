//! The virtual unit's run around [`VirtualUnit`]: real-time pacing of the ticks, the link's
//! framing (COBS byte stream or datagrams), byte corruption for fault tests, the handshake,
//! and the run's figures (tick lateness, overruns, the balance check, sample → command times).
//!
//! Sans-io and clock-free: the caller (the binary `pendulum-vunit`) reads its monotonic clock
//! and passes the time in \[ns\] from any origin. It calls [`Vunit::tick`] once the time
//! reaches [`Vunit::next_tick_ns`], hands what the link received to [`Vunit::on_bytes`] or
//! [`Vunit::on_datagram`], and puts what [`Vunit::flush`] gives it on the link.
//!
//! ## Timing
//!
//! Tick k is due at `t0 + k·Ts` on the caller's clock. A tick taken more than Ts/2 late is an
//! *overrun* (the unit's `STATUS_OVERRUN`; it does not count for the watchdog). After a stall
//! of more than 10 periods the schedule restarts one period after the late tick instead of
//! bursting through the missed ones. Frames received between two ticks are stamped on the
//! unit clock: the unit time of the last tick plus the caller's time since it.

use pendulum_model::SplitMix64;
use pendulum_runtime::stats::Histogram;

use crate::bridge::describe;
use crate::cobs;
use crate::protocol::{self, decode_datagram, DecodeError, Frame, StreamDecoder};
use crate::unit::{Received, VirtualUnit};

/// How frames are put on the link.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Framing {
    /// A byte stream (the USB CDC port, a pty): COBS blocks delimited by `0x00`.
    Stream,
    /// One frame per datagram (UDP).
    Datagram,
}

/// Settings of a virtual unit run.
#[derive(Debug, Clone, PartialEq)]
pub struct VunitConfig {
    /// Framing of the link.
    pub framing: Framing,
    /// Version byte of every frame sent (testing receivers against a future version).
    pub protocol_version: u8,
    /// Probability that a byte sent or received gets one bit flipped (fault tests), 0..=1.
    pub corrupt: f64,
    /// Seed of the corruption.
    pub seed: u64,
    /// End the run this long \[s\] of unit time after the plant was released.
    pub duration_s: Option<f64>,
}

impl Default for VunitConfig {
    fn default() -> Self {
        VunitConfig {
            framing: Framing::Stream,
            protocol_version: protocol::VERSION,
            corrupt: 0.0,
            seed: 1,
            duration_s: None,
        }
    }
}

/// One frame queued for the link: its bytes in the output buffer, and the sample it carries
/// (copies of one sample share it).
#[derive(Debug, Clone, Copy)]
struct Queued {
    start: usize,
    end: usize,
    sample: Option<u32>,
}

/// The balance check starts this long \[µs of unit time\] after the release.
const SETTLE_US: u64 = 5_000_000;

/// At most this many ticks-without-a-command runs of 3 or more are logged.
const IDLE_RUN_LOGS: u32 = 20;

/// The virtual unit with its pacing and link (see the module doc).
#[derive(Debug)]
pub struct Vunit {
    unit: VirtualUnit,
    cfg: VunitConfig,
    corrupter: Corrupter,
    decoder: StreamDecoder,
    decoded: Vec<Result<Frame, DecodeError>>,
    received: Vec<Received>,
    session: bool,
    next_tick_ns: i64,
    /// Unit time \[µs\] and caller's time \[ns\] of the last tick.
    last_tick: (u64, i64),
    out: Vec<u8>,
    queued: Vec<Queued>,
    raw: Vec<u8>,
    lateness: Histogram,
    overruns: u64,
    dropped: u64,
    /// Frames the corrupter touched: sent, and received (datagrams only: a stream's damaged
    /// bytes are counted by the unit as the frames they break).
    bad_out: u64,
    bad_in: u64,
    idle_logged: u32,
    released_at_us: Option<u64>,
    /// Largest |y| \[m\] and |θ_i| \[deg\] from 5 s after the release on.
    max_after_settle: Option<(f64, Vec<f64>)>,
    finished: bool,
}

impl Vunit {
    /// A run of `unit` whose first tick is due at `t0_ns` on the caller's clock.
    pub fn new(unit: VirtualUnit, cfg: VunitConfig, t0_ns: i64) -> Self {
        Vunit {
            corrupter: Corrupter::new(cfg.corrupt, cfg.seed),
            unit,
            cfg,
            decoder: StreamDecoder::new(),
            decoded: Vec::new(),
            received: Vec::new(),
            session: false,
            next_tick_ns: t0_ns,
            last_tick: (0, t0_ns),
            out: Vec::with_capacity(4 * protocol::MAX_BLOCK_LEN),
            queued: Vec::new(),
            raw: Vec::with_capacity(protocol::MAX_FRAME_LEN),
            lateness: Histogram::new(),
            overruns: 0,
            dropped: 0,
            bad_out: 0,
            bad_in: 0,
            idle_logged: 0,
            released_at_us: None,
            max_after_settle: None,
            finished: false,
        }
    }

    /// The unit.
    pub fn unit(&self) -> &VirtualUnit {
        &self.unit
    }

    /// When the next tick is due, on the caller's clock \[ns\].
    pub fn next_tick_ns(&self) -> i64 {
        self.next_tick_ns
    }

    /// Whether the run is over (`duration_s` of unit time after the release).
    pub fn finished(&self) -> bool {
        self.finished
    }

    /// Lateness of the ticks \[µs\].
    pub fn lateness(&self) -> &Histogram {
        &self.lateness
    }

    /// Ticks taken more than half a period late.
    pub fn overruns(&self) -> u64 {
        self.overruns
    }

    /// Samples none of whose copies the link took.
    pub fn dropped_samples(&self) -> u64 {
        self.dropped
    }

    /// Largest |y| \[m\] and |θ_i| \[deg\] from 5 s after the release, once there.
    pub fn max_after_settle(&self) -> Option<&(f64, Vec<f64>)> {
        self.max_after_settle.as_ref()
    }

    /// The unit clock at the caller's time `now_ns` \[µs\].
    fn unit_time_us(&self, now_ns: i64) -> u64 {
        self.last_tick.0 + (now_ns - self.last_tick.1).max(0) as u64 / 1000
    }

    /// Bytes read from a byte-stream link at `now_ns` (corrupted in place first, when asked).
    pub fn on_bytes(&mut self, bytes: &mut [u8], now_ns: i64) {
        self.corrupter.apply(bytes);
        let at = self.unit_time_us(now_ns);
        let mut decoded = std::mem::take(&mut self.decoded);
        self.decoder.push_with(bytes, |r| decoded.push(r));
        for r in decoded.drain(..) {
            match r {
                Ok(Frame::Hello(h)) => self.hello(&h, at),
                other => self.received.push(Received {
                    frame: other,
                    at_us: at,
                }),
            }
        }
        self.decoded = decoded;
    }

    /// One datagram received at `now_ns` (corrupted first, when asked). Returns whether it
    /// was a HELLO: its sender is the host from now on.
    pub fn on_datagram(&mut self, bytes: &mut [u8], now_ns: i64) -> bool {
        self.bad_in += self.corrupter.apply(bytes) as u64;
        let at = self.unit_time_us(now_ns);
        match decode_datagram(bytes) {
            Ok(Frame::Hello(h)) => {
                self.hello(&h, at);
                true
            }
            other => {
                self.received.push(Received {
                    frame: other,
                    at_us: at,
                });
                false
            }
        }
    }

    fn hello(&mut self, h: &protocol::Hello, at_us: u64) {
        let info = self.unit.hello(h, at_us);
        self.session = true;
        log::info!(
            "session {} opened, period {} us",
            self.unit.stats().sessions,
            info.period_us
        );
        self.received.clear();
        self.queue(&Frame::Info(info), None);
    }

    fn queue(&mut self, f: &Frame, sample: Option<u32>) {
        let start = self.out.len();
        match self.cfg.framing {
            Framing::Stream => {
                self.raw.clear();
                protocol::encode_versioned_into(self.cfg.protocol_version, f, &mut self.raw);
                cobs::encode_into(&self.raw, &mut self.out);
                self.out.push(0);
            }
            Framing::Datagram => {
                protocol::encode_versioned_into(self.cfg.protocol_version, f, &mut self.out)
            }
        }
        self.bad_out += self.corrupter.apply(&mut self.out[start..]) as u64;
        self.queued.push(Queued {
            start,
            end: self.out.len(),
            sample,
        });
    }

    /// Hands every queued frame to `send` (one call per frame: one datagram, or one COBS
    /// block of the stream), which returns whether the link took it. A sample none of whose
    /// copies was taken counts as dropped.
    pub fn flush(&mut self, mut send: impl FnMut(&[u8]) -> bool) {
        let mut group: Option<(u32, bool)> = None;
        for q in self.queued.drain(..) {
            let ok = send(&self.out[q.start..q.end]);
            if let Some(seq) = q.sample {
                group = match group {
                    Some((s, d)) if s == seq => Some((s, d || ok)),
                    g => {
                        if let Some((_, false)) = g {
                            self.dropped += 1;
                        }
                        Some((seq, ok))
                    }
                };
            }
        }
        if let Some((_, false)) = group {
            self.dropped += 1;
        }
        self.out.clear();
    }

    /// The tick due at [`next_tick_ns`](Self::next_tick_ns), taken at `now_ns`: applies what
    /// arrived, samples, integrates, queues the sample (as many copies as the session's
    /// link options say), and schedules the next tick.
    pub fn tick(&mut self, now_ns: i64) {
        let period_ns = self.unit.period_us() as i64 * 1000;
        let late_ns = (now_ns - self.next_tick_ns).max(0);
        self.lateness.record(late_ns as u64 / 1000);
        let overrun = late_ns > period_ns / 2;
        if overrun {
            self.overruns += 1;
        }
        let was_tripped = self.unit.tripped();
        let runs_before = self.unit.stats().idle_runs;
        let received = std::mem::take(&mut self.received);
        let sample = self.unit.tick(&received, overrun);
        self.received = received;
        self.received.clear();
        if self.unit.stats().idle_runs[2..] != runs_before[2..] && self.idle_logged < IDLE_RUN_LOGS
        {
            self.idle_logged += 1;
            log::info!(
                "a run of >= 3 ticks without a command ended at sample {} (this tick {} us late)",
                sample.sequence,
                late_ns / 1000
            );
        }
        self.last_tick = (sample.unit_time_us, now_ns);
        if self.unit.tripped() != was_tripped {
            log::info!(
                "watchdog {} at sample {} (unit time {:.6} s; last command {} applied at sample {}, {} us late for this tick)",
                if self.unit.tripped() {
                    "TRIPPED, outputs zero and latched"
                } else {
                    "cleared"
                },
                sample.sequence,
                sample.unit_time_us as f64 * 1e-6,
                sample.last_command_sequence,
                self.unit.last_applied_at(),
                late_ns / 1000
            );
        }
        if self.session {
            let f = self.unit.sample_frame(&sample);
            for _ in 0..self.unit.options().repeat.max(1) {
                self.queue(&f, Some(sample.sequence));
            }
        }
        self.next_tick_ns += period_ns;
        if now_ns > self.next_tick_ns + 10 * period_ns {
            self.next_tick_ns = now_ns + period_ns;
        }
        self.track_release(sample.sequence, sample.unit_time_us);
    }

    /// The release, the balance check from 5 s after it, and the end of the run.
    fn track_release(&mut self, sequence: u32, t_us: u64) {
        if self.unit.released() && self.released_at_us.is_none() {
            self.released_at_us = Some(t_us);
            log::info!("plant released at sample {sequence}");
        }
        let Some(r) = self.released_at_us else {
            return;
        };
        if t_us >= r + SETTLE_US {
            let x = self.unit.plant().state();
            let n = (x.len() - 3) / 2;
            let m = self.max_after_settle.get_or_insert((0.0, vec![0.0; n]));
            m.0 = m.0.max(x[0].abs());
            for i in 0..n {
                let deg = pendulum_model::wrap_deg(x[1 + i].to_degrees());
                m.1[i] = m.1[i].max(deg.abs());
            }
        }
        if let Some(d) = self.cfg.duration_s {
            if (t_us - r) as f64 * 1e-6 >= d - 1e-9 {
                self.finished = true;
            }
        }
    }

    /// The run's figures, one log line each: tick lateness, runs without a command, the
    /// counters with the sample → command times, the corruption, the balance check.
    pub fn log_summary(&self) {
        let u = &self.unit;
        let s = u.stats();
        log::info!("tick lateness {}", describe(&self.lateness));
        log::info!(
            "runs of ticks without a command (1, 2, .., 7, >=8 ticks): {:?}, longest {}",
            s.idle_runs,
            s.longest_idle_run
        );
        log::info!(
            "{} ticks, {} commands applied, {} late, {} corrupted and {} rejected frames, {} watchdog trips, {} overruns (worst {} us late), {} samples dropped, {} bytes corrupted, {} end-stop steps; sample->command {}",
            s.ticks,
            s.commands_applied,
            s.late_commands,
            s.corrupted_frames,
            s.rejected_frames,
            s.watchdog_trips,
            self.overruns,
            self.lateness.percentiles().map_or(0, |p| p.max),
            self.dropped,
            self.corrupter.corrupted,
            u.plant().end_stop_steps,
            describe(u.latency())
        );
        if self.cfg.corrupt > 0.0 {
            log::info!(
                "corrupted frames: {} sent{}",
                self.bad_out,
                if self.cfg.framing == Framing::Datagram {
                    format!(", {} received", self.bad_in)
                } else {
                    String::new()
                }
            );
        }
        if let Some((y, th)) = &self.max_after_settle {
            log::info!(
                "from 5 s after the release: max |y| {y:.4} m, max |theta| {} deg",
                th.iter()
                    .map(|t| format!("{t:.3}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        }
    }
}

/// A seeded byte corrupter for fault tests: flips one random bit of a byte with probability
/// `p` ([`SplitMix64`]).
#[derive(Debug, Clone)]
pub struct Corrupter {
    p: f64,
    rng: SplitMix64,
    /// Bytes corrupted so far.
    pub corrupted: u64,
}

impl Corrupter {
    /// Probability `p` per byte, seed `seed`.
    pub fn new(p: f64, seed: u64) -> Self {
        Corrupter {
            p,
            rng: SplitMix64::new(seed),
            corrupted: 0,
        }
    }

    /// Corrupts `data` in place; returns whether any byte was changed.
    pub fn apply(&mut self, data: &mut [u8]) -> bool {
        if self.p <= 0.0 {
            return false;
        }
        let mut hit = false;
        for b in data.iter_mut() {
            let r = self.rng.next_u64();
            if ((r >> 11) as f64) / ((1u64 << 53) as f64) < self.p {
                *b ^= 1 << (r & 7);
                self.corrupted += 1;
                hit = true;
            }
        }
        hit
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::DriveChain;
    use crate::protocol::{encode_stream, flags, status, CommandFrame, Hello};
    use crate::unit::UnitConfig;
    use pendulum_model::Rig;

    fn vunit(framing: Framing, duration_s: Option<f64>) -> Vunit {
        let rig = Rig::from_yaml_str(pendulum_model::rig::builtin::TRIPLE_TABLE2).unwrap();
        let mut x0 = vec![0.0; 9];
        x0[1] = -std::f64::consts::PI;
        let cfg = UnitConfig {
            hold_until_armed: true,
            ..UnitConfig::default()
        };
        let u = VirtualUnit::new(&rig, DriveChain::default(), cfg, &x0).unwrap();
        let cfg = VunitConfig {
            framing,
            duration_s,
            ..VunitConfig::default()
        };
        Vunit::new(u, cfg, 1_000_000)
    }

    fn frames(v: &mut Vunit) -> Vec<Vec<u8>> {
        let mut out = Vec::new();
        v.flush(|b| {
            out.push(b.to_vec());
            true
        });
        out
    }

    #[test]
    fn ticks_on_schedule_flag_overruns_and_restart_after_a_stall() {
        let mut v = vunit(Framing::Stream, None);
        assert_eq!(v.next_tick_ns(), 1_000_000);
        v.tick(1_000_000);
        assert_eq!(v.next_tick_ns(), 2_000_000);
        // 400 us late: on time enough; 600 us: an overrun.
        v.tick(2_400_000);
        v.tick(3_600_000);
        assert_eq!(v.overruns(), 1);
        assert_eq!(v.next_tick_ns(), 4_000_000);
        // Nothing is sent before a handshake.
        assert!(frames(&mut v).is_empty());
        // A 20 ms stall: the schedule restarts one period after the late tick.
        v.tick(24_000_000);
        assert_eq!(v.next_tick_ns(), 25_000_000);
        assert_eq!(v.lateness().percentiles().unwrap().max, 20_000);
    }

    #[test]
    fn handshake_then_one_sample_per_tick_and_commands_stamped_on_the_unit_clock() {
        let mut v = vunit(Framing::Stream, Some(1.0));
        v.on_bytes(&mut encode_stream(&Frame::Hello(Hello::default())), 500_000);
        let info = frames(&mut v);
        assert_eq!(info.len(), 1);
        let mut d = StreamDecoder::new();
        assert!(matches!(d.push(&info[0])[..], [Ok(Frame::Info(_))]));
        v.tick(1_000_000);
        let s = frames(&mut v);
        let Ok(Frame::Sample(s)) = d.push(&s[0])[0] else {
            panic!("a sample")
        };
        assert_eq!((s.sequence, s.unit_time_us), (1, 0));
        // An armed command 300 us after the tick answers sample 1: applied at the next tick,
        // the unit-measured latency 300 us.
        let mut c = CommandFrame {
            sequence: 1,
            answers_sample: 1,
            flags: flags::ARM,
            watchdog_ticks: 3,
            ..CommandFrame::default()
        };
        c.bldc[0] = 100;
        v.on_bytes(&mut encode_stream(&Frame::Command(c)), 1_300_000);
        v.tick(2_000_000);
        let Ok(Frame::Sample(s)) = d.push(&frames(&mut v)[0])[0] else {
            panic!("a sample")
        };
        assert!(s.status & status::ARMED != 0);
        assert_eq!(s.command_latency_us, 300);
        assert!(v.unit().released());
        // The run ends 1 s of unit time after the release.
        let mut t = 2_000_000;
        while !v.finished() {
            t += 1_000_000;
            v.tick(t);
        }
        assert_eq!(v.unit().stats().ticks, 1002);
    }

    #[test]
    fn datagrams_corrupted_on_the_way_are_counted_and_dropped_samples_too() {
        let mut v = vunit(Framing::Datagram, None);
        let mut hello = protocol::encode_datagram(&Frame::Hello(Hello {
            requested_period_us: 0,
            options: protocol::LinkOptions {
                repeat: 2,
                ..Default::default()
            },
        }));
        assert!(v.on_datagram(&mut hello, 0));
        frames(&mut v);
        v.tick(1_000_000);
        // Both copies of the sample refused: one sample dropped.
        let mut n = 0;
        v.flush(|_| {
            n += 1;
            false
        });
        assert_eq!((n, v.dropped_samples()), (2, 1));
        // One copy taken: delivered.
        v.tick(2_000_000);
        let mut first = true;
        v.flush(|_| std::mem::replace(&mut first, false));
        assert_eq!(v.dropped_samples(), 1);
        // Every byte flipped: the datagram is damaged, counted, and not a HELLO.
        v.corrupter = Corrupter::new(1.0, 7);
        let mut c = protocol::encode_datagram(&Frame::Command(CommandFrame::default()));
        assert!(!v.on_datagram(&mut c, 2_500_000));
        assert_eq!(v.bad_in, 1);
        v.tick(3_000_000);
        assert_eq!(v.unit().stats().corrupted_frames, 1);
    }
}
