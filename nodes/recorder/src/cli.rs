//! The recorder's command line (feature `cli`): its arguments, and the node they launch on
//! the output file this opens.

use std::collections::BTreeMap;
use std::path::PathBuf;

use pendulum_runtime::cli as parse;
use pendulum_runtime::topics;
use pendulum_runtime::Launch;

use crate::node::{recorded_topics, RecorderNode};
use crate::BagWriter;

/// Records the rig's topics to an MCAP file that ROS 2 tools read (rosbag2's ros2 profile:
/// schemas, CDR messages, QoS metadata), until SIGINT/SIGTERM or --duration; then prints
/// the per-topic message, gap and duplicate counts.
#[derive(clap::Args, Debug, Clone)]
pub struct RecorderArgs {
    /// Output file (an existing file is never overwritten).
    #[arg(long)]
    pub out: PathBuf,
    /// Topic namespace.
    #[arg(long, default_value = topics::CART_PENDULUM)]
    pub ns: String,
    /// Run description for the metadata record `run`, as K=V,K=V,... (e.g.
    /// scenario=balance,rig=triple); the command line and namespace are added.
    #[arg(long, value_parser = parse_meta)]
    pub meta: Option<BTreeMap<String, String>>,
    /// Stop after this many seconds (default: until SIGINT/SIGTERM).
    #[arg(long, value_parser = parse::positive)]
    pub duration: Option<f64>,
}

/// `K=V,K=V,…` (see [`crate::parse_key_values`]).
pub fn parse_meta(s: &str) -> Result<BTreeMap<String, String>, String> {
    crate::parse_key_values(s)
}

/// The recorder node of `a`, writing to the file `--out` (created here: an existing file or a
/// path that cannot be created is an error naming it).
pub fn launch(a: &RecorderArgs) -> anyhow::Result<Launch> {
    let mut meta = a.meta.clone().unwrap_or_default();
    let command_line: Vec<String> = std::env::args().collect();
    meta.entry("command_line".into())
        .or_insert_with(|| command_line.join(" "));
    // The file I/O on a writer thread: a stalled disk does not stall reception.
    let writer = BagWriter::spooled(&a.out)?;
    let node = RecorderNode::new(&a.ns, writer, meta, a.duration)?;
    // Not the file: scripts wait for "recording" (logged once subscribed), which a path may
    // contain.
    Ok(Launch::new(
        node,
        format!(
            "{} topics under /{}",
            recorded_topics(&a.ns).len(),
            topics::RigTopics::new(&a.ns).namespace(),
        ),
    ))
}
