//! The simulated unit's tick semantics: commands applied at the next tick, late and bad
//! commands counted, the last good command kept, outputs only while armed, encoder counts.

use pendulum_model::Rig;
use pendulum_msgs::io::ChannelMap;
use pendulum_msgs::{RcpCommand, RcpSample, Time};
use pendulum_sim::{validate_command, CommandError, SimConfig, Simulator};

fn rig() -> Rig {
    Rig::from_yaml_str(pendulum_model::rig::builtin::TRIPLE_TABLE2).unwrap()
}

fn hanging() -> Vec<f64> {
    let mut x = vec![0.0; 9];
    x[1] = -std::f64::consts::PI;
    x
}

fn cmd(seq: u32, answers: u32, u: f64, armed: bool) -> RcpCommand {
    let map = ChannelMap::default();
    let mut c = RcpCommand {
        sequence: seq,
        answers_sample: answers,
        flags: if armed { RcpCommand::FLAG_ARM } else { 0 },
        ..RcpCommand::default()
    };
    c.dac[map.accel_dac] = map.accel_to_volts(u);
    c
}

#[test]
fn hanging_rig_reads_zero_counts_and_stays_put() {
    let mut sim = Simulator::new(&rig(), SimConfig::default(), &hanging()).unwrap();
    for _ in 0..100 {
        let out = sim.tick(&[], Time::default());
        assert_eq!(&out.sample.encoder[..4], &[0, 0, 0, 0]);
    }
    assert_eq!(sim.last_sequence(), 100);
}

#[test]
fn counts_follow_positions_through_the_channel_map() {
    let mut x = hanging();
    x[0] = 0.1234; // m
    x[1] = -std::f64::consts::PI + 0.5; // rad from hanging
    x[3] = -0.25;
    let mut sim = Simulator::new(&rig(), SimConfig::default(), &x).unwrap();
    let out = sim.tick(&[], Time::default());
    assert_eq!(out.sample.encoder[0], 12340); // 100 000 counts/m
    assert_eq!(
        out.sample.encoder[1],
        (0.5 * 10000.0 / std::f64::consts::TAU).round() as i32
    );
    assert_eq!(out.sample.encoder[2], 0);
    assert_eq!(
        out.sample.encoder[3],
        (-0.25 * 10000.0 / std::f64::consts::TAU).round() as i32
    );
    assert_eq!(out.true_state.position[0], 0.1234);
}

#[test]
fn a_command_is_applied_at_the_next_tick_and_late_ones_are_counted() {
    let mut sim = Simulator::new(&rig(), SimConfig::default(), &hanging()).unwrap();
    let s1 = sim.tick(&[], Time::default()).sample;
    assert_eq!(s1.last_command_sequence, 0);
    assert_eq!(
        sim.stats().late_commands,
        0,
        "nothing is owed before the first sample"
    );
    // Answer sample 1: applied at tick 2.
    let s2 = sim
        .tick(&[cmd(1, s1.sequence, 1.5, true)], Time::default())
        .sample;
    assert_eq!(s2.last_command_sequence, 1);
    assert_eq!(s2.status & RcpSample::STATUS_LATE_COMMAND, 0);
    assert_ne!(s2.status & RcpSample::STATUS_ARMED, 0);
    assert_eq!(sim.applied_acceleration(), 1.5);
    // No answer to sample 2: late, and command 1 stays applied.
    let s3 = sim.tick(&[], Time::default()).sample;
    assert_ne!(s3.status & RcpSample::STATUS_LATE_COMMAND, 0);
    assert_eq!(s3.last_command_sequence, 1);
    assert_eq!(sim.applied_acceleration(), 1.5);
    // An answer to an older sample is applied but still late.
    let s4 = sim.tick(&[cmd(2, 2, 6.0, true)], Time::default()).sample;
    assert_ne!(s4.status & RcpSample::STATUS_LATE_COMMAND, 0);
    assert_eq!(sim.applied_acceleration(), 6.0);
    assert_eq!(sim.stats().late_commands, 2);
    assert_eq!(sim.stats().commands_applied, 2);
}

#[test]
fn bad_commands_are_rejected_counted_and_the_last_good_one_stays() {
    let mut sim = Simulator::new(&rig(), SimConfig::default(), &hanging()).unwrap();
    let s = sim.tick(&[], Time::default()).sample;
    let s = sim
        .tick(&[cmd(1, s.sequence, 3.0, true)], Time::default())
        .sample;
    let mut nan = cmd(2, s.sequence, 0.0, true);
    nan.dac[0] = f32::NAN;
    let mut absurd = cmd(3, s.sequence, 0.0, true);
    absurd.pwm[4] = 1e9;
    let s = sim.tick(&[nan, absurd], Time::default()).sample;
    assert_ne!(s.status & RcpSample::STATUS_BAD_COMMAND, 0);
    assert_eq!(s.last_command_sequence, 1);
    assert_eq!(sim.applied_acceleration(), 3.0);
    assert_eq!(sim.stats().bad_commands, 2);
    let reason = sim.stats().last_bad_reason.clone().unwrap();
    assert!(
        reason.contains("command 3") && reason.contains("pwm[4]"),
        "{reason}"
    );
    // Diagnostics carry the counts.
    let mut d = pendulum_runtime::Report::default();
    sim.report(&mut d);
    let kv: Vec<_> = d
        .values
        .iter()
        .map(|k| (k.key.as_str(), k.value.as_str()))
        .collect();
    assert!(kv.contains(&("bad_commands", "2")), "{kv:?}");
}

#[test]
fn command_ranges() {
    let ok = cmd(1, 1, 30.0, true);
    validate_command(&ok).unwrap();
    let mut c = ok.clone();
    c.dac[1] = -10.5;
    assert!(matches!(
        validate_command(&c),
        Err(CommandError::OutOfRange {
            field: "dac",
            index: 1,
            ..
        })
    ));
    let mut c = ok.clone();
    c.frequency_hz[0] = -1.0;
    assert!(validate_command(&c).is_err());
    let mut c = ok;
    c.bldc[1] = f32::INFINITY;
    assert!(matches!(
        validate_command(&c),
        Err(CommandError::NotFinite { field: "bldc", .. })
    ));
}

#[test]
fn unarmed_commands_apply_no_acceleration() {
    let mut sim = Simulator::new(&rig(), SimConfig::default(), &hanging()).unwrap();
    let s = sim.tick(&[], Time::default()).sample;
    let s = sim
        .tick(&[cmd(1, s.sequence, 5.0, false)], Time::default())
        .sample;
    assert_eq!(s.status & RcpSample::STATUS_ARMED, 0);
    assert_eq!(sim.applied_acceleration(), 0.0);
    for _ in 0..100 {
        sim.tick(&[], Time::default());
    }
    assert_eq!(sim.state()[0], 0.0, "the cart did not move");
}

#[test]
fn constant_acceleration_moves_the_cart_as_half_a_t_squared() {
    let mut sim = Simulator::new(&rig(), SimConfig::default(), &hanging()).unwrap();
    let mut cmds = vec![];
    for k in 0..1001u32 {
        let s = sim.tick(&cmds, Time::default()).sample;
        cmds = vec![cmd(k + 1, s.sequence, 0.4, true)];
    }
    // The first command is applied at tick 1 (t = 1 ms); 1000 ticks of u follow, u being
    // 0.4 m/s² as the f32 DAC value carries it.
    let (t, u) = (1.0, sim.applied_acceleration());
    assert!((u - 0.4).abs() < 1e-7);
    assert!(
        (sim.state()[0] - 0.5 * u * t * t).abs() < 1e-12,
        "{}",
        sim.state()[0]
    );
    assert!((sim.state()[4] - u * t).abs() < 1e-12);
}

#[test]
fn noise_is_seeded() {
    let run = |seed| {
        let cfg = SimConfig {
            encoder_noise_counts: 3.0,
            seed,
            ..SimConfig::default()
        };
        let mut sim = Simulator::new(&rig(), cfg, &hanging()).unwrap();
        (0..200)
            .map(|_| sim.tick(&[], Time::default()).sample.encoder)
            .collect::<Vec<_>>()
    };
    assert_eq!(run(5), run(5));
    assert_ne!(run(5), run(6));
    let a = run(5);
    let spread = a.iter().map(|e| e[1].abs()).max().unwrap();
    assert!((3..=20).contains(&spread), "{spread}");
}

#[test]
fn bad_configuration_is_an_error() {
    let r = rig();
    for cfg in [
        SimConfig {
            rate_hz: 5000.0,
            ..SimConfig::default()
        },
        SimConfig {
            substeps: 0,
            ..SimConfig::default()
        },
        SimConfig {
            encoder_noise_counts: f64::NAN,
            ..SimConfig::default()
        },
    ] {
        assert!(Simulator::new(&r, cfg, &hanging()).is_err());
    }
    assert!(Simulator::new(&r, SimConfig::default(), &[0.0; 5]).is_err());
    let mut x = hanging();
    x[2] = f64::NAN;
    assert!(Simulator::new(&r, SimConfig::default(), &x).is_err());
}

#[test]
fn the_watchdog_latches_the_outputs_off_until_a_command_clears_it() {
    let cfg = SimConfig {
        watchdog_ticks: 5,
        ..SimConfig::default()
    };
    let mut sim = Simulator::new(&rig(), cfg, &hanging()).unwrap();
    // Before any command the watchdog does not count.
    for _ in 0..20 {
        let s = sim.tick(&[], Time::default()).sample;
        assert_eq!(s.status & RcpSample::STATUS_WATCHDOG_TRIPPED, 0);
    }
    let seq = sim.last_sequence();
    sim.tick(&[cmd(1, seq, 2.0, true)], Time::default());
    assert!((sim.applied_acceleration() - 2.0).abs() < 1e-6);
    // Four silent ticks hold the command (late), the fifth trips the watchdog.
    for _ in 0..4 {
        let s = sim.tick(&[], Time::default()).sample;
        assert_eq!(s.status & RcpSample::STATUS_WATCHDOG_TRIPPED, 0);
        assert!((sim.applied_acceleration() - 2.0).abs() < 1e-6);
    }
    let s = sim.tick(&[], Time::default()).sample;
    assert_ne!(s.status & RcpSample::STATUS_WATCHDOG_TRIPPED, 0);
    assert_eq!(s.status & RcpSample::STATUS_ARMED, 0);
    assert_eq!(sim.applied_acceleration(), 0.0);
    assert_eq!(sim.stats().watchdog_trips, 1);
    // A restarted controller's armed commands do not re-enable the outputs ...
    for k in 0..10 {
        let seq = sim.last_sequence();
        let s = sim
            .tick(&[cmd(10 + k, seq, 2.0, true)], Time::default())
            .sample;
        assert_ne!(s.status & RcpSample::STATUS_WATCHDOG_TRIPPED, 0);
        assert_eq!(sim.applied_acceleration(), 0.0);
    }
    // ... until one clears the watchdog (the controller does so on a start).
    let seq = sim.last_sequence();
    let mut clear = cmd(30, seq, 2.0, true);
    clear.flags |= RcpCommand::FLAG_CLEAR_WATCHDOG;
    let s = sim.tick(&[clear], Time::default()).sample;
    assert_eq!(s.status & RcpSample::STATUS_WATCHDOG_TRIPPED, 0);
    assert_ne!(s.status & RcpSample::STATUS_ARMED, 0);
    assert!((sim.applied_acceleration() - 2.0).abs() < 1e-6);
    assert_eq!(sim.stats().watchdog_trips, 1);
}

/// The simulator's ROS parameters: timing read-only, the encoder noise settable while it
/// runs and in force from the next sample (a rig at rest reads exactly 0 counts without noise,
/// and not with 5 counts of it); bad values refused with the reason, nothing changed.
#[test]
fn parameters_show_the_timing_and_change_the_noise() {
    use pendulum_runtime::{Node, ParamValue};
    use pendulum_sim::{Pacing, Plant, SimNode, SimNodeConfig};
    let sim = Simulator::new(&rig(), SimConfig::default(), &hanging()).unwrap();
    let mut node = SimNode::new(
        Plant::Cart(Box::new(sim)),
        SimNodeConfig {
            ns: "cart_pendulum".into(),
            pacing: Pacing::Lockstep {
                step_timeout_s: 0.1,
            },
            duration_s: Some(2.0),
            impulses: vec![],
        },
    );
    let value = |node: &SimNode, name: &str| {
        let p = node.parameters();
        let d = p.iter().find(|d| d.name == name).unwrap().clone();
        (d.value, d.read_only)
    };
    assert_eq!(value(&node, "rate_hz"), (ParamValue::Double(1000.0), true));
    assert_eq!(value(&node, "lockstep"), (ParamValue::Bool(true), true));
    assert_eq!(value(&node, "duration_s"), (ParamValue::Double(2.0), true));
    assert_eq!(
        value(&node, "encoder_noise_counts"),
        (ParamValue::Double(0.0), false)
    );
    assert!(node
        .set_parameter("rate_hz", &ParamValue::Double(500.0))
        .is_err());
    let e = node
        .set_parameter("encoder_noise_counts", &ParamValue::Double(f64::NAN))
        .unwrap_err();
    assert!(e.contains("finite"), "{e}");
    assert_eq!(
        value(&node, "encoder_noise_counts").0,
        ParamValue::Double(0.0)
    );
    node.set_parameter("encoder_noise_counts", &ParamValue::Double(5.0))
        .unwrap();
    assert_eq!(
        value(&node, "encoder_noise_counts").0,
        ParamValue::Double(5.0)
    );

    // The effect, on the simulator itself.
    let mut sim = Simulator::new(&rig(), SimConfig::default(), &hanging()).unwrap();
    let quiet = (0..100).all(|_| sim.tick(&[], Time::default()).sample.encoder[..4] == [0; 4]);
    sim.set_encoder_noise(5.0).unwrap();
    let noisy = (0..100).any(|_| sim.tick(&[], Time::default()).sample.encoder[..4] != [0; 4]);
    assert!(quiet && noisy);
    assert!(sim.set_encoder_noise(-1.0).is_err());
    assert_eq!(sim.config().encoder_noise_counts, 5.0);

    // A tap (fault injection): accepted by the node; on the simulator it adds to θ̇1.
    node.set_parameter("tap_rad_s", &ParamValue::Double(1.0))
        .unwrap();
    let mut sim = Simulator::new(&rig(), SimConfig::default(), &hanging()).unwrap();
    sim.kick(1.0);
    let v = sim.tick(&[], Time::default()).true_state.velocity[1];
    assert!((v - 1.0).abs() < 0.05, "θ̇1 = {v} after a 1 rad/s tap");
}
