//! Independent checks of the virtual unit's cart force balance (built on the model's public
//! API only): momentum and energy balances under an external force, and the closed-form cart
//! acceleration of a single hanging link.

use pendulum_bridge::plant::{DriveChain, DrivenPlant};
use pendulum_model::{CartPendulum, Rig};

fn frictionless(text: &str) -> Rig {
    let mut rig = Rig::from_yaml_str(text).unwrap();
    for l in &mut rig.links {
        l.friction = 0.0;
    }
    rig.limits.position = 1e9; // no end stops in these checks
    rig
}

/// Total energy of cart + links [J]: the model's link energy plus ½ M ẏ².
fn energy(model: &CartPendulum, p: &DrivenPlant) -> f64 {
    let x = nalgebra::DVector::from_column_slice(p.state());
    let n = model.n_links();
    model.energy(&x) + 0.5 * p.cart_mass() * p.state()[n + 1].powi(2)
}

#[test]
fn momentum_and_energy_balance_under_an_external_force() {
    for text in [
        pendulum_model::rig::builtin::TRIPLE_TABLE2,
        pendulum_model::rig::builtin::DOUBLE,
        pendulum_model::rig::builtin::SINGLE,
    ] {
        let rig = frictionless(text);
        let model = CartPendulum::new(&rig).unwrap();
        let n = model.n_links();
        let mut x0 = vec![0.0; 2 * n + 3];
        // A swinging, off-vertical start with the cart moving.
        for i in 0..n {
            x0[1 + i] = 0.7 - 0.4 * i as f64;
            x0[n + 2 + i] = 1.5 * (i as f64 - 0.5);
        }
        x0[n + 1] = 0.3;
        let mut p = DrivenPlant::new(&rig, DriveChain::default(), &x0).unwrap();
        let m = p.cart_mass();
        let momentum =
            |p: &DrivenPlant| m * p.state()[n + 1] + p.dynamics().link_momentum(p.state());
        let (p0, e0) = (momentum(&p), energy(&model, &p));
        let dt = 2e-4;
        let (mut impulse, mut work) = (0.0, 0.0);
        for k in 0..10_000 {
            let t = k as f64 * dt;
            let f = 3.0 * (7.0 * t).sin();
            // Work F ẏ dt by Simpson's rule over the step (F is held over the step).
            let v0 = p.state()[n + 1];
            p.step_with_force(f, dt);
            let v1 = p.state()[n + 1];
            impulse += f * dt;
            work += f * 0.5 * (v0 + v1) * dt;
        }
        let dp = momentum(&p) - p0 - impulse;
        let de = energy(&model, &p) - e0 - work;
        // Tolerances: RK4 at 0.2 ms is exact to ~1e-10 here; the trapezoid rule for the work
        // integral adds O(dt²) ≈ 1e-6 J over 2 s.
        assert!(dp.abs() < 1e-9, "{}: momentum residual {dp:e}", rig.name);
        assert!(de.abs() < 1e-4, "{}: energy residual {de:e} J", rig.name);
        assert!(work.abs() > 1e-3, "the force did work");
    }
}

#[test]
fn single_hanging_link_matches_the_closed_form() {
    // Cart M with one link hanging at rest: a φ̈ = −b cos φ ÿ with cos φ = −1, and
    // (M + m) ÿ + b cos φ φ̈ = F  ⇒  ÿ = F / (M + m − b²/a), a = m l² + I, b = m l.
    let rig = frictionless(pendulum_model::rig::builtin::SINGLE);
    let l = rig.links[0];
    let x0 = [0.0, std::f64::consts::PI, 0.0, 0.0, 0.0];
    let mut p = DrivenPlant::new(&rig, DriveChain::default(), &x0).unwrap();
    let (a, b) = (l.mass * l.com * l.com + l.inertia, l.mass * l.com);
    let want = 2.0 / (p.cart_mass() + l.mass - b * b / a);
    let got = p.step_with_force(2.0, 1e-6);
    assert!((got - want).abs() < 1e-9 * want, "{got} vs {want}");
    // Upright the link pushes the other way: the same formula with cos φ = +1.
    let mut p = DrivenPlant::new(&rig, DriveChain::default(), &[0.0; 5]).unwrap();
    let got = p.step_with_force(2.0, 1e-6);
    assert!((got - want).abs() < 1e-9 * want, "{got} vs {want}");
}

#[test]
fn drive_chain_limits_current_and_speed() {
    let d = DriveChain::default();
    // Stalled at full duty: limited to 10 A.
    assert_eq!(d.current(1.0, true, 0.0), 10.0);
    // At the no-load speed V/K_e · r the current is zero.
    let v0 = d.bus_voltage_v / d.torque_constant_nm_per_a * d.pulley_radius_m;
    assert!(d.current(1.0, true, v0).abs() < 1e-9);
    assert!((v0 - 2.18).abs() < 0.01, "{v0}");
    // Disabled: no current whatever the duty.
    assert_eq!(d.current(1.0, false, 0.0), 0.0);
    // Full-duty stall force over the moving mass of the triple rig at rest.
    let f = d.belt_force(10.0);
    assert!((f - 110.0).abs() < 0.1, "{f}");
}
