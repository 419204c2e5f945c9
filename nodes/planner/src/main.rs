//! `pendulum-planner`: the planner node (see the crate doc for its topics and cache).

use clap::Parser;
use pendulum_planner::cli::{launch, PlannerArgs};

/// Plans the transition given here at start-up (or loads it from the plan cache) and
/// publishes it on /<ns>/plan (pendulum_msgs/Plan; reliable, transient-local, keep-last 1: a
/// controller that joins later still gets it). A Plan message with empty `times` on
/// /<ns>/plan_request asks for another transition (its from/to/input_weight/intervals/scheme
/// are read).
#[derive(Parser, Debug)]
#[command(name = "pendulum-planner", version)]
struct Cli {
    #[command(flatten)]
    planner: PlannerArgs,
}

fn main() -> std::process::ExitCode {
    // Not a loop node: normal scheduling.
    pendulum_ros::exec::main("pendulum-planner", |c: Cli| {
        Ok((vec![launch(&c.planner)?], Default::default()))
    })
}
