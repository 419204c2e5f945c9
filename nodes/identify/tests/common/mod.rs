//! Test data: the simulator library plays the rig (quantised, noisy encoders, commands applied
//! one tick after the sample they answer, as the unit does), driven like the exciter node.
#![allow(dead_code)]

use pendulum_identify::{Experiment, Multisine, MultisineSpec};
use pendulum_model::{LinkParams, Rig};
use pendulum_msgs::io::ChannelMap;
use pendulum_msgs::{RcpCommand, RcpSample, Time};
use pendulum_sim::{initial_state, SimConfig, Simulator};

/// Samples and commands of one run of `rig` from angles `theta0` [rad] for `secs` seconds, the
/// cart acceleration commanded as `u(t)` (t the time at which the command takes effect).
pub fn run(
    rig: &Rig,
    theta0: &[f64],
    secs: f64,
    noise_counts: f64,
    seed: u64,
    u: &dyn Fn(f64) -> f64,
) -> (Vec<RcpSample>, Vec<RcpCommand>) {
    run_with_drive(rig, theta0, secs, noise_counts, seed, u, 0.0)
}

/// [`run`] with a drive that does not follow the command exactly: the cart acceleration the
/// simulator applies is the command through a first-order lag of `lag_s` seconds (0: ideal),
/// while the recorded commands carry the commanded value (as on a rig with a velocity loop).
pub fn run_with_drive(
    rig: &Rig,
    theta0: &[f64],
    secs: f64,
    noise_counts: f64,
    seed: u64,
    u: &dyn Fn(f64) -> f64,
    lag_s: f64,
) -> (Vec<RcpSample>, Vec<RcpCommand>) {
    let n = rig.links.len();
    let cfg = SimConfig {
        encoder_noise_counts: noise_counts,
        seed,
        channels: ChannelMap::for_links(n),
        ..SimConfig::default()
    };
    let model = pendulum_model::CartPendulum::new(rig).unwrap();
    let x0 = initial_state(&model, theta0, 0.0).unwrap();
    let mut sim = Simulator::new(rig, cfg, &x0).unwrap();
    let map = ChannelMap::for_links(n);
    let dt = sim.period();
    let mut samples = Vec::new();
    let mut commands = Vec::new();
    let mut pending: Vec<RcpCommand> = Vec::new();
    let k_end = (secs / dt).round() as usize;
    let mut actual = 0.0;
    for k in 0..k_end {
        let out = sim.tick(&pending, Time::default());
        pending.clear();
        // The answer to sample k acts over [t_{k+1}, t_{k+2}): its midpoint value.
        let t_apply = (k as f64 + 1.5) * dt;
        let mut c = RcpCommand {
            sequence: k as u32 + 1,
            answers_sample: out.sample.sequence,
            flags: RcpCommand::FLAG_ARM,
            ..RcpCommand::default()
        };
        let uc = u(t_apply);
        c.dac[map.accel_dac] = map.accel_to_volts(uc);
        commands.push(c.clone());
        if lag_s > 0.0 {
            actual += (uc - actual) * (1.0 - (-dt / lag_s).exp());
            c.dac[map.accel_dac] = map.accel_to_volts(actual);
        }
        pending.push(c);
        samples.push(out.sample);
    }
    (samples, commands)
}

/// An experiment from a run with a lagging drive (see [`run_with_drive`]).
#[allow(clippy::too_many_arguments)]
pub fn experiment_with_drive(
    name: &str,
    rig: &Rig,
    theta0: &[f64],
    secs: f64,
    noise_counts: f64,
    seed: u64,
    u: &dyn Fn(f64) -> f64,
    lag_s: f64,
) -> Experiment {
    let (s, c) = run_with_drive(rig, theta0, secs, noise_counts, seed, u, lag_s);
    Experiment::from_samples(
        name,
        &s,
        &c,
        &ChannelMap::for_links(rig.links.len()),
        &rig.sensors,
    )
    .unwrap()
}

/// An experiment from such a run.
pub fn experiment(
    name: &str,
    rig: &Rig,
    theta0: &[f64],
    secs: f64,
    noise_counts: f64,
    seed: u64,
    u: &dyn Fn(f64) -> f64,
) -> Experiment {
    let (s, c) = run(rig, theta0, secs, noise_counts, seed, u);
    Experiment::from_samples(
        name,
        &s,
        &c,
        &ChannelMap::for_links(rig.links.len()),
        &rig.sensors,
    )
    .unwrap()
}

/// The multisine the tests use (8 s, 0.3–4 Hz, |y| ≤ 0.3 m, |ẏ| ≤ 1.5 m/s, |u| ≤ 8 m/s²).
pub fn multisine(secs: f64) -> Multisine {
    Multisine::new(MultisineSpec {
        duration_s: secs,
        f_min_hz: 0.3,
        f_max_hz: 4.0,
        components: 10,
        ramp_s: 0.8,
        max_position_m: 0.3,
        max_velocity_m_s: 1.5,
        max_accel_m_s2: 8.0,
    })
    .unwrap()
}

/// Every physical parameter of every link (length, mass, centre of mass, inertia, friction)
/// off by ±`f` (signs alternating by link and field, deterministic).
pub fn off_by(rig: &Rig, f: f64) -> Rig {
    let mut r = rig.clone();
    r.name = format!("{}-off", rig.name);
    let mut s = 1.0;
    let mut next = || {
        s = -s;
        1.0 + f * s
    };
    for l in &mut r.links {
        *l = LinkParams {
            length: l.length * next(),
            mass: l.mass * next(),
            com: l.com * next(),
            inertia: l.inertia * next(),
            friction: l.friction * next(),
        };
    }
    r
}

/// Writes `samples` (and `commands` when given) to a new MCAP file under the temp directory,
/// on the topics of namespace `cart_pendulum`, and returns its path.
pub fn write_bag(
    name: &str,
    samples: &[RcpSample],
    commands: Option<&[RcpCommand]>,
) -> std::path::PathBuf {
    use pendulum_recorder::BagWriter;
    let path = std::env::temp_dir().join(format!(
        "pendulum-identify-{}-{name}.mcap",
        std::process::id()
    ));
    let _ = std::fs::remove_file(&path);
    let mut w = BagWriter::create(&path).unwrap();
    let cs = w
        .add_topic::<RcpSample>("/cart_pendulum/rcp/sample", "")
        .unwrap();
    let cc = commands.map(|_| {
        w.add_topic::<RcpCommand>("/cart_pendulum/rcp/command", "")
            .unwrap()
    });
    for (k, s) in samples.iter().enumerate() {
        let t = 1_000_000 * k as u64 + 1;
        w.write_message(cs, s.sequence, t, t, s).unwrap();
        if let (Some(cc), Some(c)) = (cc, commands) {
            w.write_message(cc, c[k].sequence, t + 500, t + 500, &c[k])
                .unwrap();
        }
    }
    w.finish().unwrap();
    path
}
