//! `bilateral doctor`: whether this PC can run the 1 kHz loops, one line per check (pass, warn
//! or fail, with the fix). The facts are read from a root directory (`/` normally; a faked one
//! in tests) and the process's own limits, then judged by pure functions, so every verdict is
//! tested without changing the kernel. Warnings do not make the PC unfit; a failure does (exit
//! code 1).

use shared::config::DeviceBackend;
use shared::witness::{Record, Settings, LATE_NS};
use shared::Config;
use std::fmt;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Arguments of `bilateral doctor`.
#[derive(Debug, clap::Args)]
pub struct DoctorArgs {
    /// Seconds of the timing witness run (0: skip it).
    #[arg(long, default_value_t = 10.0, value_parser = shared::arg_range::within(0.0, 600.0, "s"))]
    pub witness_seconds: f64,
    /// Root directory to read the system's facts from (tests point it at a faked one).
    #[arg(long, default_value = "/", hide = true)]
    pub root: PathBuf,
}

/// A check's verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Level {
    /// Fit.
    Pass,
    /// Runs, but the loops will be later than they could be.
    Warn,
    /// The runtime cannot run as configured.
    Fail,
}

impl fmt::Display for Level {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Pass => "pass",
            Self::Warn => "warn",
            Self::Fail => "FAIL",
        })
    }
}

/// One line of the report.
#[derive(Debug, Clone, PartialEq)]
pub struct Check {
    /// What was checked.
    pub name: &'static str,
    /// The verdict.
    pub level: Level,
    /// What was found.
    pub finding: String,
    /// How to fix it (for a warning or a failure).
    pub fix: Option<String>,
}

fn check(name: &'static str, level: Level, finding: String, fix: Option<String>) -> Check {
    Check {
        name,
        level,
        finding,
        fix,
    }
}

/// What the doctor reads about the system.
#[derive(Debug)]
pub struct Facts {
    /// `/sys/kernel/realtime` says 1 (a PREEMPT_RT kernel).
    pub realtime_flag: bool,
    /// `/proc/version`.
    pub kernel_version: String,
    /// `/proc/cmdline`.
    pub cmdline: String,
    /// `/sys/devices/system/cpu/isolated`.
    pub isolated: String,
    /// The scaling governor of each CPU that exposes one.
    pub governors: Vec<String>,
    /// Effective user id.
    pub euid: u32,
    /// `CapEff` of the process (`/proc/self/status`).
    pub capabilities: u64,
    /// Soft limit of `RLIMIT_RTPRIO` (`/proc/self/limits`; `None`: unlimited).
    pub rtprio_limit: Option<u64>,
    /// Soft limit of `RLIMIT_MEMLOCK` in bytes (`None`: unlimited).
    pub memlock_limit: Option<u64>,
    /// `/dev/cpu_dma_latency`: `None` absent, `Some(false)` present but not writable.
    pub dma_latency_writable: Option<bool>,
    /// The ONNX Runtime library found, or why not.
    pub onnxruntime: Result<PathBuf, onnx_policy::runtime::RuntimeError>,
    /// The Touch library when the device backend is `touch`: found, or why not.
    pub touch: Option<Result<PathBuf, TouchNotFound>>,
    /// iceoryx2 files of the configured prefix in `/dev/shm`.
    pub prefix_files: usize,
    /// Dead iceoryx2 nodes under the prefix (only on the live system).
    pub dead_nodes: Option<usize>,
}

const CAP_IPC_LOCK: u32 = 14;
const CAP_SYS_NICE: u32 = 23;

/// Memory the runtime's processes lock (beyond it, mlockall fails): 256 MiB.
const MEMLOCK_NEEDED: u64 = 256 << 20;

fn read(root: &Path, path: &str) -> String {
    std::fs::read_to_string(root.join(path.trim_start_matches('/')))
        .unwrap_or_default()
        .trim()
        .to_owned()
}

/// A soft limit from `/proc/self/limits` ("Max realtime priority  0  0"): `None` unlimited.
fn limit(limits: &str, name: &str) -> Option<u64> {
    let line = limits.lines().find(|l| l.starts_with(name))?;
    let soft = line[name.len()..].split_whitespace().next()?;
    soft.parse().ok()
}

impl Facts {
    /// Reads the facts under `root` for `config`; `live` adds what only the running system can
    /// say (dead iceoryx2 nodes, a write to `/dev/cpu_dma_latency`).
    pub fn gather(root: &Path, config: &Config, live: bool) -> Self {
        let status = read(root, "/proc/self/status");
        let capabilities = status
            .lines()
            .find_map(|l| l.strip_prefix("CapEff:"))
            .and_then(|v| u64::from_str_radix(v.trim(), 16).ok())
            .unwrap_or(0);
        let euid = status
            .lines()
            .find_map(|l| l.strip_prefix("Uid:"))
            .and_then(|v| v.split_whitespace().nth(1)?.parse().ok())
            .unwrap_or(u32::MAX);
        let limits = read(root, "/proc/self/limits");
        let unlimited_or = |name: &str| -> Option<u64> {
            let line = limits.lines().find(|l| l.starts_with(name))?;
            if line[name.len()..].split_whitespace().next() == Some("unlimited") {
                None
            } else {
                Some(limit(&limits, name).unwrap_or(0))
            }
        };
        let mut governors = Vec::new();
        if let Ok(dir) = std::fs::read_dir(root.join("sys/devices/system/cpu")) {
            let mut cpus: Vec<PathBuf> = dir
                .flatten()
                .map(|e| e.path())
                .filter(|p| {
                    p.file_name()
                        .and_then(|n| n.to_str())
                        .is_some_and(|n| n.starts_with("cpu") && n[3..].parse::<u32>().is_ok())
                })
                .collect();
            cpus.sort();
            for cpu in cpus {
                if let Ok(g) = std::fs::read_to_string(cpu.join("cpufreq/scaling_governor")) {
                    governors.push(g.trim().to_owned());
                }
            }
        }
        let dma = root.join("dev/cpu_dma_latency");
        let dma_latency_writable = dma.exists().then(|| {
            if live {
                std::fs::OpenOptions::new().write(true).open(&dma).is_ok()
            } else {
                std::fs::metadata(&dma).is_ok_and(|m| !m.permissions().readonly())
            }
        });
        let onnxruntime = onnx_policy::runtime::find_library(config.inference.library());
        let touch = (config.device.backend == DeviceBackend::Touch)
            .then(|| find_touch(root, &config.device.touch.library));
        let prefix = &config.runtime.prefix;
        let prefix_files = shared::shm::prefix_files(&root.join("dev/shm"), prefix).len();
        let dead_nodes = if live {
            shared::ipc::dead_nodes(prefix).ok()
        } else {
            None
        };
        Self {
            realtime_flag: read(root, "/sys/kernel/realtime") == "1",
            kernel_version: read(root, "/proc/version"),
            cmdline: read(root, "/proc/cmdline"),
            isolated: read(root, "/sys/devices/system/cpu/isolated"),
            governors,
            euid,
            capabilities,
            rtprio_limit: unlimited_or("Max realtime priority"),
            memlock_limit: unlimited_or("Max locked memory"),
            dma_latency_writable,
            onnxruntime,
            touch,
            prefix_files,
            dead_nodes,
        }
    }

    fn has_capability(&self, bit: u32) -> bool {
        self.euid == 0 || self.capabilities & (1 << bit) != 0
    }
}

/// Where the Touch library was looked for in vain.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TouchNotFound {
    /// A path given that is no file.
    #[error("{0} does not exist")]
    NoSuchFile(String),
    /// A bare name in none of the linker's directories.
    #[error("{library} is not in {}", dirs.join(", "))]
    NotInDirs {
        /// The name.
        library: String,
        /// The directories looked in.
        dirs: Vec<String>,
    },
}

/// The Touch library as the device would load it: a path as given, a bare name from the
/// dynamic linker's usual directories.
fn find_touch(root: &Path, library: &str) -> Result<PathBuf, TouchNotFound> {
    if library.contains('/') {
        let p = root.join(library.trim_start_matches('/'));
        return if p.is_file() {
            Ok(PathBuf::from(library))
        } else {
            Err(TouchNotFound::NoSuchFile(library.to_owned()))
        };
    }
    let mut dirs: Vec<String> = std::env::var("LD_LIBRARY_PATH")
        .unwrap_or_default()
        .split(':')
        .filter(|d| !d.is_empty())
        .map(str::to_owned)
        .collect();
    dirs.extend(
        [
            "/usr/lib",
            "/usr/lib64",
            "/usr/local/lib",
            "/usr/lib/x86_64-linux-gnu",
        ]
        .map(str::to_owned),
    );
    dirs.iter()
        .map(|d| Path::new(d).join(library))
        .find(|p| root.join(p.strip_prefix("/").unwrap_or(p)).is_file())
        .ok_or_else(|| TouchNotFound::NotInDirs {
            library: library.to_owned(),
            dirs: dirs.clone(),
        })
}

/// Judges `facts` (and the witness run, if there was one) for `config`.
pub fn judge(facts: &Facts, config: &Config, witness: Option<&Record>) -> Vec<Check> {
    let mut out = Vec::new();
    let version = facts.kernel_version.as_str();
    out.push(if facts.realtime_flag || version.contains("PREEMPT_RT") {
        check("kernel preemption", Level::Pass, "PREEMPT_RT".into(), None)
    } else {
        let model = if version.contains("PREEMPT_DYNAMIC") {
            "PREEMPT_DYNAMIC (not PREEMPT_RT)"
        } else if version.contains("PREEMPT") {
            "PREEMPT (low-latency desktop, not PREEMPT_RT)"
        } else {
            "no forced preemption (server kernel)"
        };
        check(
            "kernel preemption",
            Level::Warn,
            model.into(),
            Some("boot a PREEMPT_RT kernel (Debian: apt install linux-image-rt-amd64) for bounded latency".into()),
        )
    });

    // The priority the config asks for, or (when it asks for none) the process tests' 40.
    let priority = u64::from(witness_priority(config));
    let may_fifo =
        facts.has_capability(CAP_SYS_NICE) || facts.rtprio_limit.is_none_or(|l| l >= priority);
    let may_lock = facts.has_capability(CAP_IPC_LOCK)
        || facts.memlock_limit.is_none_or(|l| l >= MEMLOCK_NEEDED);
    let rt_level = if config.runtime.realtime_priority == 0 {
        Level::Warn
    } else {
        Level::Fail
    };
    let limit_text = |l: Option<u64>| l.map_or("unlimited".into(), |v| v.to_string());
    out.push(if may_fifo {
        check(
            "real-time priority",
            Level::Pass,
            format!(
                "SCHED_FIFO {priority} allowed (uid {}, RLIMIT_RTPRIO {})",
                facts.euid,
                limit_text(facts.rtprio_limit)
            ),
            None,
        )
    } else {
        check(
            "real-time priority",
            rt_level,
            format!(
                "SCHED_FIFO {priority} refused: no CAP_SYS_NICE and RLIMIT_RTPRIO {}",
                limit_text(facts.rtprio_limit)
            ),
            Some("run under the systemd units (deploy/install.sh), or give the user rtprio 99 in /etc/security/limits.d/".into()),
        )
    });
    out.push(if may_lock {
        check(
            "memory locking",
            Level::Pass,
            format!(
                "mlockall allowed (RLIMIT_MEMLOCK {})",
                facts
                    .memlock_limit
                    .map_or("unlimited".into(), |v| format!("{} MiB", v >> 20))
            ),
            None,
        )
    } else {
        check(
            "memory locking",
            rt_level,
            format!(
                "mlockall would fail: no CAP_IPC_LOCK and RLIMIT_MEMLOCK {} KiB",
                facts.memlock_limit.unwrap_or(0) >> 10
            ),
            Some("run under the systemd units (AmbientCapabilities=CAP_IPC_LOCK), or set memlock unlimited in /etc/security/limits.d/".into()),
        )
    });

    let param = |key: &str| {
        facts
            .cmdline
            .split_whitespace()
            .find_map(|w| w.strip_prefix(key))
            .map(str::to_owned)
    };
    let isolated = if facts.isolated.is_empty() {
        param("isolcpus=")
    } else {
        Some(facts.isolated.clone())
    };
    out.push(match isolated {
        Some(cpus) => check(
            "isolated CPUs",
            Level::Pass,
            format!(
                "isolated {cpus}, nohz_full {}",
                param("nohz_full=").unwrap_or_else(|| "not set".into())
            ),
            None,
        ),
        None => check(
            "isolated CPUs",
            Level::Warn,
            "none: the loops share their CPUs with everything else".into(),
            Some("boot with isolcpus=1 nohz_full=1 rcu_nocbs=1 and set runtime.device_cpu = 1 (the units' CPUAffinity)".into()),
        ),
    });

    let slow: Vec<&String> = facts
        .governors
        .iter()
        .filter(|g| *g != "performance")
        .collect();
    out.push(if facts.governors.is_empty() {
        check(
            "CPU frequency governor",
            Level::Pass,
            "no frequency scaling exposed (fixed frequency or a virtual machine)".into(),
            None,
        )
    } else if slow.is_empty() {
        check(
            "CPU frequency governor",
            Level::Pass,
            format!("performance on all {} CPUs", facts.governors.len()),
            None,
        )
    } else {
        check(
            "CPU frequency governor",
            Level::Warn,
            format!(
                "{} of {} CPUs not at performance ({})",
                slow.len(),
                facts.governors.len(),
                slow[0]
            ),
            Some("cpupower frequency-set -g performance".into()),
        )
    });

    out.push(match facts.dma_latency_writable {
        Some(true) => check(
            "/dev/cpu_dma_latency",
            Level::Pass,
            "writable: device and control hold it at 0 while running".into(),
            None,
        ),
        Some(false) => check(
            "/dev/cpu_dma_latency",
            Level::Warn,
            "present but not writable by this user: deep idle states stay allowed".into(),
            Some(
                "run as the deployment's user under the units (they run as root-granted bilateral)"
                    .into(),
            ),
        ),
        None => check(
            "/dev/cpu_dma_latency",
            Level::Warn,
            "absent: idle states cannot be held off".into(),
            Some("a kernel with CONFIG_PM_QOS (every distribution kernel has it)".into()),
        ),
    });

    out.push(match witness {
        None => check(
            "timing witness",
            Level::Warn,
            "not run (--witness-seconds 0)".into(),
            None,
        ),
        Some(r) => {
            let n = r.ticks.len().max(1);
            let late = r.late(LATE_NS) as u64 + r.skipped();
            let share = late as f64 / n as f64;
            let level = if share > 0.01 {
                Level::Fail
            } else if late > 0 {
                Level::Warn
            } else {
                Level::Pass
            };
            check(
                "timing witness",
                level,
                format!(
                    "{} ticks at {}: {late} deadlines missed by more than 300 us ({:.2} %); lateness {}; {}",
                    r.ticks.len(),
                    r.granted,
                    100.0 * share,
                    shared::timing::format_us(&r.lateness()),
                    histogram(r)
                ),
                (level != Level::Pass).then(|| {
                    "the host is late on its own: isolate a CPU for the device, use a PREEMPT_RT kernel, stop other load (a shared VM cannot be fixed from inside)".into()
                }),
            )
        }
    });

    out.push(match &facts.onnxruntime {
        Ok(p) => check(
            "ONNX Runtime library",
            Level::Pass,
            p.display().to_string(),
            None,
        ),
        Err(e) => check(
            "ONNX Runtime library",
            Level::Fail,
            e.to_string(),
            Some("bash deploy/fetch-onnxruntime.sh, or set inference.onnxruntime_library".into()),
        ),
    });
    if let Some(touch) = &facts.touch {
        out.push(match touch {
            Ok(p) => check("Touch library", Level::Pass, p.display().to_string(), None),
            Err(e) => check(
                "Touch library",
                Level::Fail,
                e.to_string(),
                Some(
                    "install OpenHaptics (libHD.so) or set device.touch.library to its path".into(),
                ),
            ),
        });
    }

    let prefix = &config.runtime.prefix;
    out.push(match facts.dead_nodes {
        Some(n) if n > 0 => check(
            "leftover iceoryx2 files",
            Level::Warn,
            format!(
                "{n} dead nodes of prefix {prefix} ({} files)",
                facts.prefix_files
            ),
            Some(format!(
                "the next service to start cleans them; with nothing running: rm /dev/shm/{prefix}*"
            )),
        ),
        _ => check(
            "leftover iceoryx2 files",
            Level::Pass,
            format!(
                "no dead nodes of prefix {prefix} ({} files)",
                facts.prefix_files
            ),
            None,
        ),
    });
    out
}

/// The witness's lateness as a histogram: "<10 us 9812, <50 us 170, <100 us 12, ...".
fn histogram(r: &Record) -> String {
    const EDGES: [u64; 5] = [10_000, 50_000, 100_000, 300_000, 1_000_000];
    let mut counts = [0usize; 6];
    for t in &r.ticks {
        let l = t.lateness_ns();
        let i = EDGES.iter().position(|e| l < *e).unwrap_or(EDGES.len());
        counts[i] += 1;
    }
    let mut parts: Vec<String> = EDGES
        .iter()
        .zip(&counts)
        .map(|(e, c)| format!("<{} us {c}", e / 1000))
        .collect();
    parts.push(format!(">=1000 us {}", counts[5]));
    parts.join(", ")
}

/// The SCHED_FIFO priority checked and given to the witness: the config's, else 40.
fn witness_priority(config: &Config) -> u8 {
    if config.runtime.realtime_priority == 0 {
        40
    } else {
        config.runtime.realtime_priority
    }
}

/// Prints the report; the exit code is 1 when any check failed.
pub fn run(args: &DoctorArgs, config: &Config) -> anyhow::Result<ExitCode> {
    let live = args.root == Path::new("/");
    let facts = Facts::gather(&args.root, config, live);
    let witness = (args.witness_seconds > 0.0).then(|| {
        let period = shared::units::nanos_from_seconds(config.control.period_s);
        let priority = witness_priority(config);
        shared::witness::run_for(
            Settings::new(
                period,
                priority,
                config.runtime.device_cpu,
                args.witness_seconds,
            ),
            std::time::Duration::from_secs_f64(args.witness_seconds),
        )
    });
    let checks = judge(&facts, config, witness.as_ref());
    print!("{}", report(&checks));
    let worst = checks.iter().map(|c| c.level).max().unwrap_or(Level::Pass);
    println!(
        "{}",
        match worst {
            Level::Pass => "this PC is fit to run the runtime",
            Level::Warn => "this PC can run the runtime (see the warnings)",
            Level::Fail => "this PC is not fit to run the runtime as configured",
        }
    );
    Ok(if worst == Level::Fail {
        ExitCode::from(shared::exit::EXIT_FAILURE)
    } else {
        ExitCode::SUCCESS
    })
}

/// The checks as text, one line each with the fix indented below.
pub fn report(checks: &[Check]) -> String {
    let mut s = String::new();
    for c in checks {
        s.push_str(&format!("{}  {:<24} {}\n", c.level, c.name, c.finding));
        if let Some(fix) = &c.fix {
            s.push_str(&format!("      {:<24} fix: {fix}\n", ""));
        }
    }
    s
}

impl DoctorArgs {
    /// Refuses a root that does not exist (exit code 2; clap refuses a witness length out of
    /// range).
    pub fn check(&self) -> Result<(), crate::error::CliError> {
        crate::args::existing("--root", &self.root)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn soft_limits_are_read_from_proc_limits() {
        let limits = "Limit                     Soft Limit           Hard Limit           Units\nMax locked memory         8388608              8388608              bytes\nMax realtime priority     0                    0\n";
        assert_eq!(limit(limits, "Max locked memory"), Some(8_388_608));
        assert_eq!(limit(limits, "Max realtime priority"), Some(0));
        assert_eq!(limit(limits, "Max nice priority"), None);
    }
}
