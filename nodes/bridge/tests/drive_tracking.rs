//! How well the host-side cart drive makes the cart follow the controller's acceleration, on
//! the virtual unit's BLDC drive chain (links hanging, so the rig is stable open loop), at
//! 1 kHz with the unit's one-tick command delay. The true acceleration is the plant's
//! (Δẏ / Ts per tick), independent of the encoder the drive loop sees.
//!
//! `cargo test --release -p pendulum_bridge --test drive_tracking -- --nocapture` prints the
//! figures; the assertions hold them to the stated tolerances.

use pendulum_bridge::protocol::{duty_to_code, flags, CommandFrame, Frame, Hello};
use pendulum_bridge::unit::{Received, UnitConfig, VirtualUnit};
use pendulum_bridge::{CartDrive, DriveChain, DriveConfig};
use pendulum_model::Rig;

/// Runs the drive on the unit for the command profile `u(t)`; returns (commanded, actual)
/// acceleration per tick [m/s²], the actual one taken over the tick the command was applied.
/// A slow centring loop on the cart encoder (−4 y − 4 ẏ, 2 rad/s) is added to `u(t)` so that
/// tracking errors do not drift the cart into the end stops; the comparison is with the total
/// command.
fn track(u: impl Fn(f64) -> f64, seconds: f64) -> (Vec<f64>, Vec<f64>) {
    let rig = Rig::from_yaml_str(pendulum_model::rig::builtin::TRIPLE_TABLE2).unwrap();
    let x0 = [
        0.0,
        -std::f64::consts::PI,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
    ];
    let mut unit =
        VirtualUnit::new(&rig, DriveChain::default(), UnitConfig::default(), &x0).unwrap();
    let mut drive = CartDrive::new(
        DriveConfig::default(),
        rig.sensors.cart_counts_per_metre,
        rig.limits.velocity,
    )
    .unwrap();
    unit.hello(&Hello::default(), 0);
    let ticks = (seconds * 1000.0) as usize;
    let mut cmd_u = vec![0.0; ticks];
    let mut v = vec![0.0; ticks + 1];
    let mut rx: Vec<Received> = vec![];
    for k in 0..ticks {
        let s = unit.tick(&rx, false);
        v[k] = unit.plant().state()[4]; // ẏ at t_{k+1}
        drive.observe(s.encoder[0], s.unit_time_us);
        let y = s.encoder[0] as f64 / rig.sensors.cart_counts_per_metre;
        cmd_u[k] = u(k as f64 * 1e-3) - 4.0 * y - 4.0 * drive.velocity();
        let o = drive.step(cmd_u[k], true, s.unit_time_us);
        let mut c = CommandFrame {
            sequence: k as u32 + 1,
            answers_sample: s.sequence,
            flags: flags::ARM,
            watchdog_ticks: 3,
            ..CommandFrame::default()
        };
        c.bldc[0] = duty_to_code(o.duty as f32).unwrap();
        rx = vec![Received {
            frame: Ok(Frame::Command(c)),
            at_us: s.unit_time_us + 200,
        }];
    }
    eprintln!(
        "  (cart at {:.3} m, {} end-stop steps)",
        unit.plant().state()[0],
        unit.plant().end_stop_steps
    );
    // The command computed at sample k is applied over tick k+1: actual[k] = (v[k+1]−v[k])/Ts.
    let actual: Vec<f64> = (0..ticks - 1).map(|k| (v[k + 1] - v[k]) / 1e-3).collect();
    cmd_u.truncate(ticks - 1);
    (cmd_u, actual)
}

/// Centred 10-tick moving average (a 100 Hz-wide low-pass; the same on both signals).
fn smooth(v: &[f64]) -> Vec<f64> {
    (0..v.len())
        .map(|k| {
            let (a, b) = (k.saturating_sub(5), (k + 5).min(v.len()));
            v[a..b].iter().sum::<f64>() / (b - a) as f64
        })
        .collect()
}

fn rms(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x * x, n + 1));
    (s / n.max(1) as f64).sqrt()
}

#[test]
fn step_response() {
    // +5 m/s² for 0.3 s, then −5 m/s² for 0.3 s (peak speed 1.5 m/s, inside the 2 m/s limit).
    let step = |t: f64| {
        if (0.1..0.4).contains(&t) {
            5.0
        } else if (0.4..0.7).contains(&t) {
            -5.0
        } else {
            0.0
        }
    };
    let (c, a) = track(step, 1.0);
    let (sa, sc) = (smooth(&a), smooth(&c));
    // Rise: first tick at which the actual acceleration reaches 90 % of the command.
    let k0 = 100;
    let rise = (k0..k0 + 100).find(|&k| a[k] >= 0.9 * c[k]).map(|k| k - k0);
    let win = |from: usize, to: usize| {
        let bias = (from..to).map(|k| a[k] - c[k]).sum::<f64>() / (to - from) as f64;
        let e = rms((from..to).map(|k| a[k] - c[k]));
        let e_lp = rms((from..to).map(|k| sa[k] - sc[k]));
        (bias, e, e_lp)
    };
    let (b_pos, e_pos, lp_pos) = win(k0 + 30, 400);
    let (b_neg, e_neg, lp_neg) = win(430, 700);
    let overshoot = (k0..k0 + 30).map(|k| a[k] - c[k]).fold(f64::MIN, f64::max);
    eprintln!(
        "step to +5 m/s²: 90 % after {rise:?} ticks (1 kHz), overshoot {overshoot:.2} m/s²; \
         from 30 ms on: bias {b_pos:.3} m/s², rms error {e_pos:.3} per tick, {lp_pos:.3} m/s² \
         after a 10 ms moving average; step to −5: bias {b_neg:.3}, rms {e_neg:.3}, {lp_neg:.3} m/s²"
    );
    assert!(rise.is_some_and(|r| r <= 10), "rise {rise:?}");
    assert!(b_pos.abs() < 0.25 && b_neg.abs() < 0.25, "{b_pos} {b_neg}");
    assert!(lp_pos < 0.5 && lp_neg < 0.5, "{lp_pos} {lp_neg}");
}

#[test]
fn chirp_response() {
    // 1 → 20 Hz linear chirp over 8 s, cosine phase (zero-mean velocity), amplitude
    // min(4 m/s², 0.1 m · (2π f)²) so that the cart stays within ±0.2 m of the rail centre.
    let (f0, f1, d) = (1.0, 20.0, 8.0);
    let chirp = |t: f64| {
        let f = f0 + (f1 - f0) * t / d;
        let amp = (0.1 * (std::f64::consts::TAU * f).powi(2)).min(4.0);
        amp * (std::f64::consts::TAU * (f0 * t + 0.5 * (f1 - f0) / d * t * t)).cos()
    };
    let (c, a) = track(chirp, d);
    let freq = |k: usize| f0 + (f1 - f0) * (k as f64 * 1e-3) / d;
    let mut rows = vec![];
    for (lo, hi) in [(1.0, 2.0), (2.0, 5.0), (5.0, 10.0), (10.0, 20.0)] {
        let ks: Vec<usize> = (0..c.len())
            .filter(|&k| freq(k) >= lo && freq(k) < hi)
            .collect();
        let gain = rms(ks.iter().map(|&k| a[k])) / rms(ks.iter().map(|&k| c[k]));
        let err = rms(ks.iter().map(|&k| a[k] - c[k])) / rms(ks.iter().map(|&k| c[k]));
        let (sa, sc) = (smooth(&a), smooth(&c));
        let err_lp = rms(ks.iter().map(|&k| sa[k] - sc[k])) / rms(ks.iter().map(|&k| sc[k]));
        // Delay: the lag (in ticks) that best aligns actual with command in this band.
        let lag = (0..20usize)
            .min_by(|&x, &y| {
                let e = |l: usize| {
                    rms(ks
                        .iter()
                        .filter(|&&k| k + l < a.len())
                        .map(|&k| a[k + l] - c[k]))
                };
                e(x).total_cmp(&e(y))
            })
            .unwrap();
        eprintln!(
            "chirp {lo:>4}–{hi:<4} Hz: gain {gain:.3}, rms error {:.1} % of command per tick, {:.1} % after a 10 ms moving average, best-fit delay {lag} ms",
            err * 100.0,
            err_lp * 100.0
        );
        rows.push((lo, gain, err_lp, lag));
    }
    // Below 5 Hz (the balance loop's band) the acceleration is tracked within 10 % (after the
    // moving average: the per-tick value carries the encoder's velocity quantisation through
    // Kp, ±0.01 m/s per count flicker ≈ ±1.6 m/s²).
    for &(lo, gain, err, _) in &rows[..2] {
        assert!(
            (gain - 1.0).abs() < 0.1 && err < 0.1,
            "{lo} Hz: gain {gain}, err {err}"
        );
    }
    // Up to 20 Hz the gain stays within ±30 % and the delay within 5 ms.
    for &(lo, gain, _, lag) in &rows {
        assert!(
            (gain - 1.0).abs() < 0.3 && lag <= 5,
            "{lo} Hz: gain {gain}, lag {lag}"
        );
    }
}
