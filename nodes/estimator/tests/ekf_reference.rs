//! The EKF against a reference implementation of the same filter (F, P, Q, R and update)
//! that linearises by central differences (`jacobian_fd`) and works on heap matrices. Both
//! run on one simulated sequence (the hanging Table 2 triple shaken by a 2–5 Hz, ±4 m/s² cart
//! sweep through the real encoder path, samples missed now and then).

use nalgebra::{DMatrix, DVector};
use pendulum_estimator::{Ekf, EkfConfig};
use pendulum_model::{CartPendulum, Rig};
use pendulum_msgs::io::ChannelMap;
use pendulum_msgs::{RcpCommand, Time};
use pendulum_sim::{SimConfig, Simulator};

/// The reference: the filter written directly on `DMatrix`, A by `jacobian_fd`.
struct Reference {
    model: CartPendulum,
    ts: f64,
    n: usize,
    z: DVector<f64>,
    p: DMatrix<f64>,
    q: DMatrix<f64>,
    r: DMatrix<f64>,
    full: Vec<f64>,
    next: Vec<f64>,
    initialised: bool,
}

impl Reference {
    fn new(rig: &Rig, cfg: &EkfConfig) -> Self {
        let model = CartPendulum::new(rig).unwrap();
        let n = model.n_links();
        let m = 2 * n + 2;
        let ts = cfg.ts;
        let mut q = DMatrix::zeros(m, m);
        for i in 0..=n {
            let s2 = if i == 0 {
                cfg.accel_noise.powi(2)
            } else {
                cfg.joint_accel_noise.powi(2)
            };
            let (pi, vi) = (i, n + 1 + i);
            q[(pi, pi)] = s2 * ts.powi(3) / 3.0;
            q[(pi, vi)] = s2 * ts.powi(2) / 2.0;
            q[(vi, pi)] = s2 * ts.powi(2) / 2.0;
            q[(vi, vi)] = s2 * ts;
        }
        let mut r = DMatrix::zeros(n + 1, n + 1);
        let var = |per_count: f64| per_count.powi(2) * (1.0 / 12.0 + cfg.extra_counts.powi(2));
        r[(0, 0)] = var(1.0 / rig.sensors.cart_counts_per_metre);
        for i in 0..n {
            r[(i + 1, i + 1)] =
                var(std::f64::consts::TAU / rig.sensors.link_counts_per_rev[i] as f64);
        }
        Reference {
            full: vec![0.0; model.state_dim()],
            next: vec![0.0; model.state_dim()],
            model,
            ts,
            n,
            z: DVector::zeros(m),
            p: DMatrix::identity(m, m),
            q,
            r,
            initialised: false,
        }
    }

    fn update(&mut self, meas: &[f64], u: f64, steps: u32) -> &DVector<f64> {
        let n = self.n;
        let m = 2 * n + 2;
        if !self.initialised {
            self.z.fill(0.0);
            for (i, &v) in meas.iter().enumerate().take(n + 1) {
                self.z[i] = v;
            }
            self.p = DMatrix::zeros(m, m);
            for i in 0..=n {
                self.p[(i, i)] = self.r[(i, i)];
                self.p[(n + 1 + i, n + 1 + i)] = 1.0;
            }
            self.initialised = true;
            return &self.z;
        }
        let ts = self.ts;
        for _ in 0..steps.max(1) {
            let mut x = DVector::zeros(m + 1);
            x.rows_mut(0, m).copy_from(&self.z);
            let a = match self.model.jacobian_fd(&x, u) {
                Ok((a, _)) => a.view((0, 0), (m, m)).into_owned(),
                Err(_) => DMatrix::zeros(m, m),
            };
            let f = DMatrix::identity(m, m) + &a * ts + &a * &a * (0.5 * ts * ts);
            self.full[..m].copy_from_slice(self.z.as_slice());
            self.full[m] = 0.0;
            if pendulum_model::rk4_step_into(&self.model, &self.full, u, ts, &mut self.next).is_ok()
                && self.next.iter().all(|v| v.is_finite())
            {
                self.z.copy_from_slice(&self.next[..m]);
            }
            self.p = &f * &self.p * f.transpose() + &self.q;
        }
        let s = self.p.view((0, 0), (n + 1, n + 1)).into_owned() + &self.r;
        let Some(s_inv) = s.try_inverse() else {
            return &self.z;
        };
        let pht = self.p.columns(0, n + 1).into_owned();
        let k = &pht * s_inv;
        let innovation = DVector::from_iterator(n + 1, (0..=n).map(|i| meas[i] - self.z[i]));
        self.z += &k * innovation;
        let kh_p = &k * self.p.rows(0, n + 1);
        self.p -= kh_p;
        self.p = (&self.p + self.p.transpose()) * 0.5;
        &self.z
    }
}

/// Over 6 s (6000 samples, every 997th missed so that two periods are bridged, 1 count of
/// encoder noise) the exact-Jacobian EKF stays within 1e-12 rad (m) of the reference in the
/// positions, 1e-10 rad/s (m/s) in the rates and 1e-9 relative in the covariance (measured:
/// 5.7e-15, 2.8e-12 and 6.0e-12, with rates up to 13.5 rad/s): the differences are the finite
/// differences' error (~1e-7 relative in A, scaled by Ts in F) and summation order, far
/// below what the filter resolves (position errors ~1e-4 rad).
#[test]
fn matches_the_finite_difference_implementation() {
    let rig = Rig::from_yaml_str(pendulum_model::rig::builtin::TRIPLE_TABLE2).unwrap();
    let map = ChannelMap::default();
    let mut x0 = vec![0.0; 9];
    x0[1] = -std::f64::consts::PI;
    let cfg = SimConfig {
        encoder_noise_counts: 1.0,
        ..SimConfig::default()
    };
    let mut sim = Simulator::new(&rig, cfg, &x0).unwrap();
    let ekf_cfg = EkfConfig::new(1e-3);
    let mut ekf = Ekf::new(&rig, ekf_cfg.clone()).unwrap();
    let mut reference = Reference::new(&rig, &ekf_cfg);
    let (mut dpos, mut drate, mut dcov, mut max_rate) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    let mut cmds: Vec<RcpCommand> = vec![];
    let (mut u_acting, mut steps) = (0.0, 1);
    for k in 0..6000u32 {
        let t = k as f64 * 1e-3;
        let out = sim.tick(&cmds, Time::from_secs_f64(t));
        let f = 2.0 + 0.5 * t;
        let u = 4.0 * (std::f64::consts::TAU * f * t).sin();
        let mut c = RcpCommand {
            sequence: k + 1,
            answers_sample: out.sample.sequence,
            flags: RcpCommand::FLAG_ARM,
            ..RcpCommand::default()
        };
        c.dac[map.accel_dac] = map.accel_to_volts(u);
        cmds = vec![c];
        if k % 997 == 996 {
            // A missed sample: the next update predicts over two periods.
            steps = 2;
            u_acting = map.volts_to_accel(cmds[0].dac[map.accel_dac]);
            continue;
        }
        let e = &out.sample.encoder;
        let mut meas = vec![e[map.cart_encoder] as f64 / rig.sensors.cart_counts_per_metre];
        for i in 0..3 {
            meas.push(
                e[map.link_encoders[i]] as f64 * std::f64::consts::TAU
                    / rig.sensors.link_counts_per_rev[i] as f64,
            );
        }
        let a = ekf.update(&meas, u_acting, steps).clone();
        let b = reference.update(&meas, u_acting, steps).clone();
        steps = 1;
        u_acting = map.volts_to_accel(cmds[0].dac[map.accel_dac]);
        for i in 0..4 {
            dpos = dpos.max((a[i] - b[i]).abs());
            drate = drate.max((a[4 + i] - b[4 + i]).abs());
            max_rate = max_rate.max(b[4 + i].abs());
        }
        let pb = &reference.p;
        dcov = dcov.max((ekf.covariance() - pb).amax() / pb.amax());
    }
    println!(
        "max |Δ| positions {dpos:.1e}, rates {drate:.1e} (max rate {max_rate:.1} rad/s), \
         covariance {dcov:.1e} relative"
    );
    assert!(max_rate > 3.0, "the links move: {max_rate}");
    assert!(dpos < 1e-12, "positions {dpos:e}");
    assert!(drate < 1e-10, "rates {drate:e}");
    assert!(dcov < 1e-9, "covariance {dcov:e}");
}
