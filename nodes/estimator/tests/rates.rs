//! The estimator's rates against the simulator's true rates, through the real encoder path
//! (quantised counts in `RcpSample`s), with the pendulum hanging and the cart driven by a
//! chirp-like acceleration so that every joint moves (tens of degrees, several rad/s).

use pendulum_estimator::{Estimator, EstimatorConfig, FilterKind};
use pendulum_model::Rig;
use pendulum_msgs::io::ChannelMap;
use pendulum_msgs::{RcpCommand, Time};
use pendulum_sim::{SimConfig, Simulator};

fn rig() -> Rig {
    Rig::from_yaml_str(pendulum_model::rig::builtin::TRIPLE_TABLE2).unwrap()
}

fn accel_command(seq: u32, answers: u32, u: f64) -> RcpCommand {
    let map = ChannelMap::default();
    let mut c = RcpCommand {
        sequence: seq,
        answers_sample: answers,
        flags: RcpCommand::FLAG_ARM,
        ..RcpCommand::default()
    };
    c.dac[map.accel_dac] = map.accel_to_volts(u);
    c
}

/// Runs 6 s and returns (rms position error, rms rate error, max |rate|) per joint, after the
/// first second (observer start-up).
fn run(noise_counts: f64, bandwidth_hz: f64) -> Vec<(f64, f64, f64)> {
    run_with(noise_counts, bandwidth_hz, FilterKind::Kinematic)
}

fn run_with(noise_counts: f64, bandwidth_hz: f64, filter: FilterKind) -> Vec<(f64, f64, f64)> {
    let rig = rig();
    let mut x0 = vec![0.0; 9];
    x0[1] = -std::f64::consts::PI; // hanging
    let cfg = SimConfig {
        encoder_noise_counts: noise_counts,
        ..SimConfig::default()
    };
    let mut sim = Simulator::new(&rig, cfg, &x0).unwrap();
    let mut est = Estimator::new(
        &rig,
        ChannelMap::default(),
        &EstimatorConfig {
            bandwidth_hz,
            filter,
            ..EstimatorConfig::default()
        },
    )
    .unwrap();
    let mut sums = [(0.0, 0.0, 0.0f64); 4];
    let mut count = 0.0;
    let mut cmds = vec![];
    for k in 0..6000u32 {
        let t = k as f64 * 1e-3;
        let out = sim.tick(&cmds, Time::from_secs_f64(t));
        let js = est.step(&out.sample);
        if t >= 1.0 {
            for (j, sum) in sums.iter_mut().enumerate() {
                let ep = js.position[j] - out.true_state.position[j];
                let ev = js.velocity[j] - out.true_state.velocity[j];
                sum.0 += ep * ep;
                sum.1 += ev * ev;
                sum.2 = sum.2.max(out.true_state.velocity[j].abs());
            }
            count += 1.0;
        }
        // 2..5 Hz sweep of ±4 m/s², keeping the cart within ±0.1 m.
        let f = 2.0 + 0.5 * t;
        let u = 4.0 * (std::f64::consts::TAU * f * t).sin();
        cmds = vec![accel_command(k + 1, out.sample.sequence, u)];
        est.command(&cmds[0]);
    }
    sums.iter()
        .map(|&(p, v, m)| ((p / count).sqrt(), (v / count).sqrt(), m))
        .collect()
}

#[test]
fn rates_track_the_true_rates() {
    let r = run(0.0, 30.0);
    for (j, (ep, ev, vmax)) in r.iter().enumerate() {
        eprintln!(
            "joint {j}: rms position error {ep:.2e}, rms rate error {ev:.2e}, max |rate| {vmax:.2}"
        );
    }
    // The joints really move.
    assert!(r[1].2 > 1.0 && r[2].2 > 1.0 && r[3].2 > 1.0, "{r:?}");
    // Bounds about 1.5x the measured values (see the crate doc for the figures).
    // Measured at 30 Hz: cart 1.9e-5 m / 0.015 m/s; links 1.6-2.4e-4 rad / 0.080-0.149 rad/s
    // (about 1 % of the peak rates).
    assert!(r[0].0 < 3e-5 && r[0].1 < 0.025, "cart {:?}", r[0]);
    for (j, &(ep, ev, _)) in r.iter().enumerate().skip(1) {
        assert!(ep < 4e-4, "theta{j} position error {ep}");
        assert!(ev < 0.22, "theta{j} rate error {ev}");
    }
}

#[test]
fn noise_raises_the_error_gracefully() {
    let clean = run(0.0, 30.0);
    let noisy = run(2.0, 30.0);
    for j in 1..4 {
        assert!(noisy[j].1 > clean[j].1, "noise should cost something");
        eprintln!(
            "theta{j}: rms rate error {:.3} with 2-count noise",
            noisy[j].1
        );
        assert!(
            noisy[j].1 < 0.75,
            "theta{j}: rms rate error {} with 2-count noise",
            noisy[j].1
        );
    }
}

#[test]
fn the_model_based_filter_beats_the_kinematic_observers() {
    let kin = run_with(0.0, 30.0, FilterKind::Kinematic);
    let ekf = run_with(0.0, 30.0, FilterKind::Ekf);
    for j in 0..4 {
        eprintln!(
            "joint {j}: rms rate error kinematic {:.2e}, ekf {:.2e}; position {:.2e} / {:.2e}",
            kin[j].1, ekf[j].1, kin[j].0, ekf[j].0
        );
    }
    // Measured: 0.029 rad/s on each link (kinematic 0.080 / 0.149 / 0.120), cart 0.007 m/s
    // (0.015); the model is exact here (plant = model), see the balance tests for mismatch.
    for j in 1..4 {
        assert!(
            ekf[j].1 < 0.5 * kin[j].1,
            "joint {j}: {} vs {}",
            ekf[j].1,
            kin[j].1
        );
        assert!(ekf[j].1 < 0.045, "joint {j}: {}", ekf[j].1);
    }
}
