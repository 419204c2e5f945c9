//! The logger of the node binaries: `env_logger` behind the `log` facade, level from
//! `RUST_LOG` (default `info`, RustDDS and ros2-client at `warn`, so their warnings — QoS
//! mismatches, discovery trouble — are seen, except two harmless ones: RustDDS's per-datagram
//! size warning and ros2-client's unset `ROS_DISTRO`), each line prefixed with the program
//! name.
//! Every record that passes the filter is also handed to the sinks registered with
//! [`add_sink`] (the `/rosout` publisher).

use std::io::Write;
use std::sync::{Mutex, OnceLock};

/// Something that takes log records besides stderr (e.g. `/rosout`).
pub trait Sink: Send + Sync {
    /// One record that passed the filter.
    fn log(&self, record: &log::Record<'_>);
}

static SINKS: Mutex<Vec<Box<dyn Sink>>> = Mutex::new(Vec::new());
static PROGRAM: OnceLock<String> = OnceLock::new();

struct Logger {
    inner: env_logger::Logger,
}

impl log::Log for Logger {
    fn enabled(&self, m: &log::Metadata<'_>) -> bool {
        self.inner.enabled(m)
    }

    fn log(&self, record: &log::Record<'_>) {
        if !self.inner.matches(record) {
            return;
        }
        self.inner.log(record);
        // A sink that logs itself must not deadlock: skip the sinks when re-entered.
        if let Ok(sinks) = SINKS.try_lock() {
            for s in sinks.iter() {
                s.log(record);
            }
        }
    }

    fn flush(&self) {
        self.inner.flush();
    }
}

/// Installs the logger for program `name` (e.g. `pendulum-sim`). Idempotent.
pub fn init(name: &str) {
    if PROGRAM.set(name.to_string()).is_err() {
        return;
    }
    let inner = env_logger::Builder::new()
        .filter_level(log::LevelFilter::Info)
        .filter_module("rustdds", log::LevelFilter::Warn)
        // A warning per datagram over 1500 bytes (discovery data): not a problem on loopback.
        .filter_module("rustdds::network::udp_sender", log::LevelFilter::Error)
        .filter_module("ros2_client", log::LevelFilter::Warn)
        // "ROS_DISTRO is not set": the nodes need no ROS installation.
        .filter_module("ros2_client::distributions", log::LevelFilter::Error)
        .parse_env(env_logger::Env::default())
        .format(|buf, r| {
            let prog = PROGRAM.get().map(String::as_str).unwrap_or("pendulum");
            match r.level() {
                log::Level::Info => writeln!(buf, "{prog}: {}", r.args()),
                l => writeln!(buf, "{prog}: {}: {}", l.as_str().to_lowercase(), r.args()),
            }
        })
        .build();
    let max = inner.filter();
    if log::set_boxed_logger(Box::new(Logger { inner })).is_ok() {
        log::set_max_level(max);
    }
}

/// Registers a sink that gets every record passing the filter from now on.
pub fn add_sink(sink: Box<dyn Sink>) {
    if let Ok(mut s) = SINKS.lock() {
        s.push(sink);
    }
}
