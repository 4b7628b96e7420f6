//! Real-time settings a loop process asks for at start: its CPU, SCHED_FIFO at a priority, all
//! its memory locked, `/dev/cpu_dma_latency` held at 0 and its stack prefaulted. If the system
//! refuses (no privilege, no RLIMIT_RTPRIO, no such CPU), the process reports it and runs on;
//! it does not die.

/// Bytes of stack a real-time loop touches before it starts, so that it never page-faults on
/// its own stack later (with all memory locked, touched pages stay resident).
pub const STACK_PREFAULT_BYTES: usize = 256 * 1024;

/// Why the system refused a real-time setting.
#[derive(Debug, thiserror::Error)]
pub enum RealtimeError {
    /// The CPU's index does not fit a CPU set.
    #[error("CPU {cpu} is beyond CPU_SETSIZE")]
    NoSuchCpu {
        /// The CPU asked for.
        cpu: usize,
    },
    /// A system call or device refused.
    #[error("{call}: {source}")]
    Refused {
        /// The call, with its arguments (`mlockall`, `sched_setaffinity(CPU 3)`).
        call: String,
        /// What the system said.
        source: std::io::Error,
    },
}

/// What a real-time loop asked for and got. Hold it for as long as the loop runs: it keeps
/// `/dev/cpu_dma_latency` open (the kernel's PM QoS request ends when the file is closed).
#[derive(Debug)]
pub struct Setup {
    /// SCHED_FIFO at this priority, or the reason it was refused; `None`: not asked for.
    pub scheduling: Option<Result<i32, RealtimeError>>,
    /// Memory locked, or the reason it was refused; `None`: not asked for.
    pub memory_locked: Option<Result<(), RealtimeError>>,
    /// `/dev/cpu_dma_latency` held at 0, or the reason it is not; `None`: not asked for.
    pub dma_latency: Option<Result<std::fs::File, RealtimeError>>,
    /// The loop's stack was prefaulted.
    pub stack_prefaulted: bool,
    /// Pinned to this CPU, or the reason it is not; `None`: not asked for.
    pub pinned: Option<Result<usize, RealtimeError>>,
}

impl Setup {
    /// Bits of [`crate::frames::realtime_bits`] for what was granted.
    pub fn bits(&self) -> u32 {
        use crate::frames::realtime_bits as b;
        let mut bits = 0;
        if matches!(self.scheduling, Some(Ok(_))) {
            bits |= b::FIFO;
        }
        if matches!(self.memory_locked, Some(Ok(()))) {
            bits |= b::MEMORY_LOCKED;
        }
        if matches!(self.dma_latency, Some(Ok(_))) {
            bits |= b::DMA_LATENCY;
        }
        if self.stack_prefaulted {
            bits |= b::STACK_PREFAULTED;
        }
        if matches!(self.pinned, Some(Ok(_))) {
            bits |= b::PINNED;
        }
        bits
    }

    /// The SCHED_FIFO priority granted, 0 if none.
    pub fn priority(&self) -> u32 {
        match self.scheduling {
            Some(Ok(p)) => p as u32,
            _ => 0,
        }
    }

    /// The CPU the loop is pinned to.
    pub fn cpu(&self) -> Option<usize> {
        match self.pinned {
            Some(Ok(c)) => Some(c),
            _ => None,
        }
    }
}

/// Sets up the calling thread for a real-time loop, before the loop starts: pinned to `cpu`
/// if given; and, when `priority` is 1-99, SCHED_FIFO at `priority` (inherited by threads it
/// starts afterwards), the whole process's memory locked, `/dev/cpu_dma_latency` held at 0 and
/// the stack prefaulted (cyclictest's set-up). Refusals are reported in the result, not fatal.
pub fn prepare(priority: u8, cpu: Option<usize>) -> Setup {
    let pinned = cpu.map(|c| set_affinity(c).map(|()| c));
    if priority == 0 {
        return Setup {
            scheduling: None,
            memory_locked: None,
            dma_latency: None,
            stack_prefaulted: false,
            pinned,
        };
    }
    let priority = i32::from(priority.min(99));
    let memory_locked = Some(lock_memory());
    prefault_stack();
    Setup {
        scheduling: Some(set_fifo(priority).map(|()| priority)),
        memory_locked,
        dma_latency: Some(hold_dma_latency()),
        stack_prefaulted: true,
        pinned,
    }
}

/// Logs what [`prepare`] got, one line each, as the service `name`.
pub fn report(name: &str, setup: &Setup) {
    match &setup.pinned {
        Some(Ok(c)) => tracing::info!("{name}: pinned to CPU {c}"),
        Some(Err(e)) => tracing::warn!("{name}: not pinned ({e}); the scheduler places the loop"),
        None => {}
    }
    match &setup.scheduling {
        Some(Ok(p)) => tracing::info!("{name}: SCHED_FIFO priority {p}"),
        Some(Err(e)) => tracing::warn!(
            "{name}: real-time scheduling refused ({e}); running with normal scheduling"
        ),
        None => tracing::info!("{name}: normal scheduling (runtime.realtime_priority = 0)"),
    }
    match &setup.memory_locked {
        Some(Ok(())) => tracing::info!("{name}: memory locked"),
        Some(Err(e)) => {
            tracing::warn!("{name}: memory not locked ({e}); page faults may delay the loop")
        }
        None => {}
    }
    match &setup.dma_latency {
        Some(Ok(_)) => tracing::info!("{name}: /dev/cpu_dma_latency held at 0 us"),
        Some(Err(e)) => tracing::warn!(
            "{name}: /dev/cpu_dma_latency not held ({e}); deep CPU idle states may delay wake-ups"
        ),
        None => {}
    }
    if setup.stack_prefaulted {
        tracing::info!(
            "{name}: {} KiB of stack prefaulted",
            STACK_PREFAULT_BYTES / 1024
        );
    }
}

/// Touches [`STACK_PREFAULT_BYTES`] of the calling thread's stack.
#[inline(never)]
fn prefault_stack() {
    let mut buf = [0u8; STACK_PREFAULT_BYTES];
    // Touch every page (with MCL_ONFAULT a page is locked when first touched).
    for i in (0..STACK_PREFAULT_BYTES).step_by(4096) {
        buf[i] = 1;
    }
    std::hint::black_box(&mut buf);
}

/// Opens `/dev/cpu_dma_latency` and writes 0: the CPUs stay out of idle states with an exit
/// latency above 0 us while the file is open.
fn hold_dma_latency() -> Result<std::fs::File, RealtimeError> {
    use std::io::Write;
    let refused = |source| RealtimeError::Refused {
        call: "/dev/cpu_dma_latency".into(),
        source,
    };
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/cpu_dma_latency")
        .map_err(refused)?;
    f.write_all(&0i32.to_ne_bytes()).map_err(refused)?;
    Ok(f)
}

#[allow(unsafe_code)]
fn set_fifo(priority: i32) -> Result<(), RealtimeError> {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: sched_setscheduler reads the parameter struct we pass by reference and changes
    // only this process's scheduling; pid 0 means the calling process.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc == 0 {
        Ok(())
    } else {
        Err(RealtimeError::Refused {
            call: format!("sched_setscheduler(SCHED_FIFO, {priority})"),
            source: std::io::Error::last_os_error(),
        })
    }
}

/// Puts the calling thread on `cpu` (if given) and at SCHED_FIFO `priority` (0: back to normal
/// scheduling); returns what was granted, in words, for reports ("FIFO 40 on CPU 1", or the
/// refusals).
#[allow(unsafe_code)]
pub fn pin_this_thread(priority: u8, cpu: Option<usize>) -> String {
    let mut words = Vec::new();
    if priority > 0 {
        let p = i32::from(priority.min(99));
        match set_fifo(p) {
            Ok(()) => words.push(format!("FIFO {p}")),
            Err(e) => words.push(format!("normal scheduling ({e})")),
        }
    } else {
        let param = libc::sched_param { sched_priority: 0 };
        // SAFETY: as in `set_fifo`; SCHED_OTHER at 0 is always allowed.
        unsafe { libc::sched_setscheduler(0, libc::SCHED_OTHER, &param) };
        words.push("normal scheduling".to_owned());
    }
    if let Some(cpu) = cpu {
        match set_affinity(cpu) {
            Ok(()) => words.push(format!("on CPU {cpu}")),
            Err(e) => words.push(format!("on any CPU ({e})")),
        }
    }
    words.join(" ")
}

/// Pins the calling thread to `cpu`.
#[allow(unsafe_code)]
pub fn set_affinity(cpu: usize) -> Result<(), RealtimeError> {
    if cpu >= libc::CPU_SETSIZE as usize {
        return Err(RealtimeError::NoSuchCpu { cpu });
    }
    // SAFETY: `set` is a plain bit mask owned by this frame; CPU_ZERO/CPU_SET write inside it
    // (the index is checked above) and sched_setaffinity only reads it. pid 0 is the calling
    // thread.
    let rc = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_ZERO(&mut set);
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(RealtimeError::Refused {
            call: format!("sched_setaffinity(CPU {cpu})"),
            source: std::io::Error::last_os_error(),
        })
    }
}

/// Locks all memory mapped now and later. `MCL_ONFAULT` locks later mappings as their pages are
/// touched instead of populating them whole at `mmap`: a peer's shared-memory segment that the
/// loop thread maps when a peer (re)starts would otherwise be faulted in page by page inside
/// that tick (measured: control 7-27 ticks late whenever the logger or the inference process
/// restarted, with `MCL_CURRENT | MCL_FUTURE`).
#[allow(unsafe_code)]
fn lock_memory() -> Result<(), RealtimeError> {
    // SAFETY: mlockall takes flags only and changes no memory.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE | libc::MCL_ONFAULT) };
    if rc == 0 {
        Ok(())
    } else {
        Err(RealtimeError::Refused {
            call: "mlockall".into(),
            source: std::io::Error::last_os_error(),
        })
    }
}
