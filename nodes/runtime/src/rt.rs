//! Real-time setup of a loop process, written once for every loop node: SCHED_FIFO when
//! permitted, locked memory, the CPU idle-latency request, CPU affinity and timer slack.
//! Each part can be turned off; [`RtSetup::apply`] reports what it got, for the node's
//! start-up line. Undone when the returned [`RtGuard`] drops (the idle-latency request is
//! released when its file closes).

use std::fmt;
use std::fs::File;
use std::io::Write;

/// What to ask for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RtSetup {
    /// SCHED_FIFO priority 1..=99 for the process's threads created after this, and the
    /// calling one; `None`: normal scheduling.
    pub fifo_priority: Option<i32>,
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)`: no page faults on the loop's memory.
    pub lock_memory: bool,
    /// Hold `/dev/cpu_dma_latency` open at 0 µs while running: the CPUs stay out of deep idle
    /// states, which on an idle machine costs tens to hundreds of µs per wake-up.
    pub idle_latency: bool,
    /// Pin the calling thread to these CPUs (empty: no pinning).
    pub cpus: Vec<usize>,
    /// Timer slack of the calling thread [ns] (the kernel default is 50 000 for normal
    /// threads); `None` leaves it.
    pub timer_slack_ns: Option<u64>,
}

impl Default for RtSetup {
    /// Real time where permitted: FIFO 50, locked memory, idle-latency request, 1 ns slack.
    fn default() -> Self {
        RtSetup {
            fifo_priority: Some(50),
            lock_memory: true,
            idle_latency: true,
            cpus: Vec::new(),
            timer_slack_ns: Some(1),
        }
    }
}

impl RtSetup {
    /// Nothing: normal scheduling, as a process starts.
    pub fn off() -> Self {
        RtSetup {
            fifo_priority: None,
            lock_memory: false,
            idle_latency: false,
            cpus: Vec::new(),
            timer_slack_ns: None,
        }
    }

    /// Applies what is permitted. Failures (no CAP_SYS_NICE, no access to
    /// `/dev/cpu_dma_latency`) are reported in the result, not errors: the node runs anyway.
    pub fn apply(&self) -> RtGuard {
        let mut g = RtGuard::default();
        if let Some(ns) = self.timer_slack_ns {
            // SAFETY: PR_SET_TIMERSLACK takes an unsigned long value; no pointers.
            let r = unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, ns as libc::c_ulong, 0, 0, 0) };
            g.timer_slack_ns = (r == 0).then_some(ns);
        }
        if self.lock_memory {
            // SAFETY: plain flags.
            let r = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
            g.memory_locked = Some(r == 0);
        }
        if !self.cpus.is_empty() {
            // SAFETY: a zeroed cpu_set_t is a valid empty set; CPU_SET writes inside it.
            let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
            for &c in &self.cpus {
                if c < libc::CPU_SETSIZE as usize {
                    // SAFETY: c is inside the set.
                    unsafe { libc::CPU_SET(c, &mut set) };
                }
            }
            // SAFETY: a valid set of the size given, for the calling thread (0).
            let r =
                unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) };
            g.cpus = (r == 0).then(|| self.cpus.clone());
        }
        if let Some(p) = self.fifo_priority {
            let param = libc::sched_param {
                sched_priority: p.clamp(1, 99),
            };
            // SAFETY: a valid sched_param for the calling process.
            let r = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
            g.fifo_priority = (r == 0).then_some(param.sched_priority);
        }
        if self.idle_latency {
            g.idle_latency = std::fs::OpenOptions::new()
                .write(true)
                .open("/dev/cpu_dma_latency")
                .and_then(|mut f| {
                    f.write_all(&0i32.to_ne_bytes())?;
                    Ok(f)
                })
                .ok();
            g.idle_latency_asked = true;
        }
        g
    }
}

/// What [`RtSetup::apply`] obtained; keeps the idle-latency request alive.
#[derive(Debug, Default)]
pub struct RtGuard {
    /// SCHED_FIFO priority obtained.
    pub fifo_priority: Option<i32>,
    /// Whether memory was locked (`None`: not asked).
    pub memory_locked: Option<bool>,
    /// CPUs pinned to.
    pub cpus: Option<Vec<usize>>,
    /// Timer slack set [ns].
    pub timer_slack_ns: Option<u64>,
    idle_latency: Option<File>,
    idle_latency_asked: bool,
}

impl RtGuard {
    /// Whether the CPU idle-latency request is held.
    pub fn idle_latency_held(&self) -> bool {
        self.idle_latency.is_some()
    }

    /// Makes the calling thread a normal one again (e.g. a helper thread that must not
    /// inherit the loop's priority). The idle-latency request stays.
    pub fn demote_current_thread() {
        let param = libc::sched_param { sched_priority: 0 };
        // SAFETY: a valid sched_param for the calling thread.
        unsafe {
            libc::sched_setscheduler(0, libc::SCHED_OTHER, &param);
        }
    }
}

impl fmt::Display for RtGuard {
    /// E.g. `SCHED_FIFO 50, memory locked, idle latency 0 us, slack 1 ns`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut parts = Vec::new();
        parts.push(match self.fifo_priority {
            Some(p) => format!("SCHED_FIFO {p}"),
            None => "normal scheduling".to_string(),
        });
        match self.memory_locked {
            Some(true) => parts.push("memory locked".into()),
            Some(false) => parts.push("memory not locked (mlockall refused)".into()),
            None => {}
        }
        if self.idle_latency_asked {
            parts.push(if self.idle_latency.is_some() {
                "CPU idle latency held at 0 us".into()
            } else {
                "CPU idle latency request refused".into()
            });
        }
        if let Some(c) = &self.cpus {
            parts.push(format!("CPUs {c:?}"));
        }
        if let Some(s) = self.timer_slack_ns {
            parts.push(format!("timer slack {s} ns"));
        }
        write!(f, "{}", parts.join(", "))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn off_asks_for_nothing_and_says_so() {
        let g = RtSetup::off().apply();
        assert_eq!(g.to_string(), "normal scheduling");
        assert!(!g.idle_latency_held());
    }
}
