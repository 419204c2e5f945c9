//! `pendulum`: the project's command-line tool. One module per subcommand group, each with its
//! argument struct (clap derive: the struct is the declaration and the `--help` text);
//! `main` parses, installs the logger and dispatches.
//!
//! | command | what |
//! |---|---|
//! | `pendulum bag recover IN OUT` | rewrite the readable part of a cut-off MCAP into a finished one |
//! | `pendulum bag info FILE` | topics, types, counts, time span, sequence gaps, metadata |
//! | `pendulum bag summary FILE [--settle S] [--ns NS] [--json OUT]` | run summary (see [`pendulum_bag::summary`]) |
//! | `pendulum bag plot FILE OUT.png [--ns NS]` | cart position, link angles and control of a run |
//! | `pendulum bag strobe FILE OUT.png --rig R [--every S] [--until S]` | the pendulum's poses at regular times over each other |
//! | `pendulum linearize --rig FILE [--equilibrium E] [--lqr]` | A, B at an equilibrium (and the LQR gain) as JSON |
//! | `pendulum plan`, `transitions` | trajectory planning (see [`plan`], [`transitions`]) |
//! | `pendulum sweep` | many lockstep swing-ups with randomised errors (see [`sweep`]) |
//! | `pendulum compare` | recorded runs against their plan (see [`compare`]) |
//! | `pendulum identify`, `validate` | model parameters from recordings, and their check |
//! | `pendulum urdf --rig FILE [--fk Q1,..]` | the rig's URDF (or the model's points at a state, JSON) |
//!
//! Exit codes: 0 success (and `--help`), 1 failure, 2 usage error. No subcommand touches DDS:
//! the crate links the node libraries without their `ros` feature.
//!
//! Diagnostics (warnings, progress of long fits) go through the `log` facade to stderr, level
//! from `RUST_LOG` (default `info`); errors are printed once, here, with their context chain.
//!
//! To add a group: a module with a `clap::Args` struct and `pub fn run(&Args) -> Result<(),
//! CliError>`, and one variant in [`Command`].

use std::io::Write as _;
use std::process::ExitCode;

use clap::{CommandFactory as _, Parser, Subcommand};

mod bag;
mod compare;
mod identify;
mod linearize;
mod plan;
mod scenario;
mod sweep;
mod transitions;
mod urdf;
mod values;

/// A failed command: wrong usage (exit 2, usage printed) or a failure (exit 1).
#[derive(Debug)]
pub enum CliError {
    /// Arguments that parse but do not fit (e.g. with the rig file): what is wrong. Printed
    /// with the usage of the subcommand that was run.
    Usage(String),
    /// The command ran and failed.
    Failed(anyhow::Error),
}

impl CliError {
    /// A usage error.
    pub fn usage(problem: impl Into<String>) -> Self {
        CliError::Usage(problem.into())
    }
}

impl From<anyhow::Error> for CliError {
    fn from(e: anyhow::Error) -> Self {
        CliError::Failed(e)
    }
}

impl From<pendulum_bag::BagError> for CliError {
    fn from(e: pendulum_bag::BagError) -> Self {
        CliError::Failed(e.into())
    }
}

/// The pendulum project's offline tool: recordings, planning, sweeps, identification.
///
/// Linearisation, trajectory planning, lockstep swing-up sweeps, comparison of runs with
/// plans, identification and validation of models. No subcommand touches DDS.
///
/// Exit codes: 0 success, 1 failure, 2 usage error. Diagnostics go to stderr, their level
/// from RUST_LOG (default info).
#[derive(Parser, Debug)]
#[command(name = "pendulum", version)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// Every subcommand group.
#[derive(Subcommand, Debug)]
enum Command {
    Bag(bag::BagArgs),
    Linearize(linearize::LinearizeArgs),
    Plan(plan::PlanArgs),
    Transitions(transitions::TransitionsArgs),
    Sweep(sweep::SweepArgs),
    Compare(compare::CompareArgs),
    Identify(identify::IdentifyArgs),
    Validate(identify::ValidateArgs),
    Urdf(urdf::UrdfArgs),
}

impl Command {
    /// Runs the command; returns with the error the subcommand path (`["bag", "info"]`),
    /// whose usage a usage error is printed with.
    fn run(&self) -> Result<(), (Vec<&'static str>, CliError)> {
        let (path, result) = match self {
            Command::Bag(a) => {
                let (sub, r) = bag::run(a);
                (vec!["bag", sub], r)
            }
            Command::Linearize(a) => (vec!["linearize"], linearize::run(a)),
            Command::Plan(a) => (vec!["plan"], plan::run(a)),
            Command::Transitions(a) => (vec!["transitions"], transitions::run(a)),
            Command::Sweep(a) => (vec!["sweep"], sweep::run(a)),
            Command::Compare(a) => (vec!["compare"], compare::run(a)),
            Command::Identify(a) => (vec!["identify"], identify::run(a)),
            Command::Validate(a) => (vec!["validate"], identify::run_validate(a)),
            Command::Urdf(a) => (vec!["urdf"], urdf::run(a)),
        };
        result.map_err(|e| (path, e))
    }
}

/// The usage error `problem` of subcommand `path`, in clap's form (the problem, the
/// subcommand's usage line, the pointer to `--help`).
fn usage_error(path: &[&str], problem: &str) -> clap::Error {
    let mut cmd = Cli::command();
    // Built from the top, so that the usage line reads `pendulum bag info ...`.
    cmd.build();
    let mut sub = cmd;
    for name in path {
        // Every name comes from a parsed Command variant, so each is found; should one not
        // be, the error is still printed, with the parent's usage.
        match sub.find_subcommand(name) {
            Some(s) => sub = s.clone(),
            None => break,
        }
    }
    sub.error(clap::error::ErrorKind::ValueValidation, problem)
}

/// The logger: env_logger behind the `log` facade, to stderr, level from `RUST_LOG` (default
/// `info`; the node libraries that `sweep` and `validate` run by the hundred at `warn`), each
/// line `pendulum: ...` (`pendulum: warning: ...` for warnings), as the CLI's own messages
/// always read.
fn init_logging() {
    let mut b = env_logger::Builder::new();
    b.filter_level(log::LevelFilter::Info);
    for m in ["pendulum_sim", "pendulum_estimator", "pendulum_controller"] {
        b.filter_module(m, log::LevelFilter::Warn);
    }
    b.parse_env(env_logger::Env::default())
        .format(|buf, r| match r.level() {
            log::Level::Info => writeln!(buf, "pendulum: {}", r.args()),
            log::Level::Warn => writeln!(buf, "pendulum: warning: {}", r.args()),
            l => writeln!(buf, "pendulum: {}: {}", l.as_str().to_lowercase(), r.args()),
        })
        .init();
}

fn main() -> ExitCode {
    // Rust ignores SIGPIPE, so printing into a closed pipe (`pendulum plan ... | head -1`)
    // would panic in println!; a command-line tool should end as the shell expects.
    // SAFETY: called first in main, before any thread exists; SIG_DFL is a valid handler.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            // --help and --version go to stdout with exit 0, usage errors to stderr with 2.
            let _ = e.print();
            return ExitCode::from(e.exit_code().clamp(0, 255) as u8);
        }
    };
    init_logging();
    match cli.command.run() {
        Ok(()) => ExitCode::SUCCESS,
        Err((path, CliError::Usage(problem))) => {
            let _ = usage_error(&path, &problem).print();
            ExitCode::from(2)
        }
        Err((_, CliError::Failed(e))) => {
            eprintln!("pendulum: {e:#}");
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// clap's own consistency checks of every argument declaration (names, groups,
    /// requirements, defaults that parse).
    #[test]
    fn the_declaration_is_consistent() {
        Cli::command().debug_assert();
    }

    #[test]
    fn usage_errors_name_the_subcommand() {
        let e = usage_error(&["bag", "summary"], "the problem").to_string();
        assert!(e.contains("the problem"), "{e}");
        assert!(e.contains("pendulum bag summary"), "{e}");
    }
}
