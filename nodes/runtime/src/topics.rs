//! Topic names. Every rig lives in a namespace (default `/cart_pendulum`); `/clock` and
//! `/diagnostics` and `/tf` are global, as ROS tools expect.

/// Default namespace of the triple pendulum on a cart.
pub const CART_PENDULUM: &str = "cart_pendulum";
/// Default namespace of the rotary (Furuta) pendulum.
pub const ROTARY_PENDULUM: &str = "rotary_pendulum";
/// Simulation time (`rosgraph_msgs/msg/Clock`), published by the simulator in lockstep.
pub const CLOCK: &str = "/clock";
/// Diagnostics (`diagnostic_msgs/msg/DiagnosticArray`), 1 Hz from every node.
pub const DIAGNOSTICS: &str = "/diagnostics";

/// Transforms (`tf2_msgs/msg/TFMessage`) of the rig's frames, from `pendulum-tf`: the
/// estimated tree and the simulator's true one (frames prefixed `true/`), as tf2 expects.
pub const TF: &str = "/tf";

/// The topics of one rig.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RigTopics {
    ns: String,
}

impl RigTopics {
    /// Topics under `/<ns>/` (a leading or trailing `/` is ignored).
    pub fn new(ns: &str) -> Self {
        RigTopics {
            ns: ns.trim_matches('/').to_string(),
        }
    }

    /// The namespace, without slashes.
    pub fn namespace(&self) -> &str {
        &self.ns
    }

    fn t(&self, leaf: &str) -> String {
        format!("/{}/{leaf}", self.ns)
    }

    /// `pendulum_msgs/msg/RcpSample` from the unit or simulator, 1–2 kHz.
    pub fn sample(&self) -> String {
        self.t("rcp/sample")
    }

    /// `pendulum_msgs/msg/RcpCommand` to the unit or simulator, one per sample.
    pub fn command(&self) -> String {
        self.t("rcp/command")
    }

    /// `sensor_msgs/msg/JointState` from the estimator, one per sample.
    pub fn joint_states(&self) -> String {
        self.t("joint_states")
    }

    /// `sensor_msgs/msg/JointState` of the true plant state, from the simulator only (for
    /// checking the estimator; absent on hardware).
    pub fn true_state(&self) -> String {
        self.t("sim/true_state")
    }

    /// `pendulum_msgs/msg/Plan` from the planner, latched ([`crate::qos::latched`]).
    pub fn plan(&self) -> String {
        self.t("plan")
    }

    /// `pendulum_msgs/msg/ControllerStatus` from the swing-up controller, one per step.
    pub fn controller_status(&self) -> String {
        self.t("controller/status")
    }

    /// `<ns>/controller/reference` (`sensor_msgs/msg/JointState`): the plan's state x*(τ)
    /// while the 2-DOF controller tracks it.
    pub fn controller_reference(&self) -> String {
        self.t("controller/reference")
    }

    /// `std_msgs/msg/String` operator commands to the controller: `start`,
    /// `start-feedforward`, `stop`, `reset`.
    pub fn controller_command(&self) -> String {
        self.t("controller/command")
    }

    /// `sensor_msgs/msg/JointState` of named controller values from the rotary pendulum's
    /// deadbeat controller (`pendulum-deadbeat`), one per step.
    pub fn deadbeat_signals(&self) -> String {
        self.t("deadbeat/signals")
    }

    /// `std_msgs/msg/String`: the rig's URDF, from `pendulum-tf`, latched
    /// ([`crate::qos::Qos::LATCHED`]), as `robot_state_publisher` offers it.
    pub fn robot_description(&self) -> String {
        self.t("robot_description")
    }

    /// A node name in the rig's namespace.
    pub fn node(&self, base: &str) -> String {
        self.t(base)
    }
}

impl Default for RigTopics {
    fn default() -> Self {
        Self::new(CART_PENDULUM)
    }
}
