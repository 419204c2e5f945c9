//! The rotary (Furuta) pendulum rig behind the simulated unit: the same tick
//! semantics as the cart simulator ([`crate::Simulator`]), with the motor
//! voltage taken from a PWM channel (signed duty × `pwm_full_scale_v`,
//! clamped to the rig's amplifier limit) and the arm and pendulum angles
//! sampled by quadrature encoders (the rig's counts/rev: 2000 and 1024 pulses
//! ×4 for `rotary-qube2`).
//!
//! State and coordinates: [`pendulum_model::rotary`] (`[θ, α, θ̇, α̇]`, α from
//! upright). The true state is published with names `arm`, `pendulum`.
//!
//! A *disturbance impulse* ([`RotarySimulator::kick`]) adds to the pendulum
//! rate at the next tick: a tap on the pendulum.

use pendulum_model::rotary::{RotaryPendulum, RotaryRig};
use pendulum_msgs::rotary_io::RotaryChannelMap;
use pendulum_msgs::{Header, JointState, RcpCommand, RcpSample, Time};

use pendulum_runtime::Report;

use crate::{
    check_timing, quantise, take_commands, SimError, SimStats, TickOutput, Watchdog,
    DEFAULT_WATCHDOG_TICKS,
};

/// Settings of the rotary simulation.
#[derive(Debug, Clone, PartialEq)]
pub struct RotarySimConfig {
    /// Sample rate [Hz], 1..=2000.
    pub rate_hz: f64,
    /// RK4 steps per tick, 1..=100.
    pub substeps: u32,
    /// Std of additive encoder noise [counts] (0: quantisation only).
    pub encoder_noise_counts: f64,
    /// Noise seed.
    pub seed: u64,
    /// Channel map.
    pub channels: RotaryChannelMap,
    /// `frame_id` of the samples.
    pub frame_id: String,
    /// The unit's command watchdog [ticks] (see [`crate::SimConfig::watchdog_ticks`]).
    pub watchdog_ticks: u32,
}

impl Default for RotarySimConfig {
    fn default() -> Self {
        RotarySimConfig {
            rate_hz: 1000.0,
            substeps: 4,
            encoder_noise_counts: 0.0,
            seed: 1,
            channels: RotaryChannelMap::default(),
            frame_id: "rotary_pendulum".into(),
            watchdog_ticks: DEFAULT_WATCHDOG_TICKS,
        }
    }
}

/// The simulated rotary rig and unit.
pub struct RotarySimulator {
    model: RotaryPendulum,
    cfg: RotarySimConfig,
    arm_cpr: f64,
    pend_cpr: f64,
    x: [f64; 4],
    k: u64,
    seq: u32,
    active: Option<RcpCommand>,
    enabled: bool,
    watchdog: Watchdog,
    stats: SimStats,
    rng: pendulum_model::SplitMix64,
    kick: f64,
}

/// Joint names of the true state.
pub const NAMES: [&str; 2] = ["arm", "pendulum"];

impl RotarySimulator {
    /// The configuration it runs with.
    pub fn config(&self) -> &RotarySimConfig {
        &self.cfg
    }

    /// Changes the encoder noise std \[counts\] from the next sample on (finite, ≥ 0).
    pub fn set_encoder_noise(&mut self, counts: f64) -> Result<(), SimError> {
        check_timing(self.cfg.rate_hz, self.cfg.substeps, counts)?;
        self.cfg.encoder_noise_counts = counts;
        Ok(())
    }

    /// A simulator of `rig` from state `x0 = [θ, α, θ̇, α̇]` at t = 0.
    pub fn new(rig: &RotaryRig, cfg: RotarySimConfig, x0: [f64; 4]) -> Result<Self, SimError> {
        let model = RotaryPendulum::new(rig).map_err(|e| SimError::Config(e.to_string()))?;
        cfg.channels.validate().map_err(SimError::Config)?;
        check_timing(cfg.rate_hz, cfg.substeps, cfg.encoder_noise_counts)?;
        if x0.iter().any(|v| !v.is_finite()) {
            return Err(SimError::Config(format!(
                "initial state {x0:?}: not finite"
            )));
        }
        Ok(RotarySimulator {
            arm_cpr: rig.sensors.arm_counts_per_rev as f64,
            pend_cpr: rig.sensors.pendulum_counts_per_rev as f64,
            rng: pendulum_model::SplitMix64::new(cfg.seed),
            watchdog: Watchdog::new(cfg.watchdog_ticks),
            model,
            cfg,
            x: x0,
            k: 0,
            seq: 0,
            active: None,
            enabled: true,
            stats: SimStats::default(),
            kick: 0.0,
        })
    }

    /// Sample period \[s\].
    pub fn period(&self) -> f64 {
        1.0 / self.cfg.rate_hz
    }

    /// Sim time of the next sample \[s\].
    pub fn time(&self) -> f64 {
        self.k as f64 * self.period()
    }

    /// The plant state now `[θ, α, θ̇, α̇]`.
    pub fn state(&self) -> &[f64; 4] {
        &self.x
    }

    /// Counters.
    pub fn stats(&self) -> &SimStats {
        &self.stats
    }

    /// Sequence number of the last sample (0 before the first).
    pub fn last_sequence(&self) -> u32 {
        self.seq
    }

    /// Adds `d_alpha_rate` [rad/s] to the pendulum rate at the next tick (a tap).
    pub fn kick(&mut self, d_alpha_rate: f64) {
        if d_alpha_rate.is_finite() {
            self.kick += d_alpha_rate;
        }
    }

    /// The motor voltage \[V\] applied now (0 unless the active command is armed).
    pub fn applied_voltage(&self) -> f64 {
        match &self.active {
            Some(c) if self.enabled && c.flags & RcpCommand::FLAG_ARM != 0 => {
                let v = self
                    .cfg
                    .channels
                    .duty_to_volts(c.pwm[self.cfg.channels.motor_pwm]);
                let lim = self.model.rig().motor.voltage_limit;
                v.clamp(-lim, lim)
            }
            _ => 0.0,
        }
    }

    /// One tick (the cart simulator's semantics): apply the newest valid command
    /// of `received`, sample at t_k, integrate to t_{k+1} with the voltage held.
    pub fn tick(&mut self, received: &[RcpCommand], stamp: Time) -> TickOutput {
        let (mut status, enabled) = take_commands(
            received,
            self.seq,
            &mut self.active,
            &mut self.stats,
            &mut self.watchdog,
        );
        self.enabled = enabled;
        let v = self.applied_voltage();
        if enabled
            && self
                .active
                .as_ref()
                .is_some_and(|c| c.flags & RcpCommand::FLAG_ARM != 0)
        {
            status |= RcpSample::STATUS_ARMED;
        }
        if self.kick != 0.0 {
            self.x[3] += self.kick;
            self.kick = 0.0;
        }
        let t = self.time();
        self.seq = self.seq.wrapping_add(1);
        let map = &self.cfg.channels;
        let mut sample = RcpSample {
            header: Header {
                stamp,
                frame_id: self.cfg.frame_id.clone(),
            },
            sequence: self.seq,
            unit_time_us: (self.k as f64 * 1e6 / self.cfg.rate_hz).round() as u64,
            status,
            last_command_sequence: self.active.as_ref().map_or(0, |c| c.sequence),
            ..RcpSample::default()
        };
        let noise = self.cfg.encoder_noise_counts;
        let tau = std::f64::consts::TAU;
        let arm = (self.x[0] - map.arm_zero_rad) * self.arm_cpr / tau;
        let pend = (self.x[1] - map.pendulum_zero_rad) * self.pend_cpr / tau;
        sample.encoder[map.arm_encoder] = quantise(&mut self.rng, arm, noise);
        sample.encoder[map.pendulum_encoder] = quantise(&mut self.rng, pend, noise);
        let true_state = JointState {
            header: sample.header.clone(),
            name: NAMES.iter().map(|s| s.to_string()).collect(),
            position: vec![self.x[0], self.x[1]],
            velocity: vec![self.x[2], self.x[3]],
            effort: vec![self.model.motor_torque(v, self.x[2])],
        };
        let h = self.period() / self.cfg.substeps as f64;
        for _ in 0..self.cfg.substeps {
            // Finite state and voltage (checked), so this cannot fail; keep the state if it did.
            if let Ok(next) = self.model.rk4_step(&self.x, v, h) {
                self.x = next;
            }
        }
        self.k += 1;
        self.stats.ticks += 1;
        TickOutput {
            sample,
            true_state,
            t,
        }
    }

    /// The counters as a `/diagnostics` report.
    pub fn report(&self, r: &mut Report) {
        crate::report_stats(&self.stats, self.time(), self.watchdog.latched(), r);
        r.value("motor_voltage_v", format!("{:.3}", self.applied_voltage()));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cmd(seq: u32, answers: u32, volts: f64) -> RcpCommand {
        let mut c = RcpCommand {
            sequence: seq,
            answers_sample: answers,
            flags: RcpCommand::FLAG_ARM,
            ..RcpCommand::default()
        };
        c.pwm[0] = RotaryChannelMap::default().volts_to_duty(volts);
        c
    }

    /// Encoders: hanging at rest reads 0 counts on both; a quarter turn of the
    /// arm reads 2000 counts (8000/rev), the pendulum at upright −2048 (4096/rev).
    #[test]
    fn encoders_are_quantised_in_quadrature_counts() {
        let rig = RotaryRig::qube2();
        let pi = std::f64::consts::PI;
        let mut s =
            RotarySimulator::new(&rig, RotarySimConfig::default(), [0.0, pi, 0.0, 0.0]).unwrap();
        let o = s.tick(&[], Time::default());
        assert_eq!(o.sample.encoder[0], 0);
        assert_eq!(o.sample.encoder[1], 0);
        let mut s =
            RotarySimulator::new(&rig, RotarySimConfig::default(), [pi / 2.0, 0.0, 0.0, 0.0])
                .unwrap();
        let o = s.tick(&[], Time::default());
        assert_eq!(o.sample.encoder[0], 2000);
        assert_eq!(o.sample.encoder[1], -2048);
        assert_eq!(o.true_state.name, vec!["arm", "pendulum"]);
    }

    /// The voltage of an armed command on the PWM channel drives the arm, from
    /// the next tick; a disarmed or bad command does not; the rig's voltage
    /// limit clamps.
    #[test]
    fn pwm_drives_the_motor_from_the_next_tick() {
        let rig = RotaryRig::qube2();
        let pi = std::f64::consts::PI;
        let mut s =
            RotarySimulator::new(&rig, RotarySimConfig::default(), [0.0, pi, 0.0, 0.0]).unwrap();
        s.tick(&[], Time::default());
        assert_eq!(s.applied_voltage(), 0.0);
        s.tick(&[cmd(1, 1, 6.0)], Time::default());
        assert!((s.applied_voltage() - 6.0).abs() < 1e-6);
        assert!(s.state()[2] > 0.0, "arm accelerates positive");
        let mut bad = cmd(2, 2, 0.0);
        bad.pwm[0] = 1.5;
        s.tick(&[bad], Time::default());
        assert_eq!(s.stats().bad_commands, 1);
        assert!(
            (s.applied_voltage() - 6.0).abs() < 1e-6,
            "last good stays applied"
        );
        let mut off = cmd(3, 3, 5.0);
        off.flags = 0;
        s.tick(&[off], Time::default());
        assert_eq!(s.applied_voltage(), 0.0);
        let mut cfg = RotarySimConfig::default();
        cfg.channels.pwm_full_scale_v = 24.0;
        let mut s = RotarySimulator::new(&rig, cfg, [0.0; 4]).unwrap();
        let mut c = cmd(1, 0, 0.0);
        c.pwm[0] = 1.0;
        s.tick(&[c], Time::default());
        assert_eq!(s.applied_voltage(), rig.motor.voltage_limit);
    }

    #[test]
    fn kick_and_bad_config() {
        let rig = RotaryRig::qube2();
        let mut s = RotarySimulator::new(&rig, RotarySimConfig::default(), [0.0; 4]).unwrap();
        s.kick(0.5);
        let _ = s.tick(&[], Time::default());
        let o = s.tick(&[], Time::default());
        assert!(
            o.true_state.velocity[1] > 0.4,
            "{:?}",
            o.true_state.velocity
        );
        let cfg = RotarySimConfig {
            rate_hz: 3000.0,
            ..RotarySimConfig::default()
        };
        assert!(RotarySimulator::new(&rig, cfg, [0.0; 4]).is_err());
        assert!(RotarySimulator::new(&rig, RotarySimConfig::default(), [f64::NAN; 4]).is_err());
    }
}
