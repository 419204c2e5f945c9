//! The controller in lockstep with the nonlinear rotary model (issue 6, "on
//! the nonlinear simulated rig"), one process, no DDS: the true state is
//! measured (the default config then uses only its angles: rates from the
//! controller's observer),
//! 1 kHz unit tick, the voltage held over each tick and applied one tick
//! after its sample (as the unit does), RK4 with 10 substeps.
use pendulum_deadbeat::config::{BalanceMode, DeadbeatConfig};
use pendulum_deadbeat::{ControlMode, DeadbeatController};
use pendulum_model::{RotaryPendulum, RotaryRig};
use pendulum_msgs::JointState;

/// One unit tick is 1 ms; the plant is integrated with RK4 at 10 substeps per
/// tick with the voltage held (ZOH), as the simulator does.
pub struct Run {
    pub t: Vec<f64>,
    pub x: Vec<[f64; 4]>,
    pub v: Vec<f64>,
    pub mode: Vec<ControlMode>,
}

pub fn rig() -> RotaryRig {
    RotaryRig::qube2()
}

pub fn js(x: &[f64; 4]) -> JointState {
    JointState {
        name: vec!["arm".into(), "pendulum".into()],
        position: vec![x[0], x[1]],
        velocity: vec![x[2], x[3]],
        ..JointState::default()
    }
}

pub fn run(
    ctl: &mut DeadbeatController,
    x0: [f64; 4],
    seconds: f64,
    mut event: impl FnMut(f64, &mut DeadbeatController, &mut [f64; 4]),
) -> Run {
    let m = RotaryPendulum::new(&rig()).unwrap();
    let tick = 1e-3;
    let mut x = x0;
    let mut r = Run {
        t: vec![],
        x: vec![],
        v: vec![],
        mode: vec![],
    };
    let steps = (seconds / tick).round() as usize;
    // The unit's semantics: the command answering the sample of tick k is
    // applied from tick k+1 (the controller is configured with one tick of
    // actuation delay and predicts over it).
    let delay = ctl.config().actuation_delay_ticks as usize;
    let mut queue: std::collections::VecDeque<f64> = std::iter::repeat_n(0.0, delay).collect();
    for k in 0..steps {
        let t = k as f64 * tick;
        event(t, ctl, &mut x);
        let out = ctl.step(&js(&x), t).unwrap();
        queue.push_back(out.voltage);
        let applied = queue.pop_front().unwrap();
        r.t.push(t);
        r.x.push(x);
        r.v.push(applied);
        r.mode.push(out.mode);
        for _ in 0..10 {
            x = m.rk4_step(&x, applied, tick / 10.0).unwrap();
        }
    }
    r
}

fn max_abs(v: impl Iterator<Item = f64>) -> f64 {
    v.fold(0.0f64, |m, x| m.max(x.abs()))
}

fn first_sample_after(r: &Run, t0: f64) -> usize {
    r.t.iter()
        .zip(&r.mode)
        .position(|(t, m)| *t >= t0 && matches!(m, ControlMode::Deadbeat { .. }))
        .expect("no deadbeat episode")
}

/// Balance at upright, then an impulse on the pendulum (α̇ += 0.5 rad/s) at
/// t = 1 s. The controller starts an episode at its next sample; from N·T
/// after that on, every 1 ms tick (50 per deadbeat sample: between samples
/// too) has |α| and |θ| below 3 % of the transient's peak |α|.
#[test]
fn disturbance_settles_in_about_n_samples() {
    for balance in [BalanceMode::Deadbeat, BalanceMode::Lq] {
        let cfg = DeadbeatConfig {
            balance,
            ..DeadbeatConfig::default()
        };
        let (n, period) = (cfg.horizon, cfg.period_s);
        let mut ctl = DeadbeatController::new(&rig(), cfg).unwrap();
        ctl.start_balancing();
        let r = run(&mut ctl, [0.0; 4], 4.0, |t, _, x| {
            if (t - 1.0).abs() < 1e-9 {
                x[3] += 0.5;
            }
        });
        let k_imp = 1000;
        let peak = max_abs(r.x[k_imp..].iter().map(|x| x[1]));
        // Settling: the last tick at which |α| or |θ| exceeds 3 % of the peak.
        let last_big = (k_imp..r.t.len())
            .rev()
            .find(|&k| r.x[k][1].abs().max(r.x[k][0].abs()) > 0.03 * peak)
            .unwrap();
        let settle = r.t[last_big] - 1.0;
        let vmax = max_abs(r.v[k_imp..].iter().copied());
        println!(
            "{balance:?}: impulse 0.5 rad/s -> peak |alpha| {peak:.4} rad, |V| <= {vmax:.2} V, \
             within 3 % of the peak after {settle:.3} s (N*T = {:.3} s); {:?}",
            n as f64 * period,
            ctl.stats()
        );
        if balance == BalanceMode::Deadbeat {
            let k0 = first_sample_after(&r, 1.0);
            let k_settled = k0 + (n as f64 * period / 1e-3).round() as usize;
            let resid = max_abs(r.x[k_settled..].iter().map(|x| x[1].abs().max(x[0].abs())));
            println!(
                "deadbeat: episode from t = {:.3} s; max(|alpha|, |theta|) for t >= start + N*T: \
                 {resid:.2e} rad = {:.2} % of the peak",
                r.t[k0],
                100.0 * resid / peak
            );
            assert!(resid < 0.03 * peak, "residual {resid:e} of peak {peak}");
            assert!(
                settle <= n as f64 * period + 2.0 * period,
                "settled after {settle} s"
            );
            assert_eq!(ctl.stats().failures, 0);
        } else {
            assert!(settle < 3.0, "LQ did not settle: {settle}");
        }
    }
}

/// An arm set-point step of 0.5 rad while balancing: the deadbeat takes it
/// at its next sample; N·T later the arm is within 3 % of the step, and at
/// the end (6 s later) within 1e-6 rad — no steady-state error (the small
/// residual of the nonlinearity decays on the pre-stabilising poles).
#[test]
fn arm_follows_a_step_without_steady_state_error() {
    let cfg = DeadbeatConfig::default();
    let (n, period) = (cfg.horizon, cfg.period_s);
    let mut ctl = DeadbeatController::new(&rig(), cfg).unwrap();
    ctl.start_balancing();
    let r = run(&mut ctl, [0.0; 4], 6.5, |t, c, _| {
        if (t - 0.5).abs() < 1e-9 {
            c.set_arm_setpoint(0.5).unwrap();
        }
    });
    let k0 = first_sample_after(&r, 0.5);
    let k_settled = k0 + (n as f64 * period / 1e-3).round() as usize;
    let after = max_abs(r.x[k_settled..].iter().map(|x| x[0] - 0.5));
    let alpha_after = max_abs(r.x[k_settled..].iter().map(|x| x[1]));
    let overshoot = r.x.iter().map(|x| x[0]).fold(f64::MIN, f64::max) - 0.5;
    let last = r.x.last().unwrap();
    let steady = (last[0] - 0.5).abs();
    println!(
        "arm step 0.5 rad: max |theta - 0.5| for t >= start + N*T: {after:.2e} rad, |alpha| {alpha_after:.2e}; \
         overshoot {overshoot:.3} rad; final error {steady:.2e} rad; |V| <= {:.2} V",
        max_abs(r.v.iter().copied())
    );
    assert!(after < 0.03 * 0.5, "{after}");
    assert!(steady < 1e-6, "steady-state error {steady:e}");
    assert!(alpha_after < 0.01);
}

/// From hanging at rest: the energy swing-up brings the pendulum up, the
/// deadbeat catches it and holds it: no fall, and over the last 3 s of 8 s
/// |α| < 0.01 rad and the arm within 0.05 rad of its set-point 0.
#[test]
fn swing_up_from_hanging_is_caught_and_held() {
    let cfg = DeadbeatConfig::default();
    let mut ctl = DeadbeatController::new(&rig(), cfg).unwrap();
    let r = run(
        &mut ctl,
        [0.0, std::f64::consts::PI, 0.0, 0.0],
        8.0,
        |_, _, _| {},
    );
    let catch = r
        .mode
        .iter()
        .position(|m| *m != ControlMode::SwingUp)
        .map(|k| r.t[k])
        .expect("never caught");
    let tail = &r.x[5000..];
    let alpha = max_abs(tail.iter().map(|x| pendulum_model::wrap_pi(x[1])));
    let arm = max_abs(tail.iter().map(|x| x[0]));
    let arm_travel = max_abs(r.x.iter().map(|x| x[0]));
    println!(
        "swing-up: caught at t = {catch:.3} s; last 3 s: max |alpha| {alpha:.2e} rad, max |theta| {arm:.2e} rad; \
         arm travel {arm_travel:.2} rad; {:?}",
        ctl.stats()
    );
    assert!(catch < 5.0);
    assert_eq!(ctl.stats().falls, 0);
    assert!(alpha < 0.01 && arm < 0.05);
}

/// Bad joint states are errors, not panics, and leave the controller usable.
#[test]
fn bad_joint_states_are_errors() {
    let mut ctl = DeadbeatController::new(&rig(), DeadbeatConfig::default()).unwrap();
    let mut j = js(&[0.0, 0.1, 0.0, 0.0]);
    j.position[1] = f64::NAN;
    assert!(ctl.step(&j, 0.0).is_err());
    let mut j = js(&[0.0; 4]);
    j.name[0] = "cart".into();
    assert!(ctl.step(&j, 0.0).is_err());
    let mut j = js(&[0.0; 4]);
    j.velocity.pop();
    assert!(ctl.step(&j, 0.0).is_err());
    assert!(ctl.step(&js(&[0.0; 4]), f64::NAN).is_err());
    assert!(ctl.set_arm_setpoint(f64::INFINITY).is_err());
    assert!(ctl
        .step(&js(&[0.0, 3.0, 0.0, 0.0]), 0.0)
        .unwrap()
        .voltage
        .is_finite());
}

/// The delay matters: without the prediction (delay 0 configured) on the
/// delayed plant, the disturbance response leaves a larger residual. Reported,
/// and the compensated one must be better.
#[test]
fn delay_compensation_is_needed() {
    let mut res = vec![];
    for comp in [true, false] {
        let cfg = DeadbeatConfig::default();
        let mut ctl = DeadbeatController::new(&rig(), cfg.clone()).unwrap();
        ctl.start_balancing();
        let m = RotaryPendulum::new(&rig()).unwrap();
        let mut uncomp = DeadbeatController::new(
            &rig(),
            DeadbeatConfig {
                actuation_delay_ticks: 0,
                ..cfg.clone()
            },
        )
        .unwrap();
        uncomp.start_balancing();
        let mut x = [0.0, 0.05, 0.0, 0.0];
        let mut pending = 0.0;
        let mut worst: f64 = 0.0;
        for k in 0..3000 {
            let t = k as f64 * 1e-3;
            let v = if comp {
                ctl.step(&js(&x), t).unwrap().voltage
            } else {
                uncomp.step(&js(&x), t).unwrap().voltage
            };
            let applied = pending;
            pending = v;
            if t >= cfg.horizon as f64 * cfg.period_s {
                worst = worst.max(x[1].abs().max(x[0].abs()));
            }
            for _ in 0..10 {
                x = m.rk4_step(&x, applied, 1e-4).unwrap();
            }
        }
        res.push(worst);
    }
    println!(
        "alpha0 = 0.05 rad, 1 tick delay: residual after N*T {:.2e} rad with prediction, {:.2e} without",
        res[0], res[1]
    );
    assert!(res[0] < res[1]);
}
