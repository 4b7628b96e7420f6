//! Real-time settings a loop process asks for at start: SCHED_FIFO at a priority and all its
//! memory locked. If the system refuses (no privilege, no RLIMIT_RTPRIO), the process reports
//! it and runs on with normal scheduling; it does not die.

/// What was granted.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Granted {
    /// SCHED_FIFO at this priority, or the reason it was refused.
    pub scheduling: Result<i32, String>,
    /// Memory locked, or the reason it was refused.
    pub memory_locked: Result<(), String>,
}

/// Asks for SCHED_FIFO at `priority` (1-99) for the whole process and locks its memory.
/// `priority` 0 asks for nothing and returns `None`.
pub fn request(priority: u8) -> Option<Granted> {
    if priority == 0 {
        return None;
    }
    let priority = i32::from(priority.min(99));
    Some(Granted {
        scheduling: set_fifo(priority).map(|()| priority),
        memory_locked: nix::sys::mman::mlockall(
            nix::sys::mman::MlockAllFlags::MCL_CURRENT | nix::sys::mman::MlockAllFlags::MCL_FUTURE,
        )
        .map_err(|e| format!("mlockall: {e}")),
    })
}

/// Logs what [`request`] got, as the service `name`.
pub fn report(name: &str, granted: &Option<Granted>) {
    let Some(g) = granted else { return };
    match &g.scheduling {
        Ok(p) => tracing::info!("{name}: SCHED_FIFO priority {p}"),
        Err(e) => tracing::warn!(
            "{name}: real-time scheduling refused ({e}); running with normal scheduling"
        ),
    }
    if let Err(e) = &g.memory_locked {
        tracing::warn!("{name}: memory not locked ({e}); page faults may delay the loop");
    }
}

#[allow(unsafe_code)]
fn set_fifo(priority: i32) -> Result<(), String> {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: sched_setscheduler reads the parameter struct we pass by reference and changes
    // only this process's scheduling; pid 0 means the calling process.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc == 0 {
        Ok(())
    } else {
        Err(format!(
            "sched_setscheduler(SCHED_FIFO, {priority}): {}",
            std::io::Error::last_os_error()
        ))
    }
}
