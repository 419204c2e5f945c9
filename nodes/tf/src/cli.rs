//! The TF publisher's command line (feature `cli`): its arguments and the node they launch.

use pendulum_model::rotary::{is_rotary_rig_file, RotaryRig};
use pendulum_model::{CartPendulum, Rig, RotaryPendulum};
use pendulum_runtime::cli as parse;
use pendulum_runtime::topics;
use pendulum_runtime::Launch;

use crate::frames::Plant;
use crate::node::TfNode;
use crate::urdf::{cart_urdf, rotary_urdf};

/// Joint states to /tf, and the rig's URDF latched on robot_description.
#[derive(clap::Args, Debug, Clone)]
pub struct TfArgs {
    /// Rig file (YAML); a rotary rig (`motor:` section) has joints `arm`, `pendulum`.
    #[arg(long)]
    pub rig: String,
    /// Topic namespace (default cart_pendulum; rotary_pendulum for a rotary rig).
    #[arg(long)]
    pub ns: Option<String>,
    /// Publish each tree at most once per this many seconds of joint-state stamps (0: every
    /// joint state). 0.01 s (100 Hz) is smooth to the eye and 1/10 of the 1 kHz stream.
    #[arg(long, default_value_t = 0.01, value_parser = parse::non_negative)]
    pub period: f64,
}

/// The plant of a rig file and its URDF.
pub fn plant(rig: &str) -> anyhow::Result<(Plant, String)> {
    Ok(if is_rotary_rig_file(rig) {
        let r = RotaryRig::load(rig)?;
        (Plant::Rotary(RotaryPendulum::new(&r)?), rotary_urdf(&r))
    } else {
        let r = Rig::load(rig)?;
        (Plant::Cart(CartPendulum::new(&r)?), cart_urdf(&r))
    })
}

/// The TF publisher node of `a`.
pub fn launch(a: &TfArgs) -> anyhow::Result<Launch> {
    let (plant, urdf) = plant(&a.rig)?;
    let ns = a.ns.clone().unwrap_or_else(|| match plant {
        Plant::Rotary(_) => topics::ROTARY_PENDULUM.into(),
        Plant::Cart(_) => topics::CART_PENDULUM.into(),
    });
    Ok(Launch::new(
        TfNode::new(&ns, plant, urdf, a.period),
        format!(
            "/tf every {} s of stamps, URDF on /{ns}/robot_description",
            a.period
        ),
    ))
}
