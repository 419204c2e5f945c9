//! The whole balance loop in one process, in lockstep: simulator (nonlinear model, RK4,
//! quantised encoders, one-sample command delay) → estimator → LQ controller → simulator. The
//! same libraries the DDS nodes run.

use pendulum_controller::{command, LqBalance, LqConfig, SampleIndex};
use pendulum_estimator::{Estimator, EstimatorConfig, FilterKind};
use pendulum_model::Rig;
use pendulum_msgs::io::ChannelMap;
use pendulum_msgs::Time;
use pendulum_sim::{SimConfig, Simulator};

struct Run {
    rms_u_after_5s: f64,
    max_y_after_5s: f64,
    max_theta_deg_after_5s: [f64; 3],
    final_state: Vec<f64>,
    max_u: f64,
    late: u64,
}

fn run(theta1_deg: f64, noise: f64, mass_scale: f64) -> Run {
    run_with(theta1_deg, noise, mass_scale, FilterKind::Kinematic)
}

fn run_with(theta1_deg: f64, noise: f64, mass_scale: f64, filter: FilterKind) -> Run {
    let rig = Rig::from_yaml_str(pendulum_model::rig::builtin::TRIPLE_TABLE2).unwrap();
    // The plant may differ from the model the controller is designed on.
    let mut plant = rig.clone();
    plant.links[2].mass *= mass_scale;
    let map = ChannelMap::default();
    let mut x0 = vec![0.0; 9];
    x0[1] = theta1_deg.to_radians();
    let cfg = SimConfig {
        encoder_noise_counts: noise,
        ..SimConfig::default()
    };
    let mut sim = Simulator::new(&plant, cfg, &x0).unwrap();
    let ecfg = EstimatorConfig {
        filter,
        ..EstimatorConfig::default()
    };
    let mut est = Estimator::new(&rig, map.clone(), &ecfg).unwrap();
    let mut ctrl = LqBalance::new(&rig, LqConfig::upright(3)).unwrap();
    let mut index = SampleIndex::new(16);
    let mut cmds = vec![];
    let mut u_after_5s = (0.0f64, 0usize);
    let mut r = Run {
        rms_u_after_5s: 0.0,
        max_y_after_5s: 0.0,
        max_theta_deg_after_5s: [0.0; 3],
        final_state: vec![],
        max_u: 0.0,
        late: 0,
    };
    for k in 0..20_000u32 {
        let t = sim.time();
        let out = sim.tick(&cmds, Time::from_secs_f64(t));
        index.insert(out.sample.header.stamp, out.sample.sequence);
        let js = est.step(&out.sample);
        let u = ctrl.step(&js).unwrap();
        assert!(u.armed, "fault at t = {t}: {:?}", ctrl.fault());
        r.max_u = r.max_u.max(u.u.abs());
        let answers = index.lookup(js.header.stamp).unwrap();
        cmds = vec![command(&map, u, k + 1, answers, &js.header)];
        est.command(&cmds[0]);
        if t >= 5.0 {
            u_after_5s.0 += u.u * u.u;
            u_after_5s.1 += 1;
            let p = &out.true_state.position;
            r.max_y_after_5s = r.max_y_after_5s.max(p[0].abs());
            for i in 0..3 {
                r.max_theta_deg_after_5s[i] =
                    r.max_theta_deg_after_5s[i].max(p[1 + i].abs().to_degrees());
            }
        }
    }
    r.rms_u_after_5s = (u_after_5s.0 / u_after_5s.1.max(1) as f64).sqrt();
    r.final_state = sim.state().to_vec();
    r.late = sim.stats().late_commands;
    r
}

#[test]
// Measured (10 000 counts/rev, 30 Hz observer, default weights): max |y| after 5 s 0.028 m, max
// |θ| after 5 s 0.34 / 0.24 / 0.04 deg, max |u| 11.5 m/s²; with 1 count of encoder noise and
// +5 % on m3 in the plant: 0.026 m and 0.49 / 0.37 / 0.07 deg.
fn balances_from_a_5_degree_start() {
    let r = run(5.0, 0.0, 1.0);
    eprintln!(
        "5 deg: max |y| after 5 s {:.4} m, max |theta| after 5 s {:?} deg, max |u| {:.2}, final {:?}",
        r.max_y_after_5s, r.max_theta_deg_after_5s, r.max_u, r.final_state
    );
    assert_eq!(r.late, 0, "lockstep answers every sample");
    assert!(r.max_y_after_5s < 0.05, "{}", r.max_y_after_5s);
    assert!(r.max_theta_deg_after_5s.iter().all(|&a| a < 1.0));
    // Back at the rail centre at the end (20 s); what motion is left is the quantisation-driven
    // dither of a few cm/s (measured: |ẏ| 0.043 m/s, |θ̇1| 0.27 rad/s).
    assert!(r.final_state[0].abs() < 0.01, "{:?}", r.final_state);
    assert!(r.final_state[4].abs() < 0.1, "{:?}", r.final_state);
}

#[test]
fn balances_with_encoder_noise_and_a_heavier_top_link() {
    let r = run(5.0, 1.0, 1.05);
    eprintln!(
        "noise 1 count, m3 +5 %: max |y| after 5 s {:.4} m, max |theta| after 5 s {:?} deg",
        r.max_y_after_5s, r.max_theta_deg_after_5s
    );
    assert!(r.max_y_after_5s < 0.05);
    assert!(r.max_theta_deg_after_5s.iter().all(|&a| a < 1.0));
}

#[test]
fn a_larger_start_falls_and_disarms_instead_of_hitting_the_end_stops() {
    let rig = Rig::from_yaml_str(pendulum_model::rig::builtin::TRIPLE_TABLE2).unwrap();
    let map = ChannelMap::default();
    let mut x0 = vec![0.0; 9];
    x0[1] = 40f64.to_radians();
    let mut sim = Simulator::new(&rig, SimConfig::default(), &x0).unwrap();
    let mut est = Estimator::new(&rig, map.clone(), &EstimatorConfig::default()).unwrap();
    let mut ctrl = LqBalance::new(&rig, LqConfig::upright(3)).unwrap();
    let mut cmds = vec![];
    for k in 0..3000u32 {
        let out = sim.tick(&cmds, Time::from_secs_f64(sim.time()));
        let js = est.step(&out.sample);
        let u = ctrl.step(&js).unwrap();
        cmds = vec![command(&map, u, k + 1, out.sample.sequence, &js.header)];
    }
    assert!(ctrl.fault().is_some());
    assert_eq!(sim.applied_acceleration(), 0.0);
}

// Measured: rms u after 5 s 3.4 m/s² (kinematic) and 3.3 m/s² (EKF); with the true state fed
// back it is 0.00. The dither is the quantisation of the positions (0.63 mrad per count),
// which at rest is a slowly varying error no filter removes, fed back through K (|K| ≈ 700
// on θ3); the EKF's better rates do not change it.
#[test]
fn the_model_based_estimator_balances_too() {
    let kin = run_with(5.0, 0.0, 1.0, FilterKind::Kinematic);
    let ekf = run_with(5.0, 0.0, 1.0, FilterKind::Ekf);
    let ekf_off = run_with(5.0, 1.0, 1.05, FilterKind::Ekf);
    for (name, r) in [
        ("kinematic", &kin),
        ("ekf", &ekf),
        ("ekf, noise 1, m3 +5 %", &ekf_off),
    ] {
        eprintln!(
            "{name}: rms u after 5 s {:.2} m/s², max |y| {:.4} m, max |theta| {:?} deg",
            r.rms_u_after_5s, r.max_y_after_5s, r.max_theta_deg_after_5s
        );
    }
    assert!(ekf.max_theta_deg_after_5s.iter().all(|&a| a < 1.0));
    assert!(ekf_off.max_theta_deg_after_5s.iter().all(|&a| a < 1.0));
    assert!(ekf_off.max_y_after_5s < 0.05);
}
