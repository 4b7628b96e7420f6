//! Two machines on one, for the bridge's tests and bench: two network namespaces (`lab` and
//! `far`) joined by a veth pair, optionally a second path between them through a user-space
//! wire that delays and drops IP packets (this kernel has no netem qdisc), and processes
//! started inside a namespace with their own `CLOCK_MONOTONIC` offset (a time namespace), so
//! the far side's clock really differs from the lab's.
//!
//! Addresses exist only inside the two namespaces this module creates, in the benchmarking
//! range 198.18.0.0/15: the veth pair is 198.18.0.1 (lab) – 198.18.0.2 (far), the wire
//! 198.18.1.1 (lab) – 198.18.1.2 (far). A partition is the veth link taken down
//! ([`NetLab::set_link`]). Dropping a [`NetLab`] stops the wire and deletes both namespaces
//! (their interfaces go with them), whatever happened; namespaces left by a process that was
//! killed are deleted by the next [`NetLab::new`]. Needs root and iproute2's `ip`.
//!
//! TCP in both namespaces uses a loss-based congestion control ([`NETLAB_TCP_CONGESTION`]:
//! CUBIC, as a lab PC of a split setup should, or Reno where the host does not allow CUBIC in a
//! namespace), never the host's algorithm a new namespace would inherit: BBR's periodic RTT
//! probe (4 segments in flight for 200 ms whenever 10 s pass without a new minimum round trip)
//! holds a 1 kHz stream over a 20 ms round trip back into one burst per round trip, longer apart
//! than the link timeout (docs/remote-teleoperation.md). `BILATERAL_NETLAB_TCP=bbr` (or another
//! algorithm the host allows in a namespace, `net.ipv4.tcp_allowed_congestion_control`) sets
//! that one instead, to reproduce it.

use nix::poll::{ppoll, PollFd, PollFlags};
use nix::sched::{setns, CloneFlags};
use nix::sys::time::TimeSpec;
use rand::{Rng, SeedableRng};
use std::collections::VecDeque;
use std::ffi::CString;
use std::fs::File;
use std::os::fd::{AsFd, AsRawFd, FromRawFd, OwnedFd};
use std::process::Command;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The lab's address on the veth pair.
pub const LAB_ADDR: &str = "198.18.0.1";
/// The far side's address on the veth pair.
pub const FAR_ADDR: &str = "198.18.0.2";
/// The lab's address on the delaying wire.
pub const LAB_WIRE_ADDR: &str = "198.18.1.1";
/// The far side's address on the delaying wire.
pub const FAR_WIRE_ADDR: &str = "198.18.1.2";

/// The TCP congestion controls both namespaces may use, in order of preference (the first one
/// the host allows in a namespace), unless `BILATERAL_NETLAB_TCP` names another: loss-based
/// ones, with no RTT probe.
pub const NETLAB_TCP_CONGESTION: [&str; 2] = ["cubic", "reno"];

/// What the host allows a network namespace to choose (global, read from this one).
const TCP_ALLOWED_PATH: &str = "/proc/sys/net/ipv4/tcp_allowed_congestion_control";

/// The first of [`NETLAB_TCP_CONGESTION`] in `allowed` (the host's allowed list, space-separated).
fn preferred_congestion(allowed: &str) -> Option<&'static str> {
    NETLAB_TCP_CONGESTION
        .into_iter()
        .find(|c| allowed.split_whitespace().any(|a| a == *c))
}

/// The environment variable that sets the namespaces' TCP congestion control instead.
pub const NETLAB_TCP_ENV: &str = "BILATERAL_NETLAB_TCP";

/// Why the network lab could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum NetLabError {
    /// Not root.
    #[error("network namespaces need root (the tests and `bench remote` run as root)")]
    NotRoot,
    /// An `ip` command failed.
    #[error("`ip {args}` failed: {reason}")]
    Ip {
        /// Its arguments.
        args: String,
        /// Its error output, or why it could not run.
        reason: String,
    },
    /// The namespaces' TCP congestion control could not be set.
    #[error(
        "cannot set TCP congestion control `{algorithm}` in namespace {netns} (the host allows namespaces: {available}): {reason}"
    )]
    Congestion {
        /// The namespace.
        netns: String,
        /// The algorithm asked for.
        algorithm: String,
        /// `net.ipv4.tcp_allowed_congestion_control`: what a namespace may choose.
        available: String,
        /// What failed.
        reason: String,
    },
    /// Any other system call.
    #[error("{what}: {source}")]
    Io {
        /// What was attempted.
        what: String,
        /// The reason.
        source: std::io::Error,
    },
}

fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> NetLabError {
    let what = what.into();
    move |source| NetLabError::Io { what, source }
}

/// Runs `ip ARGS`.
fn ip(args: &[&str]) -> Result<(), NetLabError> {
    ip_output(args).map(|_| ())
}

/// Runs `ip ARGS` and returns what it printed; a failure names the arguments and `ip`'s reason.
fn ip_output(args: &[&str]) -> Result<String, NetLabError> {
    let out = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| NetLabError::Ip {
            args: args.join(" "),
            reason: format!("cannot run ip (iproute2): {e}"),
        })?;
    if out.status.success() {
        Ok(String::from_utf8_lossy(&out.stdout).into_owned())
    } else {
        Err(NetLabError::Ip {
            args: args.join(" "),
            reason: String::from_utf8_lossy(&out.stderr).trim().to_owned(),
        })
    }
}

/// The kernel's network counters of namespace `netns` (`nstat -asz`: absolute values, every
/// counter, no history file touched), by name (`TcpRetransSegs`, `TcpExtTCPLossProbes`, ...).
/// For telling a loss of the transport (a retransmission, a drop in the kernel) from a pause
/// of the processes. Needs iproute2's `ip` and `nstat`.
pub fn kernel_counters(
    netns: &str,
) -> Result<std::collections::BTreeMap<String, u64>, NetLabError> {
    ip_output(&["netns", "exec", netns, "nstat", "-asz"]).map(|text| parse_counters(&text))
}

/// Each TCP connection's state in namespace `netns` (`ss -tinH`: one line per socket with its
/// addresses, then `cwnd:`, `unacked:`, `segs_out:` and the rest), as `ss` prints it.
pub fn tcp_sockets(netns: &str) -> Result<String, NetLabError> {
    ip_output(&["netns", "exec", netns, "ss", "-tinH"])
}

const TCP_CONGESTION_SYSCTL: &str = "net/ipv4/tcp_congestion_control";

/// Reads `/proc/sys/<key>` inside namespace `netns`.
fn netns_sysctl(netns: &str, key: &str) -> Result<String, NetLabError> {
    ip_output(&["netns", "exec", netns, "cat", &format!("/proc/sys/{key}")])
        .map(|v| v.trim().to_owned())
}

/// Sets namespace `netns`'s TCP congestion control to `algorithm` and reads it back.
fn set_tcp_congestion(netns: &str, algorithm: &str) -> Result<(), NetLabError> {
    let fail = |reason: String| NetLabError::Congestion {
        netns: netns.to_owned(),
        algorithm: algorithm.to_owned(),
        available: netns_sysctl(netns, "net/ipv4/tcp_allowed_congestion_control")
            .unwrap_or_else(|e| e.to_string()),
        reason,
    };
    if algorithm.is_empty()
        || !algorithm
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_')
    {
        return Err(fail("not an algorithm's name".into()));
    }
    let path = format!("/proc/sys/{TCP_CONGESTION_SYSCTL}");
    ip(&[
        "netns",
        "exec",
        netns,
        "sh",
        "-c",
        &format!("echo {algorithm} > {path}"),
    ])
    .map_err(|e| fail(e.to_string()))?;
    match netns_sysctl(netns, TCP_CONGESTION_SYSCTL) {
        Ok(now) if now == algorithm => Ok(()),
        Ok(now) => Err(fail(format!("it reads back as `{now}`"))),
        Err(e) => Err(fail(e.to_string())),
    }
}

/// `nstat`'s lines (`#kernel`, then `Name value rate`) as name → value.
fn parse_counters(text: &str) -> std::collections::BTreeMap<String, u64> {
    text.lines()
        .filter(|l| !l.starts_with('#'))
        .filter_map(|l| {
            let mut words = l.split_whitespace();
            let name = words.next()?;
            let value = words.next()?.parse().ok()?;
            Some((name.to_owned(), value))
        })
        .collect()
}

/// Which namespace: the lab PC's (device, control, logger and its bridge) or the far side's
/// (the policy host's inference and bridge, or the master's arm), as a rig's topology says.
pub use rig::topology::Side;

/// Delay and loss of the wire, per direction (data of a rig's topology, so that `up` can name
/// one without linking this crate).
pub use rig::topology::WireSpec;

/// What the wire did so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct WireCounts {
    /// Packets delivered (both directions).
    pub delivered: u64,
    /// Packets dropped by the loss draw or a full queue.
    pub dropped: u64,
}

struct Wire {
    stop: Arc<AtomicBool>,
    delivered: Arc<AtomicU64>,
    dropped: Arc<AtomicU64>,
    threads: Vec<JoinHandle<()>>,
}

/// Two network namespaces joined by a veth pair, deleted on drop.
pub struct NetLab {
    /// Name of the lab's namespace.
    pub lab: String,
    /// Name of the far side's namespace.
    pub far: String,
    wire: Option<Wire>,
}

impl std::fmt::Debug for NetLab {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NetLab")
            .field("lab", &self.lab)
            .field("far", &self.far)
            .field("wire", &self.wire.is_some())
            .finish()
    }
}

static NEXT: AtomicUsize = AtomicUsize::new(0);

/// Namespace names start with this, then the creating process's id.
const NAME_PREFIX: &str = "blnet";

/// Deletes namespaces this module made in processes that are gone.
fn sweep_stale() {
    let Ok(entries) = std::fs::read_dir("/run/netns") else {
        return;
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let pid = name
            .strip_prefix(NAME_PREFIX)
            .and_then(|r| r.split('-').next())
            .and_then(|p| p.parse::<u32>().ok());
        if let Some(pid) = pid {
            if !std::path::Path::new(&format!("/proc/{pid}")).exists() {
                let _ = ip(&["netns", "del", &name]);
            }
        }
    }
}

impl NetLab {
    /// Creates the namespaces `blnetPID-N-lab` and `...-far` with the veth pair up and
    /// addressed, and loopback up in both.
    pub fn new() -> Result<Self, NetLabError> {
        if !nix::unistd::geteuid().is_root() {
            return Err(NetLabError::NotRoot);
        }
        sweep_stale();
        let n = NEXT.fetch_add(1, Ordering::SeqCst);
        let base = format!("{NAME_PREFIX}{}-{n}", std::process::id());
        let lab = Self {
            lab: format!("{base}-lab"),
            far: format!("{base}-far"),
            wire: None,
        };
        // From here on, dropping `lab` deletes whatever was made.
        ip(&["netns", "add", &lab.lab])?;
        ip(&["netns", "add", &lab.far])?;
        ip(&[
            "-n", &lab.lab, "link", "add", "vlab", "type", "veth", "peer", "name", "vfar", "netns",
            &lab.far,
        ])?;
        for (ns, dev, addr) in [(&lab.lab, "vlab", LAB_ADDR), (&lab.far, "vfar", FAR_ADDR)] {
            ip(&["-n", ns, "addr", "add", &format!("{addr}/30"), "dev", dev])?;
            ip(&["-n", ns, "link", "set", dev, "up"])?;
            ip(&["-n", ns, "link", "set", "lo", "up"])?;
        }
        let algorithm = match std::env::var(NETLAB_TCP_ENV).ok().filter(|a| !a.is_empty()) {
            Some(asked) => asked,
            None => {
                let allowed = std::fs::read_to_string(TCP_ALLOWED_PATH).unwrap_or_default();
                // None allowed: asking for the first gives the error that names the list.
                preferred_congestion(&allowed)
                    .unwrap_or(NETLAB_TCP_CONGESTION[0])
                    .to_owned()
            }
        };
        for ns in [&lab.lab, &lab.far] {
            set_tcp_congestion(ns, &algorithm)?;
        }
        Ok(lab)
    }

    /// The TCP congestion control of `side`'s namespace, as its kernel reports it.
    pub fn tcp_congestion(&self, side: Side) -> Result<String, NetLabError> {
        netns_sysctl(self.netns(side), TCP_CONGESTION_SYSCTL)
    }

    /// The namespace of `side`.
    pub fn netns(&self, side: Side) -> &str {
        match side {
            Side::Lab => &self.lab,
            Side::Far => &self.far,
        }
    }

    /// Takes the veth link up or down (a partition of the direct path).
    pub fn set_link(&self, up: bool) -> Result<(), NetLabError> {
        ip(&[
            "-n",
            &self.lab,
            "link",
            "set",
            "vlab",
            if up { "up" } else { "down" },
        ])
    }

    /// Starts the delaying wire: a TUN device in each namespace (`wlab` 198.18.1.1, `wfar`
    /// 198.18.1.2, point to point), and two threads of this process moving IP packets
    /// between them with `spec`'s delay and loss.
    pub fn start_wire(&mut self, spec: WireSpec) -> Result<(), NetLabError> {
        if self.wire.is_some() {
            return Ok(());
        }
        let lab_tun = tun_in(&self.lab, "wlab")?;
        let far_tun = tun_in(&self.far, "wfar")?;
        for (ns, dev, addr, peer) in [
            (&self.lab, "wlab", LAB_WIRE_ADDR, FAR_WIRE_ADDR),
            (&self.far, "wfar", FAR_WIRE_ADDR, LAB_WIRE_ADDR),
        ] {
            ip(&["-n", ns, "addr", "add", addr, "peer", peer, "dev", dev])?;
            ip(&["-n", ns, "link", "set", dev, "up"])?;
            // A fresh connection may have only its initial window in flight until the first
            // acknowledgements return: 10 segments, where a 1 kHz stream over the wire's round
            // trip needs one per millisecond of it.
            let window = WIRE_INITIAL_WINDOW.to_string();
            ip(&[
                "-n", ns, "route", "replace", peer, "dev", dev, "src", addr, "initcwnd", &window,
                "initrwnd", &window,
            ])?;
        }
        let lab_tun = Arc::new(lab_tun);
        let far_tun = Arc::new(far_tun);
        let stop = Arc::new(AtomicBool::new(false));
        let delivered = Arc::new(AtomicU64::new(0));
        let dropped = Arc::new(AtomicU64::new(0));
        let mut threads = Vec::new();
        for (k, (from, to)) in [
            (Arc::clone(&lab_tun), Arc::clone(&far_tun)),
            (Arc::clone(&far_tun), Arc::clone(&lab_tun)),
        ]
        .into_iter()
        .enumerate()
        {
            let (stop, delivered, dropped) = (
                Arc::clone(&stop),
                Arc::clone(&delivered),
                Arc::clone(&dropped),
            );
            let mut spec = spec;
            spec.seed = spec.seed.wrapping_mul(2).wrapping_add(k as u64);
            threads.push(
                std::thread::Builder::new()
                    .name(format!("netlab-wire-{k}"))
                    .spawn(move || carry(&from, &to, spec, &stop, &delivered, &dropped))
                    .map_err(io("start a wire thread"))?,
            );
        }
        self.wire = Some(Wire {
            stop,
            delivered,
            dropped,
            threads,
        });
        Ok(())
    }

    /// What the wire did so far (zeros without one).
    pub fn wire_counts(&self) -> WireCounts {
        self.wire
            .as_ref()
            .map_or_else(WireCounts::default, |w| WireCounts {
                delivered: w.delivered.load(Ordering::Relaxed),
                dropped: w.dropped.load(Ordering::Relaxed),
            })
    }

    /// Makes `cmd` start inside `side`'s namespace with its `CLOCK_MONOTONIC` moved by
    /// `clock_offset_ns` (either sign; 0 keeps this machine's clock), see [`place`].
    pub fn place(
        &self,
        cmd: &mut Command,
        side: Side,
        clock_offset_ns: i64,
    ) -> Result<(), NetLabError> {
        place(cmd, Some(self.netns(side)), clock_offset_ns)
    }
}

impl Drop for NetLab {
    fn drop(&mut self) {
        if let Some(w) = self.wire.take() {
            w.stop.store(true, Ordering::Relaxed);
            for t in w.threads {
                let _ = t.join();
            }
        }
        for ns in [&self.lab, &self.far] {
            let _ = ip(&["netns", "del", ns]);
        }
    }
}

/// The `/proc/self/timens_offsets` line moving `CLOCK_MONOTONIC` by `offset_ns`.
pub fn timens_offsets_line(offset_ns: i64) -> String {
    let secs = offset_ns.div_euclid(1_000_000_000);
    let nanos = offset_ns.rem_euclid(1_000_000_000);
    format!("monotonic {secs} {nanos}\n")
}

/// Makes `cmd` start inside network namespace `netns` (a name under `/run/netns`; `None`:
/// this one) and, if `clock_offset_ns` is not 0, in a new time namespace whose
/// `CLOCK_MONOTONIC` is this machine's plus the offset (time_namespaces(7)). Everything that
/// can fail without the child is done here; the child only makes system calls between fork
/// and exec.
pub fn place(
    cmd: &mut Command,
    netns: Option<&str>,
    clock_offset_ns: i64,
) -> Result<(), NetLabError> {
    let ns = match netns {
        Some(n) => Some(
            File::open(format!("/run/netns/{n}"))
                .map_err(io(format!("open network namespace {n}")))?,
        ),
        None => None,
    };
    let line = CString::new(timens_offsets_line(clock_offset_ns)).expect("no NUL");
    let offsets = CString::new("/proc/self/timens_offsets").expect("no NUL");
    let for_children = CString::new("/proc/self/ns/time_for_children").expect("no NUL");
    enter_in_child(cmd, ns, clock_offset_ns != 0, line, offsets, for_children);
    Ok(())
}

#[allow(unsafe_code)]
fn enter_in_child(
    cmd: &mut Command,
    netns: Option<File>,
    new_clock: bool,
    line: CString,
    offsets: CString,
    for_children: CString,
) {
    use std::os::unix::process::CommandExt;
    // SAFETY: the closure runs in the forked child before exec. It allocates nothing and
    // only makes system calls (setns, unshare, open, write, close) on values prepared before
    // the fork, which is what is allowed between fork and exec.
    unsafe {
        cmd.pre_exec(move || {
            if let Some(ns) = &netns {
                if libc::setns(ns.as_raw_fd(), libc::CLONE_NEWNET) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
            }
            if new_clock {
                // A new time namespace for this process's children, its offset written while
                // no process is in it yet, then this process moved into it before exec.
                if libc::unshare(libc::CLONE_NEWTIME) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                let fd = libc::open(offsets.as_ptr(), libc::O_WRONLY | libc::O_CLOEXEC);
                if fd < 0 {
                    return Err(std::io::Error::last_os_error());
                }
                let bytes = line.as_bytes();
                let written = libc::write(fd, bytes.as_ptr().cast(), bytes.len());
                libc::close(fd);
                if written != bytes.len() as isize {
                    return Err(std::io::Error::last_os_error());
                }
                let fd = libc::open(for_children.as_ptr(), libc::O_RDONLY | libc::O_CLOEXEC);
                if fd < 0 {
                    return Err(std::io::Error::last_os_error());
                }
                let r = libc::setns(fd, libc::CLONE_NEWTIME);
                libc::close(fd);
                if r != 0 {
                    return Err(std::io::Error::last_os_error());
                }
            }
            Ok(())
        });
    }
}

/// `struct ifreq` as TUNSETIFF reads it: the name, the flags, the rest of the union.
#[repr(C)]
struct IfReq {
    name: [u8; libc::IFNAMSIZ],
    flags: libc::c_short,
    _pad: [u8; 22],
}

const TUNSETIFF: libc::c_ulong = 0x4004_54ca;

/// Opens a TUN device `name` (IP packets, no extra header, non-blocking) inside `netns`: a
/// short-lived thread enters the namespace (only that thread), creates it and returns its
/// file descriptor, which works from any thread.
fn tun_in(netns: &str, name: &'static str) -> Result<OwnedFd, NetLabError> {
    let ns = File::open(format!("/run/netns/{netns}"))
        .map_err(io(format!("open network namespace {netns}")))?;
    let t = std::thread::spawn(move || -> std::io::Result<OwnedFd> {
        setns(ns.as_fd(), CloneFlags::CLONE_NEWNET).map_err(std::io::Error::from)?;
        open_tun(name)
    });
    t.join()
        .map_err(|_| NetLabError::Io {
            what: format!("create TUN {name}"),
            source: std::io::Error::other("thread panicked"),
        })?
        .map_err(io(format!("create TUN {name} in {netns}")))
}

#[allow(unsafe_code)]
fn open_tun(name: &str) -> std::io::Result<OwnedFd> {
    let path = CString::new("/dev/net/tun").expect("no NUL");
    let mut req = IfReq {
        name: [0; libc::IFNAMSIZ],
        flags: (libc::IFF_TUN | libc::IFF_NO_PI) as libc::c_short,
        _pad: [0; 22],
    };
    req.name[..name.len()].copy_from_slice(name.as_bytes());
    // SAFETY: open returns a new descriptor we own; TUNSETIFF reads and writes a `struct
    // ifreq`, which `IfReq` lays out (name, flags, padding to its full 40 bytes).
    unsafe {
        let fd = libc::open(
            path.as_ptr(),
            libc::O_RDWR | libc::O_NONBLOCK | libc::O_CLOEXEC,
        );
        if fd < 0 {
            return Err(std::io::Error::last_os_error());
        }
        let fd = OwnedFd::from_raw_fd(fd);
        if libc::ioctl(fd.as_raw_fd(), TUNSETIFF as _, &mut req) < 0 {
            return Err(std::io::Error::last_os_error());
        }
        Ok(fd)
    }
}

/// The initial congestion and receive windows of connections over the wire (segments): room
/// for a 1 kHz stream over a round trip of up to 64 ms from its first frame on.
pub const WIRE_INITIAL_WINDOW: u32 = 64;

/// Packets one direction of the wire holds; more are dropped.
const WIRE_QUEUE: usize = 8192;

/// One direction of the wire: packets read from `from` are delivered to `to` after their
/// drawn delay, or dropped with probability `spec.loss`.
fn carry(
    from: &OwnedFd,
    to: &OwnedFd,
    spec: WireSpec,
    stop: &AtomicBool,
    delivered: &AtomicU64,
    dropped: &AtomicU64,
) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(spec.seed);
    let mut queue: VecDeque<(Instant, Vec<u8>)> = VecDeque::new();
    let mut buf = vec![0u8; 65536];
    let mut last_due = Instant::now();
    let jitter_ns = spec.jitter.as_nanos() as i64;
    while !stop.load(Ordering::Relaxed) {
        let now = Instant::now();
        let wait = queue
            .front()
            .map_or(Duration::from_millis(20), |(due, _)| {
                due.saturating_duration_since(now)
            })
            .min(Duration::from_millis(20));
        let mut fds = [PollFd::new(from.as_fd(), PollFlags::POLLIN)];
        let _ = ppoll(&mut fds, Some(TimeSpec::from_duration(wait)), None);
        loop {
            match nix::unistd::read(from, &mut buf) {
                Ok(n) if n > 0 => {
                    if rng.gen::<f64>() < spec.loss || queue.len() >= WIRE_QUEUE {
                        dropped.fetch_add(1, Ordering::Relaxed);
                        continue;
                    }
                    let shift = if jitter_ns > 0 {
                        rng.gen_range(-jitter_ns..=jitter_ns)
                    } else {
                        0
                    };
                    let delay = (spec.delay.as_nanos() as i64 + shift).max(0) as u64;
                    let due = (Instant::now() + Duration::from_nanos(delay)).max(last_due);
                    last_due = due;
                    queue.push_back((due, buf[..n].to_vec()));
                }
                _ => break,
            }
        }
        let now = Instant::now();
        while queue.front().is_some_and(|(due, _)| *due <= now) {
            let (_, packet) = queue.pop_front().expect("front exists");
            if nix::unistd::write(to, &packet).is_ok() {
                delivered.fetch_add(1, Ordering::Relaxed);
            } else {
                dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_loss_based_algorithm_the_host_allows_is_chosen() {
        assert_eq!(preferred_congestion("reno bbr\n"), Some("reno"));
        assert_eq!(preferred_congestion("bbr cubic reno"), Some("cubic"));
        assert_eq!(preferred_congestion("bbr"), None);
        assert_eq!(preferred_congestion("cubicx"), None, "whole names only");
    }

    #[test]
    fn nstat_lines_are_read_as_counters() {
        let c = parse_counters("#kernel\nIpInReceives 3120 0.0\nTcpRetransSegs 7 0.0\nbad\n");
        assert_eq!(c.get("IpInReceives"), Some(&3120));
        assert_eq!(c.get("TcpRetransSegs"), Some(&7));
        assert_eq!(c.len(), 2);
    }

    #[test]
    fn offsets_lines_keep_nanoseconds_positive() {
        assert_eq!(timens_offsets_line(50_000_000), "monotonic 0 50000000\n");
        assert_eq!(timens_offsets_line(-50_000_000), "monotonic -1 950000000\n");
        assert_eq!(timens_offsets_line(-2_000_000_000), "monotonic -2 0\n");
        assert_eq!(timens_offsets_line(0), "monotonic 0 0\n");
    }
}
