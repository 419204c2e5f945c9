//! The ROS 2 loop's three libraries in one process, in lockstep, no DDS: the
//! simulated unit (`pendulum_sim::rotary`, quantised encoders, PWM, the command
//! applied at the next tick), the estimator (`pendulum_estimator::rotary`,
//! kinematic observers) and the controller — exactly the nodes' logic.

use pendulum_deadbeat::config::{BalanceMode, DeadbeatConfig};
use pendulum_deadbeat::{ControlMode, DeadbeatController};
use pendulum_estimator::rotary::RotaryEstimator;
use pendulum_estimator::EstimatorConfig;
use pendulum_model::rotary::RotaryRig;
use pendulum_model::wrap_pi;
use pendulum_msgs::rotary_io::RotaryChannelMap;
use pendulum_msgs::{RcpCommand, Time};
use pendulum_sim::rotary::{RotarySimConfig, RotarySimulator};

pub struct LoopRun {
    pub t: Vec<f64>,
    pub x: Vec<[f64; 4]>,
    pub mode: Vec<ControlMode>,
    pub v: Vec<f64>,
    pub stats: pendulum_deadbeat::controller::ControllerStats,
}

pub fn run_loop(
    cfg: DeadbeatConfig,
    bandwidth_hz: f64,
    x0: [f64; 4],
    seconds: f64,
    balance_from_start: bool,
    events: &[(f64, Event)],
    use_truth: bool,
) -> LoopRun {
    run_loop_with_plant(
        cfg,
        bandwidth_hz,
        x0,
        seconds,
        balance_from_start,
        events,
        use_truth,
        RotaryRig::qube2(),
    )
}

/// As [`run_loop`] with a simulated plant that differs from the controller's rig file.
#[allow(clippy::too_many_arguments)]
pub fn run_loop_with_plant(
    cfg: DeadbeatConfig,
    bandwidth_hz: f64,
    x0: [f64; 4],
    seconds: f64,
    balance_from_start: bool,
    events: &[(f64, Event)],
    use_truth: bool,
    plant: RotaryRig,
) -> LoopRun {
    let rig = RotaryRig::qube2();
    let map = RotaryChannelMap::default();
    let mut sim = RotarySimulator::new(&plant, RotarySimConfig::default(), x0).unwrap();
    let ecfg = EstimatorConfig {
        bandwidth_hz,
        ..EstimatorConfig::default()
    };
    let mut est = RotaryEstimator::new(&rig, map.clone(), &ecfg).unwrap();
    let mut ctl = DeadbeatController::new(&rig, cfg).unwrap();
    if balance_from_start {
        ctl.start_balancing();
    }
    let mut r = LoopRun {
        t: vec![],
        x: vec![],
        mode: vec![],
        v: vec![],
        stats: Default::default(),
    };
    let mut pending: Vec<RcpCommand> = vec![];
    let steps = (seconds * 1000.0).round() as usize;
    let mut ev = 0;
    for k in 0..steps {
        let t = k as f64 * 1e-3;
        while ev < events.len() && events[ev].0 <= t + 1e-9 {
            match events[ev].1 {
                Event::Kick(v) => sim.kick(v),
                Event::Setpoint(s) => ctl.set_arm_setpoint(s).unwrap(),
            }
            ev += 1;
        }
        r.t.push(t);
        r.x.push(*sim.state());
        let out = sim.tick(&pending, Time::from_secs_f64(t));
        let js = if use_truth {
            let mut j = out.true_state.clone();
            j.effort.clear();
            j
        } else {
            est.step(&out.sample)
        };
        let o = ctl.step(&js, t).unwrap();
        r.mode.push(o.mode);
        r.v.push(o.voltage);
        let mut c = RcpCommand {
            sequence: k as u32 + 1,
            answers_sample: out.sample.sequence,
            flags: RcpCommand::FLAG_ARM,
            ..RcpCommand::default()
        };
        c.pwm[map.motor_pwm] = map.volts_to_duty(o.voltage);
        pending = vec![c];
    }
    r.stats = ctl.stats().clone();
    r
}

#[derive(Debug, Clone, Copy)]
pub enum Event {
    Kick(f64),
    Setpoint(f64),
}

fn max_abs(v: impl Iterator<Item = f64>) -> f64 {
    v.fold(0.0f64, |m, x| m.max(x.abs()))
}

/// Balancing, a tap of 0.5 rad/s on the pendulum at 1 s, an arm step of
/// 0.5 rad at 3 s; deadbeat and LQ, through the estimator (30 Hz), and — for
/// reference — with the true state measured. Reported figures; asserted:
/// the deadbeat through the estimator keeps max(|α|, |θ|) over [1.9 s, 3 s)
/// (after the episode) under 15 % of the tap's peak |α|, and the arm within
/// 0.02 rad of the step after 1 s; no fall, no solve failure, one episode per
/// event (no noise-triggered ones).
#[test]
fn the_ros_loop_in_one_process() {
    for balance in [BalanceMode::Deadbeat, BalanceMode::Lq] {
        for truth in [false, true] {
            let cfg = DeadbeatConfig {
                balance,
                ..DeadbeatConfig::default()
            };
            let r = run_loop(
                cfg,
                30.0,
                [0.0; 4],
                6.0,
                true,
                &[(1.0, Event::Kick(0.5)), (3.0, Event::Setpoint(0.5))],
                truth,
            );
            let peak = max_abs(r.x[1000..3000].iter().map(|x| x[1]));
            let resid = max_abs(
                r.x[1900..3000]
                    .iter()
                    .map(|x| wrap_pi(x[1]).abs().max(x[0].abs())),
            );
            let alpha_resid = max_abs(r.x[1900..3000].iter().map(|x| wrap_pi(x[1])));
            let step_resid = max_abs(r.x[4000..6000].iter().map(|x| x[0] - 0.5));
            let vmax = max_abs(r.v.iter().copied());
            println!(
                "{balance:?}, {}: tap peak |alpha| {peak:.4} rad; over [1.9, 3) s max(|alpha|,|theta|) {resid:.2e} rad \
                 ({:.1} % of the peak; |alpha| alone {alpha_resid:.2e}); arm step: max |theta - 0.5| over [4, 6) s \
                 {step_resid:.2e} rad; |V| <= {vmax:.2} V; {:?}",
                if truth { "true state" } else { "estimator" },
                100.0 * resid / peak,
                r.stats
            );
            if balance == BalanceMode::Deadbeat && !truth {
                assert!(resid < 0.15 * peak, "{resid} of {peak}");
                assert!(step_resid < 0.02, "{step_resid}");
                assert_eq!(r.stats.falls, 0);
                assert_eq!(r.stats.failures, 0);
                assert_eq!(r.stats.episodes, 3, "start, tap, step");
            }
        }
    }
}

/// Swing-up from hanging and the catch through the whole loop (estimator and
/// observer): caught, held (|α| < 0.02 rad over the last 2 s of 7 s).
#[test]
fn swing_up_through_the_loop() {
    let r = run_loop(
        DeadbeatConfig::default(),
        30.0,
        [0.0, std::f64::consts::PI, 0.0, 0.0],
        7.0,
        false,
        &[],
        false,
    );
    let catch = r
        .mode
        .iter()
        .position(|m| *m != ControlMode::SwingUp)
        .map(|k| r.t[k]);
    let tail = max_abs(r.x[5000..].iter().map(|x| wrap_pi(x[1])));
    println!(
        "loop swing-up: caught at {catch:?} s, last 2 s max |alpha| {tail:.2e} rad; {:?}",
        r.stats
    );
    assert!(catch.is_some_and(|t| t < 5.0));
    assert_eq!(r.stats.falls, 0);
    assert!(tail < 0.02);
}

/// Model error: the simulated plant differs from the controller's rig file —
/// the course file's pendulum damping (10×), or ±10 % pendulum mass and arm
/// inertia. Balancing with the tap and the step through the whole loop;
/// reported, and asserted only not to fall.
#[test]
fn model_error_is_tolerated() {
    let mut cases: Vec<(&str, RotaryRig)> = vec![];
    let mut r = RotaryRig::qube2();
    r.pendulum.damping = 5e-4;
    cases.push(("D_p = 5e-4 (course file)", r));
    for f in [0.9, 1.1] {
        let mut r = RotaryRig::qube2();
        r.pendulum.mass *= f;
        r.pendulum.inertia *= f;
        r.arm.inertia *= f;
        cases.push((
            if f < 1.0 {
                "pendulum mass, inertias -10 %"
            } else {
                "pendulum mass, inertias +10 %"
            },
            r,
        ));
    }
    for (name, plant) in cases {
        for balance in [BalanceMode::Deadbeat, BalanceMode::Lq] {
            let lr = run_loop_with_plant(
                DeadbeatConfig {
                    balance,
                    ..DeadbeatConfig::default()
                },
                30.0,
                [0.0; 4],
                6.0,
                true,
                &[(1.0, Event::Kick(0.5)), (3.0, Event::Setpoint(0.5))],
                false,
                plant.clone(),
            );
            let peak = max_abs(lr.x[1000..3000].iter().map(|x| x[1]));
            let resid = max_abs(
                lr.x[1900..3000]
                    .iter()
                    .map(|x| wrap_pi(x[1]).abs().max(x[0].abs())),
            );
            let step_resid = max_abs(lr.x[4000..6000].iter().map(|x| x[0] - 0.5));
            println!(
            "model error {name}, {balance:?}: tap peak {peak:.4} rad, residual over [1.9, 3) s {resid:.2e} rad ({:.1} %), \
             arm step residual over [4, 6) s {step_resid:.2e} rad; {:?}",
            100.0 * resid / peak,
            lr.stats
        );
            assert_eq!(lr.stats.falls, 0, "{name}");
        }
    }
}
