//! `pendulum urdf`: the robot description of a rig file, or the model's points at a state.

use pendulum_runtime::cli as parse;
use pendulum_tf::cli::plant;

use crate::CliError;

/// The URDF of a rig file (what pendulum-tf publishes on robot_description), on stdout.
///
/// With --fk, instead the model's forward kinematics at those joint positions as JSON: each
/// URDF frame's origin and the last link's top ("tip") in the root frame (rail or base)
/// [m], for checking the URDF against the model.
#[derive(clap::Args, Debug, Clone)]
pub struct UrdfArgs {
    /// Rig file (YAML): a cart rig or a rotary rig (`motor:` section).
    #[arg(long, value_name = "FILE")]
    pub rig: String,
    /// Joint positions in joint_states order (cart [m], theta1..N [rad]; arm, pendulum
    /// [rad]), comma-separated.
    #[arg(long, value_name = "Q1,..", allow_hyphen_values = true, value_parser = parse::numbers)]
    pub fk: Option<std::vec::Vec<f64>>,
}

/// Runs `pendulum urdf`.
pub fn run(a: &UrdfArgs) -> Result<(), CliError> {
    let (plant, urdf) = plant(&a.rig)?;
    match &a.fk {
        None => print!("{urdf}"),
        Some(q) => {
            let pts = plant
                .points(q)
                .map_err(|e| CliError::usage(e.to_string()))?;
            let map: serde_json::Map<String, serde_json::Value> = pts
                .into_iter()
                .map(|(k, p)| (k, serde_json::json!(p)))
                .collect();
            let out = serde_json::json!({ "root": plant.root(), "joints": plant.joint_names(), "points": map });
            println!("{out}");
        }
    }
    Ok(())
}
