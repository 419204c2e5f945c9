//! # pendulum_identify — the rig's model parameters from recorded runs
//!
//! Fits the N-link cart pendulum model (`pendulum_model::chain`) to recorded encoder angles,
//! with the recorded cart acceleration as the input, and writes the result as a rig file.
//!
//! * [`combos`]: what is identifiable with u = ÿ as the input (paper 1's h-combinations and
//!   the joint frictions, up to one overall scale), the fitted parametrisation and the mapping
//!   back to a rig file (a documented convention for what is not identifiable).
//! * [`data`]: experiments from recordings (`rcp/sample` encoder counts, `rcp/command` inputs).
//! * [`fit`]: simulation output error by multiple shooting, Levenberg–Marquardt with exact
//!   Jacobians (forward-mode dual numbers, [`pendulum_model::Dual`], through the RK4 steps), standard errors and
//!   95 % intervals from the Jacobian at the optimum, per-experiment identifiability, refusal
//!   of parameters the data do not excite.
//! * [`validate`]: open-loop replay of a held-out run on a model, and when it parts from the
//!   recording.
//! * [`track`]: online tracking of the joint frictions during a run (sliding-window output
//!   error fused recursively with forgetting), for the `pendulum-friction-monitor` node.
//! * [`excite`]: excitation signals (windowed multisine of the cart position within the rail,
//!   velocity and acceleration limits) for the `pendulum-exciter` node.
//! * [`node`]: the `pendulum-exciter` ([`node::ExciterNode`]) and `pendulum-friction-monitor`
//!   ([`node::FrictionMonitorNode`]) nodes; with feature `cli`, [`cli`](mod@cli), their
//!   arguments.
//!
//! Pure library: no I/O, clocks or threads; time is an argument; progress goes to a callback.
//!
//! ## Node `pendulum-exciter`
//!
//! Answers every sample with one armed command, the cart acceleration of the chosen signal:
//! `hold` (u = 0: the cart held still by the ideal drive while released links swing freely)
//! or `multisine` (time from the samples' `unit_time_us`, evaluated at the middle of the
//! interval the command is applied over).
//!
//! | topic | type | direction | rate | QoS |
//! |---|---|---|---|---|
//! | `/<ns>/rcp/sample` | `pendulum_msgs/msg/RcpSample` | sub | 1–2 kHz | reliable, volatile, keep-last 1000 |
//! | `/<ns>/rcp/command` | `pendulum_msgs/msg/RcpCommand` | pub | one per sample | same |
//! | `/diagnostics` | `diagnostic_msgs/msg/DiagnosticArray` | pub | 1 Hz | reliable, volatile, keep-last 10 |
//!
//! ## Node `pendulum-friction-monitor`
//!
//! Feeds each sample, with the acceleration of the command it reports applied
//! (`last_command_sequence`; a sample waits until that command is known, and is given up
//! after 200 waiting), to the [`FrictionTracker`], and publishes the estimate after every
//! window: a `DiagnosticArray` stamped with the sample's header, status `pendulum_identify:
//! friction`, hardware id `rig:<name>`, message `c = [...] N m s/rad`, values `windows`,
//! `samples_used`, `samples_dropped`, `window_rms_rad`, `c<i>`, `c<i>_std_error`.
//!
//! | topic | type | direction | rate | QoS |
//! |---|---|---|---|---|
//! | `/<ns>/rcp/sample` | `pendulum_msgs/msg/RcpSample` | sub | 1–2 kHz | reliable, volatile, keep-last 1000 |
//! | `/<ns>/rcp/command` | `pendulum_msgs/msg/RcpCommand` | sub | one per sample | same |
//! | `/diagnostics` | `diagnostic_msgs/msg/DiagnosticArray` | pub | the estimate once per window (default 0.5 s of samples); the node's status at 1 Hz | reliable, volatile, keep-last 10 |

#![warn(missing_docs)]
// The numerical kernels (dual numbers, Cholesky, mass matrix, RK4) index several arrays with
// the same link index; iterator forms of those loops read worse than the formulas.
#![allow(clippy::needless_range_loop)]

#[cfg(feature = "cli")]
pub mod cli;
pub mod combos;
pub mod data;
pub mod excite;
pub mod fit;
pub mod node;
pub mod track;
pub mod validate;

pub use combos::{Combos, ParamKind};
pub use data::{bag_namespace, Experiment};
pub use excite::{Multisine, MultisineSpec};
pub use fit::{identify, FitOptions, FitReport, ParamEstimate, Progress};
pub use track::{FrictionEstimate, FrictionTracker};
pub use validate::{validate, ValidationReport};

/// Why identification (or a step of it) failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IdentError {
    /// A recording lacks a topic the fit needs.
    #[error("{experiment}: no topic {topic} (needed for {what}); the recording has: {found}")]
    MissingTopic {
        /// Which experiment (bag).
        experiment: String,
        /// The missing topic.
        topic: String,
        /// What it is needed for.
        what: String,
        /// The topics present.
        found: String,
    },
    /// The data of an experiment are unusable.
    #[error("{experiment}: {why}")]
    BadData {
        /// Which experiment.
        experiment: String,
        /// What is wrong.
        why: String,
    },
    /// The experiments do not excite the model enough to identify anything (or a named
    /// parameter).
    #[error("too little excitation: {0}")]
    TooLittleExcitation(String),
    /// A rig file or option is invalid.
    #[error("rig: {0}")]
    Rig(String),
    /// The identified combinations have no physical realisation (or a fitted value is
    /// non-physical): no rig file is written.
    #[error("non-physical result: {0}")]
    NotPhysical(String),
    /// Options out of range.
    #[error("option: {0}")]
    Options(String),
    /// The model could not be simulated (mass matrix lost positive definiteness).
    #[error("simulation failed: {0}")]
    Simulation(String),
}
