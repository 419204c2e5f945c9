//! How a node asks to be started: the node and what its executor should wait for first.
//! Made by each node crate's `cli::launch` from its command-line arguments, and run by any
//! DDS executor (a node binary or a container).

use crate::node::AnyNode;

/// A condition to meet before the node starts.
#[derive(Debug, Clone, PartialEq)]
pub enum Wait {
    /// At least `count` subscribers of the node's output on `topic`.
    Subscribers {
        /// Topic.
        topic: String,
        /// How many.
        count: usize,
    },
    /// At least `count` publishers of the node's input on `topic`.
    Publishers {
        /// Topic.
        topic: String,
        /// How many.
        count: usize,
    },
}

/// A node ready to be run, with its start-up requirements.
pub struct Launch {
    /// The node.
    pub node: Box<dyn AnyNode>,
    /// Conditions to meet before it starts.
    pub wait: Vec<Wait>,
    /// Give up waiting after this long [s] and start anyway.
    pub wait_timeout_s: f64,
    /// After the conditions are met, wait this long more [s].
    pub start_delay_s: f64,
    /// The node's clock is `/clock` (ROS `use_sim_time`), whatever the command line says.
    pub use_sim_time: bool,
    /// One line for the start-up log: what the node is doing.
    pub summary: String,
}

impl std::fmt::Debug for Launch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Launch")
            .field("node", &self.node.name())
            .field("wait", &self.wait)
            .field("use_sim_time", &self.use_sim_time)
            .field("summary", &self.summary)
            .finish()
    }
}

impl Launch {
    /// `node`, started at once, with `summary`.
    pub fn new<N: AnyNode>(node: N, summary: impl Into<String>) -> Self {
        Launch {
            node: Box::new(node),
            wait: Vec::new(),
            wait_timeout_s: 20.0,
            start_delay_s: 0.0,
            use_sim_time: false,
            summary: summary.into(),
        }
    }
}
