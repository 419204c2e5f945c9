//! The HIL loop in one process, in lockstep, through the protocol bytes: virtual unit (plant +
//! BLDC drive chain) → sample frame → COBS stream → bridge → estimator → LQ controller →
//! bridge (cart drive) → command frame → unit. The same libraries the processes run; time is
//! the unit's (no clock).

use pendulum_bridge::protocol::{encode_stream, Frame, Hello, StreamDecoder};
use pendulum_bridge::unit::{Received, UnitConfig, VirtualUnit};
use pendulum_bridge::{Bridge, BridgeConfig, DriveChain};
use pendulum_controller::{command, LqBalance, LqConfig};
use pendulum_estimator::{Estimator, EstimatorConfig};
use pendulum_model::Rig;
use pendulum_msgs::io::ChannelMap;

#[derive(Debug)]
struct Run {
    max_y_after_5s: f64,
    max_theta_deg_after_5s: [f64; 3],
    max_u: f64,
    held: u64,
}

/// `answer_delay_ticks`: 0 = the controller answers each sample before the deadline; 1 = every
/// answer misses it (applied one tick later, through the held set-point).
fn run(rate_hz: f64, theta1_deg: f64, answer_delay_ticks: usize, seconds: f64) -> Run {
    let rig = Rig::from_yaml_str(pendulum_model::rig::builtin::TRIPLE_TABLE2).unwrap();
    let map = ChannelMap::default();
    let period_us = (1e6 / rate_hz).round() as u32;
    let mut x0 = vec![0.0; 9];
    x0[1] = theta1_deg.to_radians();
    let ucfg = UnitConfig {
        period_us,
        ..UnitConfig::default()
    };
    let mut unit = VirtualUnit::new(&rig, DriveChain::default(), ucfg, &x0).unwrap();
    let mut bridge = Bridge::new(
        BridgeConfig::for_links(3),
        rig.sensors.cart_counts_per_metre,
        rig.limits.velocity,
        "cart_pendulum",
    )
    .unwrap();
    let ecfg = EstimatorConfig {
        rate_hz,
        ..EstimatorConfig::default()
    };
    let mut est = Estimator::new(&rig, map.clone(), &ecfg).unwrap();
    let mut ctrl = LqBalance::new(&rig, LqConfig::upright(3)).unwrap();

    let info = unit.hello(&Hello::default(), 0);
    bridge.on_info(&info, period_us).unwrap();
    let mut to_unit: Vec<Received> = vec![];
    let mut host_rx = StreamDecoder::new();
    let mut unit_rx = StreamDecoder::new();
    let mut delayed: std::collections::VecDeque<pendulum_msgs::RcpCommand> = Default::default();
    let mut r = Run {
        max_y_after_5s: 0.0,
        max_theta_deg_after_5s: [0.0; 3],
        max_u: 0.0,
        held: 0,
    };
    let ticks = (seconds * rate_hz) as u32;
    for k in 0..ticks {
        let t_us = k as u64 * period_us as u64;
        let s = unit.tick(&to_unit, false);
        to_unit.clear();
        let bytes = encode_stream(&Frame::Sample(s));
        let frames = host_rx.push(&bytes);
        let Ok(Frame::Sample(s)) = frames[0] else {
            panic!("{frames:?}")
        };
        let msg = bridge.on_sample(&s, t_us, 1_000_000_000).msg;
        let js = est.step(&msg);
        let out = ctrl.step(&js).unwrap();
        assert!(
            out.armed,
            "fault at t = {} s: {:?}",
            t_us as f64 * 1e-6,
            ctrl.fault()
        );
        r.max_u = r.max_u.max(out.u.abs());
        delayed.push_back(command(&map, out, k + 1, msg.sequence, &js.header));
        let mut send = vec![];
        if delayed.len() > answer_delay_ticks {
            let c = delayed.pop_front().unwrap();
            if let Some(f) = bridge.on_command(&c, t_us + 100).unwrap() {
                send.push(f);
            }
        }
        if let Some(f) = bridge.on_deadline(t_us + period_us as u64) {
            send.push(f);
        }
        for f in send {
            for res in unit_rx.push(&encode_stream(&Frame::Command(f))) {
                to_unit.push(Received {
                    frame: res,
                    at_us: t_us + 100,
                });
            }
        }
        if t_us as f64 * 1e-6 >= 5.0 {
            let x = unit.plant().state();
            r.max_y_after_5s = r.max_y_after_5s.max(x[0].abs());
            for i in 0..3 {
                r.max_theta_deg_after_5s[i] =
                    r.max_theta_deg_after_5s[i].max(x[1 + i].abs().to_degrees());
            }
        }
    }
    r.held = bridge.stats().held_setpoints;
    assert_eq!(bridge.stats().corrupted_frames, 0);
    assert_eq!(unit.stats().watchdog_trips, 0);
    r
}

#[test]
fn balances_through_the_bldc_drive_at_1_and_2_khz() {
    for rate in [1000.0, 2000.0] {
        let r = run(rate, 5.0, 0, 10.0);
        eprintln!("{rate} Hz, answers on time: {r:?}");
        assert!(r.max_y_after_5s < 0.05, "{rate} Hz: {r:?}");
        assert!(r.max_theta_deg_after_5s.iter().all(|&a| a < 1.0), "{r:?}");
        assert_eq!(r.held, 0);
    }
}

#[test]
fn balances_when_every_answer_misses_the_deadline() {
    let r = run(1000.0, 5.0, 1, 10.0);
    eprintln!("1000 Hz, every answer one tick late: {r:?}");
    assert!(r.max_y_after_5s < 0.05, "{r:?}");
    assert!(r.max_theta_deg_after_5s.iter().all(|&a| a < 1.0), "{r:?}");
    assert!(r.held > 9000, "{r:?}");
}
