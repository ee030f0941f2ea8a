//! Real-time scheduling and locked memory for a control loop's thread, where the operating
//! system allows them: a 1 kHz exchange on a host that also builds or simulates must not wait
//! behind other work for a core, nor for a page to come back from swap.
//!
//! The thread asks for `SCHED_FIFO` at [`CONTROL_PRIORITY`] (reset in the processes it starts)
//! and the process for `mlockall` of its present and future pages. Either may be refused (an unprivileged user without an
//! `rtprio` or `memlock` limit, a container without the capability); the refusal is reported,
//! not hidden, and the loop runs on with ordinary scheduling.

use std::fmt;

/// The `SCHED_FIFO` priority a control loop asks for: above ordinary work (which has none),
/// below the kernel's own threaded interrupts (50) so the link's interrupts still come first.
pub const CONTROL_PRIORITY: i32 = 40;

/// What the operating system granted.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RealTimeGrant {
    /// `Ok(priority)` if the thread runs under `SCHED_FIFO`, or why not.
    pub scheduling: Result<i32, String>,
    /// `Ok(())` if the process's memory is locked, or why not.
    pub memory_locked: Result<(), String>,
}

impl RealTimeGrant {
    /// Whether both were granted.
    pub fn granted(&self) -> bool {
        self.scheduling.is_ok() && self.memory_locked.is_ok()
    }
}

impl fmt::Display for RealTimeGrant {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.scheduling {
            Ok(p) => write!(f, "real-time scheduling granted (SCHED_FIFO, priority {p})")?,
            Err(why) => write!(
                f,
                "real-time scheduling refused ({why}; run as root, or give the user an rtprio limit in /etc/security/limits.conf)"
            )?,
        }
        match &self.memory_locked {
            Ok(()) => write!(f, "; memory locked"),
            Err(why) => write!(
                f,
                "; memory not locked ({why}; give the user a memlock limit, or run as root)"
            ),
        }
    }
}

/// Asks for `SCHED_FIFO` for the calling thread and locked memory for the process.
pub fn request_for_this_thread() -> RealTimeGrant {
    let param = libc::sched_param {
        sched_priority: CONTROL_PRIORITY,
    };
    // Reset on fork: a process the thread starts (a simulator, QEMU, a tool) runs under ordinary
    // scheduling, not as real-time work that would compete with this loop.
    let policy = libc::SCHED_FIFO | libc::SCHED_RESET_ON_FORK;
    // SAFETY: `param` is valid for the call; pid 0 is the calling thread.
    let scheduling = if unsafe { libc::sched_setscheduler(0, policy, &param) } == 0 {
        Ok(CONTROL_PRIORITY)
    } else {
        Err(std::io::Error::last_os_error().to_string())
    };
    // SAFETY: mlockall takes only flags.
    let memory_locked = if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error().to_string())
    };
    RealTimeGrant {
        scheduling,
        memory_locked,
    }
}
