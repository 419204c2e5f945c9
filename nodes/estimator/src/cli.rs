//! The estimator's command line (feature `cli`): its arguments and the node they launch.

use pendulum_model::rotary::{is_rotary_rig_file, RotaryRig};
use pendulum_model::Rig;
use pendulum_msgs::io::ChannelMap;
use pendulum_msgs::rotary_io::RotaryChannelMap;
use pendulum_runtime::cli as parse;
use pendulum_runtime::topics;
use pendulum_runtime::Launch;

use crate::node::{Est, EstimatorNode};
use crate::rotary::RotaryEstimator;
use crate::{Estimator, EstimatorConfig, FilterKind};

/// Encoder counts to joint states: rcp/sample in, joint_states out.
#[derive(clap::Args, Debug, Clone)]
pub struct EstimatorArgs {
    /// Rig file (YAML): encoder resolutions; a rotary rig (`motor:` section) publishes joints
    /// `arm`, `pendulum`.
    #[arg(long)]
    pub rig: String,
    /// Channel map (YAML); default: cart on encoder 0, links on 1..; rotary: arm on encoder 0,
    /// pendulum on 1 (reads 0 hanging).
    #[arg(long)]
    pub channels: Option<String>,
    /// Topic namespace (default cart_pendulum; rotary_pendulum for a rotary rig).
    #[arg(long)]
    pub ns: Option<String>,
    /// The unit's sample rate [Hz].
    #[arg(long, default_value_t = 1000.0, value_parser = parse::positive)]
    pub rate: f64,
    /// Kinematic observer bandwidth [Hz].
    #[arg(long, default_value_t = 30.0, value_parser = parse::positive)]
    pub bandwidth: f64,
    /// Filter of the cart rig: kinematic (observers, no model) or ekf (the rig's model,
    /// driven by the applied commands).
    #[arg(long, default_value = "kinematic")]
    pub filter: FilterKind,
    /// EKF: std of the cart acceleration error [m/s^2].
    #[arg(long, default_value_t = 2.0, value_parser = parse::positive)]
    pub ekf_accel_noise: f64,
    /// EKF: std of unmodelled joint accelerations [rad/s^2].
    #[arg(long, default_value_t = 1.0, value_parser = parse::positive)]
    pub ekf_joint_noise: f64,
    /// EKF: std of the encoder noise beyond quantisation [counts], >= 0.
    #[arg(long, default_value_t = 0.0, value_parser = parse::non_negative)]
    pub ekf_encoder_noise: f64,
    /// EKF in lockstep: hold a sample until the command it applied has arrived, so that the
    /// estimate does not depend on DDS delivery order.
    #[arg(long)]
    pub await_commands: bool,
    /// Fault injection: end abruptly (exit 3) on the first sample stamped S s or more after
    /// the swing-up started, for the controller's state-timeout tests.
    #[arg(long, value_parser = parse::non_negative)]
    pub fault_exit_after: Option<f64>,
}

/// The estimator node of `a`.
pub fn launch(a: &EstimatorArgs) -> anyhow::Result<Launch> {
    let rotary = is_rotary_rig_file(&a.rig);
    let ns = a.ns.clone().unwrap_or_else(|| {
        if rotary {
            topics::ROTARY_PENDULUM.into()
        } else {
            topics::CART_PENDULUM.into()
        }
    });
    let cfg = EstimatorConfig {
        rate_hz: a.rate,
        bandwidth_hz: a.bandwidth,
        filter: a.filter,
        ekf_accel_noise: a.ekf_accel_noise,
        ekf_joint_accel_noise: a.ekf_joint_noise,
        ekf_extra_counts: a.ekf_encoder_noise,
    };
    let est = if rotary {
        let rig = RotaryRig::load(&a.rig)?;
        let channels = RotaryChannelMap::load_or_default(a.channels.as_deref())
            .map_err(|e| anyhow::anyhow!(e))?;
        Est::Rotary(Box::new(RotaryEstimator::new(&rig, channels, &cfg)?))
    } else {
        let rig = Rig::load(&a.rig)?;
        let channels = ChannelMap::load_or_default(a.channels.as_deref(), rig.links.len())?;
        Est::Cart(Box::new(Estimator::new(&rig, channels, &cfg)?))
    };
    Ok(Launch::new(
        EstimatorNode::new(&ns, est, a.fault_exit_after)
            .await_commands(a.await_commands)
            .settings(&cfg),
        format!("{} Hz, {:?} filter", cfg.rate_hz, cfg.filter),
    ))
}
