//! `pendulum-deadbeat-report`: figures of merit and a plot of a recorded rotary-pendulum
//! scenario (see `pendulum_deadbeat::report_cli`). Exit code 0, 1 when --check fails, 2 on an
//! error.

use clap::Parser;
use pendulum_deadbeat::report_cli::{run, ReportArgs};

fn main() -> std::process::ExitCode {
    pendulum_ros::logging::init("pendulum-deadbeat-report");
    match run(ReportArgs::parse()) {
        Ok(true) => std::process::ExitCode::SUCCESS,
        Ok(false) => std::process::ExitCode::FAILURE,
        Err(e) => {
            log::error!("{e:#}");
            std::process::ExitCode::from(2)
        }
    }
}
