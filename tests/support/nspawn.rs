//! The deployment under a real systemd, for `tests/systemd_boot.rs`: a Debian root file system
//! built once with debootstrap and cached in the build directory (`target/systemd-rootfs/`,
//! rebuilt when missing or when its recipe changes), a fresh overlay of it for every
//! [`Container`] with the project installed by `deploy/install.sh` (`DESTDIR` = the overlay,
//! the script a lab runs), booted by `systemd-nspawn` with systemd as PID 1, and commands run
//! inside with `nsenter`.
//!
//! A [`Container`] powers itself off and removes everything it made (processes, the overlay
//! mount, its files, its cgroups) when it is dropped, whatever the test's outcome; every wait
//! is bounded in time. If the test process itself is killed, `systemd-nspawn` gets SIGTERM
//! (parent-death signal) and shuts the container down, and the next run removes what was left.
//!
//! Needs root and `debootstrap`, `systemd-nspawn` (Debian's `systemd-container`), `nsenter`
//! and `setpriv` (util-linux); `deploy/setup.sh` installs the Debian packages. Without them
//! [`Container::boot`] panics saying what is missing: such a machine fails, it does not pass.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};

/// The Debian release of the root file system (the one these machines run).
pub const SUITE: &str = "bookworm";
/// What debootstrap is asked for: systemd as init and D-Bus, nothing else (`minbase`).
const DEBOOTSTRAP_ARGS: [&str; 2] = ["--variant=minbase", "--include=systemd,systemd-sysv,dbus"];
/// The longest a root file system build may take (about 1-3 minutes here).
const BUILD_TIMEOUT: Duration = Duration::from_secs(30 * 60);
/// The longest a boot may take until `systemctl is-system-running` says `running`.
const BOOT_TIMEOUT: Duration = Duration::from_secs(120);
/// The longest one command inside the container may take unless told otherwise.
pub const COMMAND_TIMEOUT: Duration = Duration::from_secs(60);
/// What systemd-nspawn gives the container beyond its default capabilities: CAP_IPC_LOCK,
/// without which nspawn's seccomp filter answers every mlock/mlockall with EPERM (as a lab
/// PC's systemd, PID 1 then can hand it to the units that ask for it).
const EXTRA_CAPABILITIES: &str = "CAP_IPC_LOCK";

static NEXT: AtomicU32 = AtomicU32::new(0);

/// What a command printed and how it ended.
#[derive(Debug, Clone)]
pub struct Output {
    /// The exit code; `None` if it was killed by a signal or by its timeout.
    pub code: Option<i32>,
    /// Standard output.
    pub stdout: String,
    /// Standard error.
    pub stderr: String,
}

impl Output {
    /// Whether it exited 0.
    pub fn success(&self) -> bool {
        self.code == Some(0)
    }
}

impl std::fmt::Display for Output {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "exit {:?}\n--- stdout ---\n{}--- stderr ---\n{}",
            self.code, self.stdout, self.stderr
        )
    }
}

/// Runs `cmd` to its end or until `timeout` (then kills it), feeding it `stdin`, and collects
/// its output. Output still held open by an orphaned grandchild is read for at most 5 s more.
pub fn run_bounded(
    cmd: &mut Command,
    stdin: Option<&[u8]>,
    timeout: Duration,
) -> Result<Output, String> {
    cmd.stdin(if stdin.is_some() {
        Stdio::piped()
    } else {
        Stdio::null()
    })
    .stdout(Stdio::piped())
    .stderr(Stdio::piped());
    let what = format!("{cmd:?}");
    let mut child = cmd.spawn().map_err(|e| format!("{what}: {e}"))?;
    if let (Some(input), Some(mut pipe)) = (stdin, child.stdin.take()) {
        let input = input.to_vec();
        std::thread::spawn(move || {
            let _ = pipe.write_all(&input);
        });
    }
    let readers = [
        collect(
            child
                .stdout
                .take()
                .map(|p| Box::new(p) as Box<dyn Read + Send>),
        ),
        collect(
            child
                .stderr
                .take()
                .map(|p| Box::new(p) as Box<dyn Read + Send>),
        ),
    ];
    let deadline = Instant::now() + timeout;
    let status = loop {
        match child.try_wait() {
            Ok(Some(status)) => break Some(status),
            Ok(None) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(10)),
            _ => {
                let _ = child.kill();
                let _ = child.wait();
                break None;
            }
        }
    };
    let text = |(buffer, done): &(Arc<Mutex<Vec<u8>>>, std::sync::mpsc::Receiver<()>)| {
        let _ = done.recv_timeout(Duration::from_secs(5));
        String::from_utf8_lossy(&buffer.lock().unwrap()).into_owned()
    };
    let out = Output {
        code: status.and_then(|s| s.code()),
        stdout: text(&readers[0]),
        stderr: text(&readers[1]),
    };
    if status.is_none() {
        return Err(format!(
            "{what} did not finish within {:.0} s\n{out}",
            timeout.as_secs_f64()
        ));
    }
    Ok(out)
}

type Collected = (Arc<Mutex<Vec<u8>>>, std::sync::mpsc::Receiver<()>);

/// Reads `pipe` to its end on a thread into a shared buffer; the receiver fires at the end.
fn collect(pipe: Option<Box<dyn Read + Send>>) -> Collected {
    let buffer = Arc::new(Mutex::new(Vec::new()));
    let (tx, rx) = std::sync::mpsc::channel();
    if let Some(mut pipe) = pipe {
        let buffer = Arc::clone(&buffer);
        std::thread::spawn(move || {
            let mut chunk = [0u8; 8192];
            while let Ok(n) = pipe.read(&mut chunk) {
                if n == 0 {
                    break;
                }
                buffer.lock().unwrap().extend_from_slice(&chunk[..n]);
            }
            let _ = tx.send(());
        });
    } else {
        let _ = tx.send(());
    }
    (buffer, rx)
}

/// The repository's root.
pub fn repo() -> PathBuf {
    // Canonical: mount points are compared as /proc/self/mountinfo writes them.
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
        .canonicalize()
        .expect("the repository")
}

/// Where the root file system and the containers' scratch directories live.
fn cache_dir() -> PathBuf {
    repo().join("target/systemd-rootfs")
}

/// The path of `tool` on `$PATH` or in the sbin directories, if installed.
fn which(tool: &str) -> Option<PathBuf> {
    let path = std::env::var("PATH").unwrap_or_default();
    let found = path
        .split(':')
        .chain(["/usr/sbin", "/sbin", "/usr/bin", "/bin"])
        .map(|d| Path::new(d).join(tool))
        .find(|p| p.is_file());
    found
}

/// Whether this process runs as root (effective uid 0).
fn is_root() -> bool {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("Uid:"))
                .and_then(|l| l.split_whitespace().nth(2).map(|uid| uid == "0"))
        })
        .unwrap_or(false)
}

/// What this machine lacks to boot the deployment, as advice, or `Ok`.
pub fn preconditions() -> Result<(), String> {
    if !is_root() {
        return Err(
            "the systemd boot tests need root: they build a root file system with \
                    debootstrap, mount an overlay and boot it with systemd-nspawn; run the test \
                    command as root (CI does)"
                .into(),
        );
    }
    let missing: Vec<&str> = [
        "debootstrap",
        "systemd-nspawn",
        "nsenter",
        "setpriv",
        "mount",
    ]
    .into_iter()
    .filter(|t| which(t).is_none())
    .collect();
    if !missing.is_empty() {
        return Err(format!(
            "the systemd boot tests need {}, not installed here: run `bash deploy/setup.sh` as \
             root (it installs Debian's debootstrap and systemd-container)",
            missing.join(", ")
        ));
    }
    Ok(())
}

/// The cached root file system, built on first use (once per test process).
pub fn rootfs() -> Result<PathBuf, String> {
    static ROOT: OnceLock<Result<PathBuf, String>> = OnceLock::new();
    ROOT.get_or_init(build_or_reuse).clone()
}

/// The recipe a cached root file system must have been built with.
fn recipe() -> String {
    format!("debootstrap {} {SUITE}\n", DEBOOTSTRAP_ARGS.join(" "))
}

fn build_or_reuse() -> Result<PathBuf, String> {
    preconditions()?;
    let dir = cache_dir();
    std::fs::create_dir_all(dir.join("runs")).map_err(|e| format!("{}: {e}", dir.display()))?;
    reap_stale(&dir);
    let root = dir.join(format!("debian-{SUITE}"));
    let stamp = dir.join(format!("debian-{SUITE}.recipe"));
    let recipe = recipe();
    if root.join("usr/lib/systemd/systemd").is_file()
        && std::fs::read_to_string(&stamp).ok().as_deref() == Some(recipe.as_str())
    {
        return Ok(root);
    }
    let _ = std::fs::remove_file(&stamp);
    if root.exists() {
        std::fs::remove_dir_all(&root).map_err(|e| format!("{}: {e}", root.display()))?;
    }
    let building = dir.join(format!("debian-{SUITE}.building-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&building);
    eprintln!(
        "systemd boot tests: building the Debian {SUITE} root file system once into {} \
         (debootstrap, a few minutes)",
        root.display()
    );
    let start = Instant::now();
    let mut cmd = Command::new("debootstrap");
    cmd.args(DEBOOTSTRAP_ARGS).arg(SUITE).arg(&building);
    // A lab with its own Debian mirror names it here; otherwise debootstrap's default.
    if let Ok(mirror) = std::env::var("BILATERAL_DEBIAN_MIRROR") {
        cmd.arg(mirror);
    }
    let out = run_bounded(&mut cmd, None, BUILD_TIMEOUT);
    let built =
        matches!(&out, Ok(o) if o.success()) && building.join("usr/lib/systemd/systemd").is_file();
    if !built {
        let _ = std::fs::remove_dir_all(&building);
        let detail = match out {
            Ok(o) => tail(&format!("{}{}", o.stdout, o.stderr), 40),
            Err(e) => e,
        };
        return Err(format!(
            "debootstrap of Debian {SUITE} failed (a Debian mirror must be reachable; \
             BILATERAL_DEBIAN_MIRROR names another):\n{detail}"
        ));
    }
    std::fs::rename(&building, &root).map_err(|e| format!("{}: {e}", root.display()))?;
    std::fs::write(&stamp, recipe).map_err(|e| format!("{}: {e}", stamp.display()))?;
    eprintln!(
        "systemd boot tests: root file system built in {:.0} s",
        start.elapsed().as_secs_f64()
    );
    Ok(root)
}

/// The last `n` lines of `text`.
pub fn tail(text: &str, n: usize) -> String {
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

/// Whether process `pid` exists.
fn alive(pid: u32) -> bool {
    Path::new(&format!("/proc/{pid}")).exists()
}

/// Removes what runs of killed test processes left: half-built root file systems, container
/// scratch directories (unmounting their overlay), their cgroups, and a systemd-nspawn still
/// running on one of them.
fn reap_stale(dir: &Path) {
    // Every name starts with (or, for a build, ends in) the PID of the process that made it.
    let dead = |pid: Option<&str>| {
        pid.and_then(|p| p.parse::<u32>().ok())
            .is_some_and(|p| !alive(p))
    };
    for entry in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        if dead(name.rsplit_once(".building-").map(|(_, pid)| pid)) {
            let _ = std::fs::remove_dir_all(entry.path());
        }
    }
    for entry in std::fs::read_dir(dir.join("runs"))
        .into_iter()
        .flatten()
        .flatten()
    {
        let name = entry.file_name().to_string_lossy().into_owned();
        if dead(name.split('-').next()) {
            let root = entry.path().join("root");
            for pid in processes_on(&root) {
                let _ = Command::new("kill")
                    .args(["-KILL", &pid.to_string()])
                    .status();
            }
            let cleanup = Cleanup {
                run: entry.path(),
                mounted: is_mounted(&root),
                cgroups: cgroup_dirs(&name),
            };
            if let Err(e) = cleanup.run() {
                eprintln!("systemd boot tests: left over from an earlier run: {e}");
            }
        }
    }
}

/// Processes running `systemd-nspawn` on the directory `root`, or inside it (their `/`).
fn processes_on(root: &Path) -> Vec<u32> {
    let needle = root.display().to_string();
    std::fs::read_dir("/proc")
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| e.file_name().to_str()?.parse::<u32>().ok())
        .filter(|pid| {
            std::fs::read_link(format!("/proc/{pid}/root")).is_ok_and(|r| r == root)
                || std::fs::read(format!("/proc/{pid}/cmdline")).is_ok_and(|c| {
                    let c = String::from_utf8_lossy(&c);
                    c.contains("systemd-nspawn") && c.contains(&needle)
                })
        })
        .collect()
}

/// Whether something is mounted at `path`.
fn is_mounted(path: &Path) -> bool {
    let target = path.display().to_string();
    std::fs::read_to_string("/proc/self/mountinfo")
        .unwrap_or_default()
        .lines()
        .any(|l| l.split(' ').nth(4) == Some(target.as_str()))
}

/// The host's PID 1 is systemd (then systemd-nspawn gets its own scope from it).
fn host_runs_systemd() -> bool {
    Path::new("/run/systemd/system").is_dir()
}

/// The cgroup directories a container named `name` runs in, one per hierarchy that systemd
/// uses, when the host's PID 1 is not systemd (systemd-nspawn --keep-unit then nests the
/// container's cgroups under the caller's: these keep them apart from the host's root).
fn cgroup_dirs(name: &str) -> Vec<PathBuf> {
    if host_runs_systemd() {
        return Vec::new();
    }
    let base = Path::new("/sys/fs/cgroup");
    let group = format!("bilateral-nspawn-{name}");
    if base.join("cgroup.controllers").exists() {
        return vec![base.join(group)];
    }
    ["unified", "systemd"]
        .iter()
        .map(|h| base.join(h))
        .filter(|h| h.join("cgroup.procs").exists())
        .map(|h| h.join(&group))
        .collect()
}

/// What a container leaves to remove after its processes are gone.
struct Cleanup {
    run: PathBuf,
    mounted: bool,
    cgroups: Vec<PathBuf>,
}

impl Cleanup {
    /// Unmounts the overlay, removes the scratch directory and the cgroups; says what it could
    /// not do.
    fn run(&self) -> Result<(), String> {
        let mut problems = Vec::new();
        let root = self.run.join("root");
        if self.mounted || is_mounted(&root) {
            let deadline = Instant::now() + Duration::from_secs(10);
            while is_mounted(&root) && Instant::now() < deadline {
                let _ = run_bounded(
                    Command::new("umount").arg(&root),
                    None,
                    Duration::from_secs(10),
                );
                if is_mounted(&root) {
                    std::thread::sleep(Duration::from_millis(200));
                }
            }
            if is_mounted(&root) {
                let _ = run_bounded(
                    Command::new("umount").arg("-l").arg(&root),
                    None,
                    Duration::from_secs(10),
                );
            }
        }
        if is_mounted(&root) {
            problems.push(format!("{} is still mounted", root.display()));
        } else if let Err(e) = std::fs::remove_dir_all(&self.run) {
            if self.run.exists() {
                problems.push(format!("{}: {e}", self.run.display()));
            }
        }
        for group in &self.cgroups {
            if let Err(e) = remove_cgroup(group) {
                problems.push(e);
            }
        }
        if problems.is_empty() {
            Ok(())
        } else {
            Err(problems.join("; "))
        }
    }
}

/// Removes the cgroup `dir` and its children, deepest first, retrying while their last
/// processes finish dying (at most 10 s).
fn remove_cgroup(dir: &Path) -> Result<(), String> {
    fn children(dir: &Path, out: &mut Vec<PathBuf>) {
        for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
            if e.file_type().is_ok_and(|t| t.is_dir()) {
                children(&e.path(), out);
                out.push(e.path());
            }
        }
    }
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        if !dir.exists() {
            return Ok(());
        }
        let mut all = Vec::new();
        children(dir, &mut all);
        all.push(dir.to_path_buf());
        for d in &all {
            let _ = std::fs::remove_dir(d);
        }
        if !dir.exists() {
            return Ok(());
        }
        if Instant::now() >= deadline {
            return Err(format!("cgroup {} could not be removed", dir.display()));
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// One journal entry of the container.
#[derive(Debug, Clone)]
pub struct JournalEntry {
    /// CLOCK_MONOTONIC when journald received it (us); the host's clock too.
    pub monotonic_us: u64,
    /// The process that logged it (PID 1 is systemd itself).
    pub pid: Option<u32>,
    /// The unit a message of systemd is about (its `UNIT` field).
    pub unit: Option<String>,
    /// The unit whose process logged it (`_SYSTEMD_UNIT`).
    pub sender_unit: Option<String>,
    /// The message.
    pub message: String,
}

/// The host's CLOCK_MONOTONIC in microseconds (the container shares it, and so does its journal).
pub fn monotonic_us() -> u64 {
    let t = nix::time::clock_gettime(nix::time::ClockId::CLOCK_MONOTONIC).expect("CLOCK_MONOTONIC");
    t.tv_sec() as u64 * 1_000_000 + t.tv_nsec() as u64 / 1_000
}

/// A booted Debian with systemd as PID 1 and the project installed; see the module's doc.
pub struct Container {
    name: String,
    run: PathBuf,
    root: PathBuf,
    nspawn: Option<Child>,
    leader: u32,
    mounted: bool,
    cgroups: Vec<PathBuf>,
}

impl Container {
    /// Boots a fresh copy of the cached root file system with the project installed by
    /// `deploy/install.sh`, and waits until systemd reports the system `running`. Panics,
    /// with the reason and advice, if the machine cannot (no root, tools missing).
    pub fn boot(test: &str) -> Container {
        let lower = rootfs().unwrap_or_else(|e| panic!("{e}"));
        let name = format!(
            "{}-{}-{}",
            std::process::id(),
            NEXT.fetch_add(1, Ordering::SeqCst),
            test.chars().take(20).collect::<String>()
        );
        let run = cache_dir().join("runs").join(&name);
        let mut c = Container {
            name: format!("bl-{name}")
                .chars()
                .filter(|ch| ch.is_ascii_alphanumeric() || *ch == '-')
                .take(60)
                .collect(),
            root: run.join("root"),
            run,
            nspawn: None,
            leader: 0,
            mounted: false,
            cgroups: Vec::new(),
        };
        for d in ["upper", "work", "root"] {
            std::fs::create_dir_all(c.run.join(d)).unwrap();
        }
        let options = format!(
            "lowerdir={},upperdir={},workdir={}",
            lower.display(),
            c.run.join("upper").display(),
            c.run.join("work").display()
        );
        let mount = run_bounded(
            Command::new("mount")
                .args(["-t", "overlay", "overlay", "-o", &options])
                .arg(&c.root),
            None,
            Duration::from_secs(30),
        )
        .unwrap_or_else(|e| panic!("{e}"));
        assert!(
            mount.success(),
            "an overlay of the root file system could not be mounted (the kernel needs overlayfs):\n{mount}"
        );
        c.mounted = true;

        let install = run_bounded(
            Command::new("bash")
                .arg(repo().join("deploy/install.sh"))
                .env("DESTDIR", &c.root),
            None,
            Duration::from_secs(120),
        )
        .unwrap_or_else(|e| panic!("{e}"));
        assert!(
            install.success(),
            "deploy/install.sh into the root file system failed:\n{install}"
        );

        c.cgroups = cgroup_dirs(&name);
        for group in &c.cgroups {
            std::fs::create_dir_all(group)
                .unwrap_or_else(|e| panic!("cgroup {}: {e}", group.display()));
        }
        c.spawn();
        c.wait_booted();
        c
    }

    /// Starts systemd-nspawn (in this container's cgroups) and finds the container's PID 1.
    fn spawn(&mut self) {
        let console = std::fs::File::create(self.console_path()).unwrap();
        let mut cmd = Command::new("sh");
        cmd.arg("-c")
            .arg(
                "for g in $BILATERAL_CGROUPS; do echo $$ > \"$g/cgroup.procs\" || exit 125; done; \
                 exec setpriv --pdeathsig TERM -- \"$@\"",
            )
            .arg("sh")
            .arg("systemd-nspawn")
            .arg("--quiet")
            .arg("--directory")
            .arg(&self.root)
            .arg(format!("--machine={}", self.name))
            .args(["--register=no", "--boot", "--private-network"])
            .args(["--link-journal=no", "--console=read-only"])
            .arg(format!("--capability={EXTRA_CAPABILITIES}"));
        if !host_runs_systemd() {
            cmd.arg("--keep-unit");
        }
        cmd.env(
            "BILATERAL_CGROUPS",
            self.cgroups
                .iter()
                .map(|g| g.display().to_string())
                .collect::<Vec<_>>()
                .join(" "),
        )
        .stdin(Stdio::null())
        .stdout(console.try_clone().unwrap())
        .stderr(console);
        let child = cmd
            .spawn()
            .unwrap_or_else(|e| panic!("systemd-nspawn: {e}"));
        let nspawn = child.id();
        self.nspawn = Some(child);
        let deadline = Instant::now() + Duration::from_secs(30);
        while Instant::now() < deadline {
            if let Some(Ok(Some(status))) = self.nspawn.as_mut().map(|c| c.try_wait()) {
                panic!(
                    "systemd-nspawn exited ({status}) before the container booted:\n{}",
                    self.console()
                );
            }
            let children =
                std::fs::read_to_string(format!("/proc/{nspawn}/task/{nspawn}/children"))
                    .unwrap_or_default();
            if let Some(pid) = children
                .split_whitespace()
                .filter_map(|p| p.parse::<u32>().ok())
                .find(|p| {
                    std::fs::read_to_string(format!("/proc/{p}/comm"))
                        .is_ok_and(|c| c.trim() == "systemd")
                })
            {
                self.leader = pid;
                return;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        panic!(
            "the container's systemd did not start within 30 s:\n{}",
            self.console()
        );
    }

    /// Waits until `systemctl is-system-running` says `running` (nothing failed).
    fn wait_booted(&self) {
        let deadline = Instant::now() + BOOT_TIMEOUT;
        let mut last = String::new();
        while Instant::now() < deadline {
            match self.try_exec(
                &["systemctl", "is-system-running", "--wait"],
                None,
                Duration::from_secs(30),
            ) {
                Ok(o) if o.stdout.trim() == "running" => return,
                Ok(o) if o.stdout.trim() == "degraded" => panic!(
                    "the container booted degraded:\n{}",
                    self.exec(&["systemctl", "--failed", "--no-legend"]).stdout
                ),
                Ok(o) => last = format!("{}{}", o.stdout, o.stderr),
                Err(e) => last = e,
            }
            std::thread::sleep(Duration::from_millis(200));
        }
        panic!(
            "the container was not running within {} s: {last}\n{}",
            BOOT_TIMEOUT.as_secs(),
            self.console()
        );
    }

    fn console_path(&self) -> PathBuf {
        self.run.join("console.log")
    }

    /// What the container printed on its console (boot and shutdown messages), last lines.
    pub fn console(&self) -> String {
        tail(
            &std::fs::read_to_string(self.console_path()).unwrap_or_default(),
            60,
        )
    }

    /// The container's `/`, seen from the host.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Everything written since the clean root file system (the overlay's upper layer; a
    /// deleted file of the lower layer shows as a character device, a whiteout).
    pub fn changes(&self) -> PathBuf {
        self.run.join("upper")
    }

    /// The host PID of the container's systemd.
    pub fn leader(&self) -> u32 {
        self.leader
    }

    /// Runs `args` inside the container as root (all its namespaces, a clean environment).
    pub fn try_exec(
        &self,
        args: &[&str],
        stdin: Option<&[u8]>,
        timeout: Duration,
    ) -> Result<Output, String> {
        let leader = self.leader.to_string();
        run_bounded(
            Command::new("nsenter")
                .args(["--target", &leader, "--all", "--"])
                .args([
                    "env",
                    "-i",
                    "PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin",
                ])
                .args([
                    "LANG=C.UTF-8",
                    "SYSTEMD_COLORS=0",
                    "SYSTEMD_PAGER=",
                    "TERM=dumb",
                ])
                .args(args),
            stdin,
            timeout,
        )
    }

    /// Runs `args` inside the container as root; panics if it cannot be run or hangs.
    pub fn exec(&self, args: &[&str]) -> Output {
        self.try_exec(args, None, COMMAND_TIMEOUT)
            .unwrap_or_else(|e| panic!("in the container: {e}"))
    }

    /// Runs `args` inside the container as root and returns its output; panics unless it
    /// exits 0.
    pub fn check(&self, args: &[&str]) -> String {
        let out = self.exec(args);
        assert!(out.success(), "in the container, {args:?}: {out}");
        out.stdout
    }

    /// Runs `args` inside the container as the user `user` (runuser).
    pub fn exec_as(&self, user: &str, args: &[&str]) -> Output {
        let mut all = vec!["runuser", "-u", user, "--"];
        all.extend_from_slice(args);
        self.exec(&all)
    }

    /// A property of a unit (`systemctl show -p NAME --value`).
    pub fn show(&self, unit: &str, property: &str) -> String {
        self.check(&["systemctl", "show", "-p", property, "--value", unit])
            .trim()
            .to_owned()
    }

    /// Polls `done` every 100 ms until it holds; panics after `timeout` naming `what`, with
    /// the end of the journal.
    pub fn wait_for(&self, what: &str, timeout: Duration, mut done: impl FnMut(&Self) -> bool) {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if done(self) {
                return;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        panic!(
            "not within {:.1} s: {what}\n--- journal ---\n{}",
            timeout.as_secs_f64(),
            self.journal_text(80)
        );
    }

    /// The last `n` lines of the journal, as text.
    pub fn journal_text(&self, n: usize) -> String {
        let lines = n.to_string();
        self.try_exec(
            &[
                "journalctl",
                "--no-pager",
                "-n",
                &lines,
                "-o",
                "short-monotonic",
            ],
            None,
            COMMAND_TIMEOUT,
        )
        .map(|o| o.stdout)
        .unwrap_or_else(|e| e)
    }

    /// Every journal entry of this boot, oldest first.
    pub fn journal(&self) -> Vec<JournalEntry> {
        let out = self.check(&["journalctl", "--no-pager", "-b", "-o", "json"]);
        out.lines()
            .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
            .map(|v| {
                // journald gives a field with control characters as an array of bytes.
                let text = |key: &str| match v.get(key) {
                    Some(serde_json::Value::String(s)) => Some(s.clone()),
                    Some(serde_json::Value::Array(bytes)) => Some(
                        String::from_utf8_lossy(
                            &bytes
                                .iter()
                                .filter_map(|b| b.as_u64().map(|b| b as u8))
                                .collect::<Vec<u8>>(),
                        )
                        .into_owned(),
                    ),
                    _ => None,
                };
                JournalEntry {
                    monotonic_us: text("__MONOTONIC_TIMESTAMP")
                        .and_then(|t| t.parse().ok())
                        .unwrap_or(0),
                    pid: text("_PID").and_then(|p| p.parse().ok()),
                    unit: text("UNIT"),
                    sender_unit: text("_SYSTEMD_UNIT"),
                    message: text("MESSAGE").unwrap_or_default(),
                }
            })
            .collect()
    }

    /// The host PID of the container's process `pid`.
    pub fn host_pid(&self, pid: u32) -> Option<u32> {
        let ns = std::fs::read_link(format!("/proc/{}/ns/pid", self.leader)).ok()?;
        self.host_pids().into_iter().find(|p| {
            std::fs::read_link(format!("/proc/{p}/ns/pid"))
                .ok()
                .as_ref()
                == Some(&ns)
                && std::fs::read_to_string(format!("/proc/{p}/status"))
                    .ok()
                    .and_then(|s| {
                        s.lines()
                            .find(|l| l.starts_with("NSpid:"))
                            .and_then(|l| l.split_whitespace().last()?.parse::<u32>().ok())
                    })
                    == Some(pid)
        })
    }

    /// Host PIDs of every process in the container (its PID namespace).
    pub fn host_pids(&self) -> Vec<u32> {
        let Ok(ns) = std::fs::read_link(format!("/proc/{}/ns/pid", self.leader)) else {
            return Vec::new();
        };
        std::fs::read_dir("/proc")
            .into_iter()
            .flatten()
            .flatten()
            .filter_map(|e| e.file_name().to_str()?.parse::<u32>().ok())
            .filter(|p| {
                std::fs::read_link(format!("/proc/{p}/ns/pid"))
                    .ok()
                    .as_ref()
                    == Some(&ns)
            })
            .collect()
    }

    /// The systemd-nspawn process's PID.
    pub fn nspawn_pid(&self) -> Option<u32> {
        self.nspawn.as_ref().map(Child::id)
    }

    /// Powers the container off and removes everything it made; says what it could not do.
    pub fn shut_down(mut self) -> Result<(), String> {
        self.power_off_and_clean()
    }

    fn power_off_and_clean(&mut self) -> Result<(), String> {
        let mut problems = Vec::new();
        if let Some(mut nspawn) = self.nspawn.take() {
            let exited = |n: &mut Child, within: Duration| {
                let deadline = Instant::now() + within;
                loop {
                    if let Ok(Some(_)) = n.try_wait() {
                        return true;
                    }
                    if Instant::now() >= deadline {
                        return false;
                    }
                    std::thread::sleep(Duration::from_millis(50));
                }
            };
            if self.leader != 0 {
                let _ = self.try_exec(&["systemctl", "poweroff"], None, Duration::from_secs(10));
            } else {
                let _ = Command::new("kill")
                    .args(["-TERM", &nspawn.id().to_string()])
                    .status();
            }
            // The units stop in order, each within its TimeoutStopSec (5 s).
            if !exited(&mut nspawn, Duration::from_secs(45)) {
                problems.push("the container did not power off within 45 s; killed".to_owned());
                if self.leader != 0 {
                    let _ = Command::new("kill")
                        .args(["-KILL", &self.leader.to_string()])
                        .status();
                }
                let _ = nspawn.kill();
                if !exited(&mut nspawn, Duration::from_secs(10)) {
                    problems.push(format!("systemd-nspawn {} did not exit", nspawn.id()));
                }
            }
        }
        let cleanup = Cleanup {
            run: self.run.clone(),
            mounted: self.mounted,
            cgroups: std::mem::take(&mut self.cgroups),
        };
        self.mounted = false;
        if let Err(e) = cleanup.run() {
            problems.push(e);
        }
        if problems.is_empty() {
            Ok(())
        } else {
            Err(problems.join("; "))
        }
    }
}

impl Drop for Container {
    fn drop(&mut self) {
        if let Err(e) = self.power_off_and_clean() {
            eprintln!("container {}: {e}", self.name);
        }
    }
}
