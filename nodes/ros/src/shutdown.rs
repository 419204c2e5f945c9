//! SIGINT and SIGTERM as a flag that the node loops poll.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// A flag set by SIGINT or SIGTERM.
#[derive(Clone)]
pub struct Shutdown(Arc<AtomicBool>);

impl Shutdown {
    /// Registers the handlers. A second signal of the same kind still only sets the flag: the
    /// node decides how fast it stops (the recorder must finish its file).
    pub fn install() -> std::io::Result<Self> {
        let flag = Arc::new(AtomicBool::new(false));
        signal_hook::flag::register(signal_hook::consts::SIGINT, Arc::clone(&flag))?;
        signal_hook::flag::register(signal_hook::consts::SIGTERM, Arc::clone(&flag))?;
        Ok(Shutdown(flag))
    }

    /// Whether a signal came.
    pub fn requested(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }

    /// Asks for shutdown from inside the process (e.g. a run length reached).
    pub fn request(&self) {
        self.0.store(true, Ordering::Relaxed)
    }
}
