//! Rig file parsing and validation.

use pendulum_model::rig::builtin;
use pendulum_model::{Rig, RigError};

fn err_of(text: &str) -> String {
    match Rig::from_yaml_str(text) {
        Ok(r) => panic!("expected an error, parsed {r:?}"),
        Err(e) => {
            println!("{e}");
            e.to_string()
        }
    }
}

#[test]
fn shipped_rigs_parse_and_match_table2() {
    let triple = Rig::from_yaml_str(builtin::TRIPLE_TABLE2).unwrap();
    let double = Rig::from_yaml_str(builtin::DOUBLE).unwrap();
    let single = Rig::from_yaml_str(builtin::SINGLE).unwrap();
    assert_eq!(triple.name, "triple-table2");
    assert_eq!(triple.links.len(), 3);
    assert_eq!(double.links.len(), 2);
    assert_eq!(single.links.len(), 1);
    // The double and single rigs are prefixes of Table 2.
    assert_eq!(double.links[..], triple.links[..2]);
    assert_eq!(single.links[..], triple.links[..1]);
    assert_eq!(triple.links[2].mass, 0.1644);
    assert_eq!(triple.links[0].friction, 1.293e-3);
    assert_eq!(triple.gravity, 9.81);
    assert_eq!(triple.limits.acceleration, 30.0);
    assert_eq!(
        triple.sensors.link_counts_per_rev,
        vec![10000, 10000, 10000]
    );
    // Loading from the file path gives the same rig.
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/rigs/triple-table2.yaml");
    assert_eq!(Rig::load(path).unwrap(), triple);
}

#[test]
fn missing_parameter_is_named() {
    let text = builtin::TRIPLE_TABLE2.replace(", friction: 1.626e-6", "");
    let msg = err_of(&text);
    assert!(msg.contains("missing field `friction`"), "{msg}");
    assert!(msg.starts_with("<string>"), "{msg}");
}

#[test]
fn negative_parameter_is_named() {
    let text = builtin::TRIPLE_TABLE2.replace("mass: 0.1644", "mass: -0.1");
    let err = Rig::from_yaml_str(&text).unwrap_err();
    assert!(matches!(err, RigError::Invalid { .. }));
    let msg = err.to_string();
    assert!(msg.contains("links[2].mass = -0.1: must be > 0"), "{msg}");
    let text = builtin::TRIPLE_TABLE2.replace("friction: 1.293e-3", "friction: -1e-3");
    let msg = err_of(&text);
    assert!(
        msg.contains("links[0].friction = -0.001: must be >= 0"),
        "{msg}"
    );
}

#[test]
fn nan_parameter_is_named() {
    let text = builtin::TRIPLE_TABLE2.replace("inertia: 9.371e-4", "inertia: .nan");
    let msg = err_of(&text);
    assert!(
        msg.contains("links[1].inertia = NaN: must be finite"),
        "{msg}"
    );
    let text = builtin::TRIPLE_TABLE2.replace("gravity: 9.81", "gravity: .inf");
    let msg = err_of(&text);
    assert!(msg.contains("gravity = inf: must be finite"), "{msg}");
}

#[test]
fn unknown_field_is_named() {
    let text = builtin::TRIPLE_TABLE2.replace("gravity: 9.81", "gravity: 9.81\ncolour: red");
    let msg = err_of(&text);
    assert!(msg.contains("unknown field `colour`"), "{msg}");
    let text = builtin::TRIPLE_TABLE2.replace("mass: 0.2297,", "mass: 0.2297, masss: 1,");
    let msg = err_of(&text);
    assert!(msg.contains("unknown field `masss`"), "{msg}");
}

#[test]
fn missing_file_is_named() {
    let err = Rig::load("/nonexistent/x.yaml").unwrap_err();
    assert!(matches!(err, RigError::Io { .. }));
    let msg = err.to_string();
    assert!(
        msg.starts_with("cannot read /nonexistent/x.yaml: "),
        "{msg}"
    );
    assert!(msg.contains("No such file"), "{msg}");
}

#[test]
fn structural_problems_are_named() {
    // wrong number of encoders
    let text = builtin::TRIPLE_TABLE2.replace("[10000, 10000, 10000]", "[4000, 4000]");
    let msg = err_of(&text);
    assert!(
        msg.contains("sensors.link_counts_per_rev: 2 entries"),
        "{msg}"
    );
    // zero counts
    let text = builtin::TRIPLE_TABLE2.replace("[10000, 10000, 10000]", "[4000, 0, 4000]");
    let msg = err_of(&text);
    assert!(msg.contains("link_counts_per_rev[1] = 0"), "{msg}");
    // no links
    let text = "name: x\ngravity: 9.81\nlinks: []\nlimits: { position: 0.5, velocity: 2.0, acceleration: 30.0 }\nsensors: { cart_counts_per_metre: 1.0, link_counts_per_rev: [] }\n";
    let msg = err_of(text);
    assert!(msg.contains("links: 0 links given, must be 1..=5"), "{msg}");
    // zero limit
    let text = builtin::TRIPLE_TABLE2.replace("velocity: 2.0", "velocity: 0.0");
    let msg = err_of(&text);
    assert!(msg.contains("limits.velocity = 0: must be > 0"), "{msg}");
    // malformed YAML does not panic
    let msg = err_of("links: [");
    assert!(msg.starts_with("<string>: "), "{msg}");
}
