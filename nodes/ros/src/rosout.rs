//! `/rosout` (`rcl_interfaces/msg/Log`) from the node's logging, as rclcpp and rclpy nodes
//! publish it.
//!
//! Every [`RosNode`](crate::RosNode) has a `/rosout` writer with the QoS of rcl's
//! `rcl_qos_profile_rosout_default` (reliable, transient local, keep last 1000, lifespan
//! 10 s), so that a subscriber that joins late still gets the recent records, the start-up
//! lines among them. [`install`] adds a [`logging`](crate::logging) sink: the logging thread
//! only formats the record and hands it to a bounded queue without waiting; when the queue is
//! full the record is dropped and counted ([`dropped`]). A thread of its own publishes the
//! queue, each record under the logger name of its node (`cart_pendulum.controller` for
//! `/cart_pendulum/controller`, as rcl names node loggers): a record whose message starts
//! with a node's fully qualified name and a colon (the executor's lines) goes to that node,
//! any other to the first node of the process. Records logged before the process has a node
//! wait in the queue until it has one.
//!
//! The stamp is the system time of the record (rcl stamps with the system clock too).

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Mutex, Weak};
use std::time::Duration;

use ros2_client::builtin_interfaces::Time;
use ros2_client::log::Log;
use ros2_client::qos::{Durability, History, Reliability, WhenFull};
use ros2_client::{MessageTypeName, Name, QosProfile};

use crate::logging::Sink;
use crate::RosError;

/// Records the queue holds while the publishing thread catches up (or before the process has
/// a node); past that, records are dropped and counted.
pub const QUEUE: usize = 1024;

/// rcl's `/rosout` QoS: reliable, transient local, keep last 1000, lifespan 10 s. The writer
/// does not wait when its window is full (the publishing thread would stall the queue).
pub fn qos() -> QosProfile {
    QosProfile::publisher_default()
        .reliability(Reliability::Reliable {
            when_full: WhenFull::Fail,
        })
        .durability(Durability::TransientLocal)
        .history(History::KeepLast { depth: 1000 })
        .lifespan(Some(Duration::from_secs(10)))
}

/// The `/rosout` writer of one node.
pub(crate) struct NodeRosout {
    /// Fully qualified node name, e.g. `/cart_pendulum/controller`.
    full_name: String,
    /// rcl's logger name of the node, e.g. `cart_pendulum.controller`.
    logger: String,
    writer: ros2_client::Publisher<Log>,
}

/// The logger name rcl gives node `full_name`: the namespace without its leading slash,
/// dots for slashes, then the node's base name (`/a/b/node` -> `a.b.node`, `/node` -> `node`).
pub fn logger_name(full_name: &str) -> String {
    full_name.trim_start_matches('/').replace('/', ".")
}

/// Creates the `/rosout` writer of `node` (named `full_name`) and makes it known to the
/// publishing thread. The returned handle keeps the writer: when it is dropped (the node
/// went away) its records go to another node.
pub(crate) fn attach(
    node: &mut ros2_client::Node,
    full_name: &str,
) -> Result<Arc<NodeRosout>, RosError> {
    let dds = |e: String| RosError::Dds {
        what: "/rosout writer".into(),
        reason: e,
    };
    let q = qos();
    let topic = node
        .create_topic(
            &Name::new("/", "rosout").map_err(|e| dds(format!("{e:?}")))?,
            MessageTypeName::new("rcl_interfaces", "Log"),
            &q,
        )
        .map_err(|e| dds(e.to_string()))?;
    let writer = node
        .create_publisher::<Log>(&topic, Some(q))
        .map_err(|e| dds(e.to_string()))?;
    let r = Arc::new(NodeRosout {
        full_name: full_name.to_string(),
        logger: logger_name(full_name),
        writer,
    });
    if let Ok(mut nodes) = NODES.lock() {
        nodes.retain(|w| w.strong_count() > 0);
        nodes.push(Arc::downgrade(&r));
    }
    Ok(r)
}

/// The nodes of the process that have a `/rosout` writer, in creation order.
static NODES: Mutex<Vec<Weak<NodeRosout>>> = Mutex::new(Vec::new());
static INSTALLED: AtomicBool = AtomicBool::new(false);
static DROPPED: AtomicU64 = AtomicU64::new(0);

/// Records dropped because the queue was full (or could not be published).
pub fn dropped() -> u64 {
    DROPPED.load(Ordering::Relaxed)
}

/// One formatted record on its way to `/rosout`.
struct Record {
    stamp: Time,
    level: u8,
    msg: String,
    file: String,
    function: String,
    line: u32,
}

/// The logging sink: formats, queues without waiting, counts what does not fit.
struct RosoutSink {
    queue: SyncSender<Record>,
}

/// rcl's severity of a `log` level (Trace has none: it is sent as Debug).
fn level(l: log::Level) -> u8 {
    match l {
        log::Level::Error => Log::ERROR,
        log::Level::Warn => Log::WARN,
        log::Level::Info => Log::INFO,
        log::Level::Debug | log::Level::Trace => Log::DEBUG,
    }
}

impl Sink for RosoutSink {
    fn log(&self, record: &log::Record<'_>) {
        // Our own module's records (a failed publish) would loop back: stderr only.
        if record.target().starts_with(module_path!()) {
            return;
        }
        let r = Record {
            stamp: Time::now(),
            level: level(record.level()),
            msg: record.args().to_string(),
            file: record.file().unwrap_or_default().to_string(),
            function: record.module_path().unwrap_or_default().to_string(),
            line: record.line().unwrap_or(0),
        };
        match self.queue.try_send(r) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                DROPPED.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

/// The node a record goes to: the one whose full name prefixes the message (`/ns/node: ...`),
/// else the first live one.
fn route(nodes: &[Arc<NodeRosout>], msg: &str) -> Option<Arc<NodeRosout>> {
    nodes
        .iter()
        .find(|n| {
            msg.strip_prefix(n.full_name.as_str())
                .is_some_and(|rest| rest.starts_with(':'))
        })
        .or_else(|| nodes.first())
        .cloned()
}

fn live_nodes() -> Vec<Arc<NodeRosout>> {
    NODES
        .lock()
        .map(|n| n.iter().filter_map(Weak::upgrade).collect())
        .unwrap_or_default()
}

/// The publishing thread: takes the queue in order; a record waits until the process has a
/// node. Reports drops as a warning record of its own once they stop growing.
fn publish_loop(queue: Receiver<Record>) {
    let mut reported = 0u64;
    let mut pending: Option<Record> = None;
    loop {
        let r = match pending.take() {
            Some(r) => r,
            None => match queue.recv_timeout(Duration::from_millis(500)) {
                Ok(r) => r,
                Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {
                    let d = dropped();
                    if d > reported {
                        reported = d;
                        Record {
                            stamp: Time::now(),
                            level: Log::WARN,
                            msg: format!("/rosout: {d} log record(s) dropped so far (queue full)"),
                            file: file!().to_string(),
                            function: module_path!().to_string(),
                            line: line!(),
                        }
                    } else {
                        continue;
                    }
                }
                Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => return,
            },
        };
        let nodes = live_nodes();
        let Some(node) = route(&nodes, &r.msg) else {
            // No node yet: hold the record (the queue behind it fills and drops meanwhile).
            pending = Some(r);
            std::thread::sleep(Duration::from_millis(20));
            continue;
        };
        let log = Log {
            stamp: r.stamp,
            level: r.level,
            name: node.logger.clone(),
            msg: r.msg,
            file: r.file,
            function: r.function,
            line: r.line,
        };
        if node.writer.publish(log).is_err() {
            DROPPED.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// Sends the process's log records to `/rosout` from now on (see the module doc). Idempotent;
/// a failure to start the thread is logged and leaves logging to stderr only.
pub fn install() {
    if INSTALLED.swap(true, Ordering::SeqCst) {
        return;
    }
    let (tx, rx) = sync_channel(QUEUE);
    match std::thread::Builder::new()
        .name("rosout".into())
        .spawn(move || publish_loop(rx))
    {
        Ok(_) => crate::logging::add_sink(Box::new(RosoutSink { queue: tx })),
        Err(e) => log::warn!("/rosout disabled: cannot start its thread: {e}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn logger_names_follow_rcl() {
        assert_eq!(
            logger_name("/cart_pendulum/controller"),
            "cart_pendulum.controller"
        );
        assert_eq!(logger_name("/talker"), "talker");
        assert_eq!(logger_name("/a/b/c"), "a.b.c");
    }

    #[test]
    fn levels_map_to_rcl_severities() {
        assert_eq!(level(log::Level::Error), 40);
        assert_eq!(level(log::Level::Warn), 30);
        assert_eq!(level(log::Level::Info), 20);
        assert_eq!(level(log::Level::Debug), 10);
        assert_eq!(level(log::Level::Trace), 10);
    }
}
