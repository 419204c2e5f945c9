//! Command-line pieces every node binary shares (clap derive), flattened into each binary's
//! own arguments.

use pendulum_runtime::rt::RtSetup;

use crate::exec::ExecOptions;

/// Real-time setup of a loop node (see `pendulum_runtime::rt`).
#[derive(Debug, Clone, clap::Args)]
pub struct RtArgs {
    /// SCHED_FIFO priority of the loop, 1..=99, when permitted (root or CAP_SYS_NICE);
    /// 0: normal scheduling (the launch scripts ask for 50 in real time).
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(i32).range(0..=99))]
    pub rt_priority: i32,
    /// Do not lock the process's memory (mlockall).
    #[arg(long)]
    pub no_mlock: bool,
    /// Do not hold /dev/cpu_dma_latency at 0 (lets the CPUs enter deep idle states, which
    /// adds wake-up latency).
    #[arg(long)]
    pub no_idle_latency: bool,
    /// Pin the loop to these CPUs, e.g. 1 or 0,1.
    #[arg(long, value_delimiter = ',')]
    pub cpus: Vec<usize>,
}

impl RtArgs {
    /// The setup these arguments ask for.
    pub fn setup(&self) -> RtSetup {
        RtSetup {
            fifo_priority: (self.rt_priority > 0).then_some(self.rt_priority),
            lock_memory: !self.no_mlock,
            idle_latency: !self.no_idle_latency,
            cpus: self.cpus.clone(),
            timer_slack_ns: Some(1),
        }
    }
}

/// The ROS side of a node binary.
#[derive(Debug, Clone, clap::Args)]
pub struct RosArgs {
    /// Take the time from /clock (rosgraph_msgs/Clock), as ROS's use_sim_time.
    #[arg(long)]
    pub use_sim_time: bool,
}

impl RosArgs {
    /// Executor options of these arguments with real-time setup `rt`.
    pub fn exec_options(&self, rt: RtSetup) -> ExecOptions {
        ExecOptions {
            use_sim_time: self.use_sim_time,
            rt,
            ..ExecOptions::default()
        }
    }
}

pub use pendulum_runtime::cli::*;
