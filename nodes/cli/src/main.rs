//! `pendulum`: the project's command-line tool. One module per subcommand group; `main`
//! only dispatches.
//!
//! | command | what |
//! |---|---|
//! | `pendulum bag recover IN OUT` | rewrite the readable part of a cut-off MCAP into a finished one |
//! | `pendulum bag info FILE` | topics, types, counts, time span, sequence gaps, metadata |
//! | `pendulum bag summary FILE [--settle S] [--ns NS] [--json OUT]` | run summary (see [`bag::summary`]) |
//! | `pendulum bag plot FILE OUT.png [--ns NS]` | cart position, link angles and control of a run |
//! | `pendulum linearize --rig FILE [--equilibrium E] [--lqr]` | A, B at an equilibrium (and the LQR gain) as JSON |
//!
//! Exit codes: 0 success, 1 failure, 2 usage error. No subcommand touches DDS.
//!
//! To add a group (e.g. `linearize`): a module with `pub const USAGE` and
//! `pub fn run(args: &[String]) -> Result<(), CliError>`, and one line in [`COMMANDS`].

use std::process::ExitCode;

mod bag;
mod compare;
mod identify;
mod linearize;
mod plan;
mod scenario;
mod sweep;
mod transitions;

/// A failed command: wrong usage (exit 2, usage printed) or a failure (exit 1).
#[derive(Debug)]
pub enum CliError {
    /// Bad arguments: the problem and the usage text to print.
    Usage {
        /// What is wrong.
        problem: String,
        /// How to call the command.
        usage: String,
    },
    /// The command ran and failed.
    Failed(anyhow::Error),
}

impl CliError {
    /// A usage error with `usage`.
    pub fn usage(problem: impl Into<String>, usage: &str) -> Self {
        CliError::Usage {
            problem: problem.into(),
            usage: usage.to_string(),
        }
    }
}

impl From<anyhow::Error> for CliError {
    fn from(e: anyhow::Error) -> Self {
        CliError::Failed(e)
    }
}

impl From<pendulum_ros::args::ArgError> for CliError {
    fn from(e: pendulum_ros::args::ArgError) -> Self {
        CliError::Usage {
            problem: e.problem,
            usage: e.usage,
        }
    }
}

/// A subcommand group: name, usage, entry point (gets the arguments after its name).
type Command = (
    &'static str,
    &'static str,
    fn(&[String]) -> Result<(), CliError>,
);

/// Every subcommand group.
const COMMANDS: &[Command] = &[
    ("bag", bag::USAGE, bag::run),
    ("linearize", linearize::USAGE, linearize::run),
    ("plan", plan::USAGE, plan::run),
    ("transitions", transitions::USAGE, transitions::run),
    ("sweep", sweep::USAGE, sweep::run),
    ("compare", compare::USAGE, compare::run),
    ("identify", identify::USAGE, identify::run),
    ("validate", identify::VALIDATE_USAGE, identify::run_validate),
];

fn usage() -> String {
    let mut s = String::from("usage: pendulum <command> ...\n\ncommands:\n");
    for (_, u, _) in COMMANDS {
        s.push_str(u);
        s.push('\n');
    }
    s
}

fn main() -> ExitCode {
    // Rust ignores SIGPIPE, so printing into a closed pipe (`pendulum plan ... | head -1`)
    // would panic in println!; a command-line tool should end as the shell expects.
    // SAFETY: called first in main, before any thread exists; SIG_DFL is a valid handler.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let argv: Vec<String> = std::env::args().skip(1).collect();
    let result = match argv.first().map(String::as_str) {
        None => Err(CliError::usage("no command given", &usage())),
        Some("-h" | "--help" | "help") => {
            print!("{}", usage());
            return ExitCode::SUCCESS;
        }
        Some(name) => match COMMANDS.iter().find(|(n, _, _)| *n == name) {
            Some((_, _, run)) => run(&argv[1..]),
            None => Err(CliError::usage(
                format!("unknown command {name:?}"),
                &usage(),
            )),
        },
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(CliError::Usage { problem, usage }) => {
            if problem == "help requested" {
                println!("{usage}");
                return ExitCode::SUCCESS;
            }
            eprintln!("pendulum: {problem}\n\n{usage}");
            ExitCode::from(2)
        }
        Err(CliError::Failed(e)) => {
            eprintln!("pendulum: {e:#}");
            ExitCode::FAILURE
        }
    }
}
