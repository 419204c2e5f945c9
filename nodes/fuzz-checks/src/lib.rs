//! # pendulum_fuzz_checks — what the fuzz targets check
//!
//! One function per input format a user or a peer can hand the node set. Each takes any
//! bytes; it must not panic, abort or hang on them: bad input is a typed error. Where input
//! does decode, the check also asserts a property (a round trip, finite derived values).
//! `tests/fuzz` (a cargo-fuzz project, outside the workspace) runs them under libFuzzer;
//! `tests/corpora.rs` runs them over the committed corpora in `tests/fuzz/corpus/<target>/`
//! with every `cargo test`.

use pendulum_model::rotary::RotaryRig;
use pendulum_model::{CartPendulum, Equilibrium, Rig};
use pendulum_msgs::{
    from_cdr, to_cdr, Clock, ControllerStatus, DiagnosticArray, JointState, Plan, RcpCommand,
    RcpSample, StringMsg,
};

/// A target's check: any bytes in, a panic only if the checked code is wrong.
pub type Check = fn(&[u8]);

/// The targets, by corpus directory name.
pub const TARGETS: &[(&str, Check)] = &[
    ("rig_yaml", rig_yaml),
    ("plan_json", plan_json),
    ("cdr", cdr),
];

/// A rig file (cart or rotary): parsed, validated, and when valid, the model built and
/// evaluated at its equilibria (finite accelerations) and linearised.
pub fn rig_yaml(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(rig) = Rig::from_yaml_str(text) {
        let _ = rig.validate();
        if let Ok(model) = CartPendulum::new(&rig) {
            let n = model.n_links();
            for eq in Equilibrium::all(n).into_iter().take(4) {
                let x = eq.state();
                if let Ok(dx) = model.try_derivative(&x, 0.0) {
                    assert!(dx.iter().all(|v| v.is_finite()), "non-finite ẋ at {eq}");
                }
                let _ = model.linearize(&eq);
            }
        }
    }
    if let Ok(r) = RotaryRig::from_yaml_str(text) {
        let _ = r.validate();
        let _ = pendulum_model::rotary::RotaryPendulum::new(&r);
    }
}

/// A plan file (`pendulum plan --out`): parsed, turned into the message, and taken by the
/// controller's reference (which must refuse what does not fit, not panic); a reference that
/// is built is evaluated across its span.
pub fn plan_json(data: &[u8]) {
    let Ok(file) = serde_json::from_slice::<pendulum_planner::plan::PlanFile>(data) else {
        return;
    };
    let msg = pendulum_planner::plan::to_msg(&file, Default::default());
    if let Ok(r) = pendulum_controller::two_dof::Reference::from_plan(&msg, None) {
        let t = r.duration();
        for k in 0..=10 {
            let p = r.at(t * k as f64 / 10.0);
            assert_eq!(p.x.len(), r.state_dim());
        }
        let _ = r.at(-1.0);
        let _ = r.at(f64::NAN);
    }
}

fn round_trip<T: pendulum_msgs::RosMessage>(data: &[u8]) {
    if let Ok(v) = from_cdr::<T>(data) {
        let bytes = to_cdr(&v).expect("a decoded message encodes");
        let again: T = from_cdr(&bytes).expect("its encoding decodes");
        assert_eq!(to_cdr(&again).expect("encodes"), bytes, "CDR round trip");
    }
}

/// CDR bytes as every message type the nodes exchange: a decoded message re-encodes to
/// bytes that decode to the same encoding.
pub fn cdr(data: &[u8]) {
    round_trip::<RcpSample>(data);
    round_trip::<RcpCommand>(data);
    round_trip::<JointState>(data);
    round_trip::<Clock>(data);
    round_trip::<DiagnosticArray>(data);
    round_trip::<Plan>(data);
    round_trip::<ControllerStatus>(data);
    round_trip::<StringMsg>(data);
}
