//! `bilateral up` itself, as a process with its children: the README's first command (an
//! autonomous run) prints its result line and exits 0; a run too short to draw 2 cm exits 1;
//! the inference process SIGKILLed in the middle of an autonomous run is started again, the
//! policy resumes, the episode notes the restart and the run still succeeds (exit 0, the
//! restart in the result line); a service that keeps dying is given up on after 5 starts
//! within 60 s, as the systemd units do, and the run stops with the reason and exit code 3; and
//! `up` killed with SIGKILL takes its children down with it. Every wait is on an observable
//! event (a process, a frame, an exit) with a generous bound.

use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// One process test at a time in this binary: they run real-time services on 2 cores.
static EXCLUSIVE: Mutex<()> = Mutex::new(());

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// A `bilateral` process under a prefix of its own, with the test bench's config (device and
/// control at SCHED_FIFO 40). Dropping it SIGKILLs it (its children follow) and removes the
/// prefix's shared memory.
struct Up {
    child: Option<Child>,
    prefix: String,
    dir: tempfile::TempDir,
}

impl Up {
    fn start(test: &str, args: &[&str]) -> Self {
        let prefix = format!("up{}_{test}_", std::process::id());
        let dir = tempfile::tempdir().unwrap();
        let config = dir.path().join("bench.toml");
        std::fs::write(&config, "[runtime]\nrealtime_priority = 40\n").unwrap();
        let child = Command::new(env!("CARGO_BIN_EXE_bilateral"))
            .current_dir(root())
            .arg("--prefix")
            .arg(&prefix)
            .arg("--config")
            .arg(&config)
            .args(args)
            .stdin(Stdio::null())
            // Files, not pipes: the children's logs go there too, and a full pipe would block.
            .stdout(std::fs::File::create(dir.path().join("stdout")).unwrap())
            .stderr(std::fs::File::create(dir.path().join("stderr")).unwrap())
            .spawn()
            .expect("bilateral starts");
        Self {
            child: Some(child),
            prefix,
            dir,
        }
    }

    fn pid(&self) -> i32 {
        self.child.as_ref().unwrap().id() as i32
    }

    /// Waits for it to exit, at most `timeout` (then it is killed and the test fails); returns
    /// its exit code, stdout and stderr.
    fn finish(&mut self, timeout: Duration) -> (i32, String, String) {
        let pid = self.pid();
        let start = Instant::now();
        loop {
            let exited = std::fs::read_to_string(format!("/proc/{pid}/stat"))
                .map(|s| state_of(&s) == Some('Z'))
                .unwrap_or(true);
            if exited {
                break;
            }
            if start.elapsed() > timeout {
                let _ = kill(Pid::from_raw(pid), Signal::SIGKILL);
                let _ = self.child.take().unwrap().wait();
                let (stdout, stderr) = self.output();
                panic!("bilateral did not exit within {timeout:?}\nstdout:\n{stdout}\nstderr:\n{stderr}");
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let status = self.child.take().unwrap().wait().unwrap();
        let (stdout, stderr) = self.output();
        (status.code().expect("exited, not killed"), stdout, stderr)
    }

    /// What it printed so far to stdout and to stderr.
    fn output(&self) -> (String, String) {
        let read = |n| std::fs::read_to_string(self.dir.path().join(n)).unwrap_or_default();
        (read("stdout"), read("stderr"))
    }
}

impl Drop for Up {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
        // Its children get SIGTERM from PR_SET_PDEATHSIG; give them time to go first.
        let _ = wait_until(Duration::from_secs(10), || {
            children_of(-1, &self.prefix).is_empty().then_some(())
        });
        shared::ipc::remove_prefix_files(&self.prefix);
    }
}

/// The state letter of a `/proc/PID/stat` line.
fn state_of(stat: &str) -> Option<char> {
    stat.rsplit_once(')')?.1.trim_start().chars().next()
}

/// The parent pid of a `/proc/PID/stat` line.
fn ppid_of(stat: &str) -> Option<i32> {
    stat.rsplit_once(')')?
        .1
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()
}

/// Live (not zombie) processes whose command line has `--prefix PREFIX`, with their binary's
/// file name, and, if `parent` is not -1, whose parent is `parent`.
fn children_of(parent: i32, prefix: &str) -> Vec<(i32, String)> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<i32>() else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
            continue;
        };
        if state_of(&stat) == Some('Z') || (parent != -1 && ppid_of(&stat) != Some(parent)) {
            continue;
        }
        let Ok(cmdline) = std::fs::read(format!("/proc/{pid}/cmdline")) else {
            continue;
        };
        let args: Vec<String> = cmdline
            .split(|&b| b == 0)
            .map(|a| String::from_utf8_lossy(a).into_owned())
            .collect();
        let ours = args
            .windows(2)
            .any(|w| w[0] == "--prefix" && w[1] == prefix);
        let name = args
            .first()
            .and_then(|a| Path::new(a).file_name())
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        if ours && name.starts_with("bilateral-") {
            out.push((pid, name));
        }
    }
    out
}

fn wait_until<T>(timeout: Duration, mut f: impl FnMut() -> Option<T>) -> Option<T> {
    let start = Instant::now();
    loop {
        if let Some(v) = f() {
            return Some(v);
        }
        if start.elapsed() > timeout {
            return None;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The length drawn that the result line reports (mm).
fn drawn_mm(stdout: &str) -> f64 {
    let line = stdout
        .lines()
        .find(|l| l.contains(" drew ") && l.contains("through the real processes"))
        .unwrap_or_else(|| panic!("no result line in\n{stdout}"));
    line.split(" drew ")
        .nth(1)
        .unwrap()
        .split(" mm")
        .next()
        .unwrap()
        .parse()
        .unwrap()
}

fn model2() -> String {
    root().join("models/model2.onnx").display().to_string()
}

/// `up --autonomous --model models/model2.onnx --angle 15 --seconds S --out DIR ...` (the
/// README's first command with a scratch --out) under a prefix and config of its own.
fn autonomous(test: &str, seconds: &str, out: &std::path::Path, more: &[&str]) -> Up {
    let model = model2();
    let out = out.display().to_string();
    let mut args = vec![
        "up",
        "--autonomous",
        "--model",
        &model,
        "--angle",
        "15",
        "--seconds",
        seconds,
        "--out",
        &out,
    ];
    args.extend_from_slice(more);
    Up::start(test, &args)
}

#[test]
fn the_readmes_first_command_draws_2_cm_prints_its_result_and_exits_0() {
    let _one = EXCLUSIVE.lock().unwrap_or_else(|e| e.into_inner());
    // The README's command, with a scratch --out (and, above, a prefix and config of its own).
    let dir = tempfile::tempdir().unwrap();
    let mut up = autonomous("readme", "8", dir.path(), &[]);
    let (code, stdout, stderr) = up.finish(Duration::from_secs(90));
    assert_eq!(code, 0, "stdout:\n{stdout}\nstderr:\n{stderr}");
    assert!(stdout.contains("-> success"), "{stdout}");
    assert!(drawn_mm(&stdout) >= 20.0, "{stdout}");
    assert!(
        stdout.contains("episode ") && stdout.contains("figure "),
        "{stdout}"
    );
    assert!(
        !stdout.contains("restarted"),
        "nothing was restarted: {stdout}"
    );
}

#[test]
fn an_autonomous_run_that_draws_less_than_2_cm_exits_1() {
    let _one = EXCLUSIVE.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    // 1.5 s is still the start of the run: the policy has not reached the ruler.
    let mut up = autonomous("short", "1.5", dir.path(), &[]);
    let (code, stdout, stderr) = up.finish(Duration::from_secs(60));
    assert_eq!(code, 1, "stdout:\n{stdout}\nstderr:\n{stderr}");
    assert!(stdout.contains("-> FAILED"), "{stdout}");
    assert!(drawn_mm(&stdout) < 20.0, "{stdout}");
}

#[test]
fn inference_sigkilled_mid_run_is_restarted_the_policy_resumes_and_the_run_succeeds() {
    let _one = EXCLUSIVE.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let mut up = autonomous("restart", "12", dir.path(), &["--episode", "killed"]);
    let ipc = shared::ipc::Ipc::open(&up.prefix, "test").unwrap();
    let commands = ipc.recording(shared::ipc::POLICY_COMMAND).unwrap();
    // Mid-run: once the policy has published 300 commands.
    let first = wait_until(Duration::from_secs(60), || {
        let mut newest = None;
        while let Ok(Some(s)) = commands.receive() {
            newest = Some(s.payload().header.seq);
        }
        newest.filter(|&seq| seq >= 300)
    });
    assert!(first.is_some(), "no policy commands");
    let pid = up.pid();
    let inference = |exclude: Option<i32>| {
        children_of(pid, &up.prefix)
            .into_iter()
            .find(|(p, n)| n == "bilateral-inference" && Some(*p) != exclude)
            .map(|(p, _)| p)
    };
    let victim = inference(None).expect("an inference child of up");
    kill(Pid::from_raw(victim), Signal::SIGKILL).unwrap();
    // `up` starts it again (0.5 s later) ...
    let again = wait_until(Duration::from_secs(20), || inference(Some(victim)));
    assert!(again.is_some(), "inference was not started again");
    // ... and its commands arrive: the sequence starts over.
    let resumed = wait_until(Duration::from_secs(30), || {
        let mut restarted = None;
        while let Ok(Some(s)) = commands.receive() {
            if s.payload().header.seq < 300 {
                restarted = Some(());
            }
        }
        restarted
    });
    assert!(
        resumed.is_some(),
        "no policy command from the restarted inference"
    );
    drop(commands);
    drop(ipc);
    let (code, stdout, stderr) = up.finish(Duration::from_secs(90));
    assert_eq!(code, 0, "stdout:\n{stdout}\nstderr:\n{stderr}");
    assert!(stdout.contains("-> success"), "{stdout}");
    assert!(drawn_mm(&stdout) >= 20.0, "{stdout}");
    assert!(
        stdout.contains("bilateral-inference restarted 1 time(s)"),
        "the result notes the restart: {stdout}"
    );
    // The episode notes it: the policy commands' publisher started over, and the new one's
    // commands are in it.
    let e = logger::reader::read_episode(&dir.path().join("killed.mcap")).unwrap();
    let summary = e.summary.expect("summary");
    let key = format!("publisher_restarts.{}", shared::ipc::POLICY_COMMAND.name);
    assert_eq!(summary[&key], "1", "{summary:?}");
    let back = e
        .policy_commands
        .windows(2)
        .position(|w| w[1].header.seq < w[0].header.seq)
        .expect("the restart in the recorded commands");
    assert!(
        e.policy_commands.len() - back > 100,
        "{} commands after the restart",
        e.policy_commands.len() - back
    );
}

#[test]
fn a_service_that_keeps_dying_stops_the_run_after_5_starts_in_a_minute_with_exit_code_3() {
    let _one = EXCLUSIVE.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let mut up = autonomous("crashloop", "50", dir.path(), &[]);
    let pid = up.pid();
    // The bench is up (the device starts last) before the first kill.
    let up_ready = wait_until(Duration::from_secs(60), || {
        children_of(pid, &up.prefix)
            .iter()
            .any(|(_, n)| n == "bilateral-device")
            .then_some(())
    });
    assert!(
        up_ready.is_some(),
        "the bench did not start: {:?}",
        up.output()
    );
    let mut killed = Vec::new();
    let started = Instant::now();
    // Kill every inference process `up` starts, until `up` gives up.
    while started.elapsed() < Duration::from_secs(50) {
        let up_alive = std::fs::read_to_string(format!("/proc/{pid}/stat"))
            .is_ok_and(|s| state_of(&s) != Some('Z'));
        if !up_alive {
            break;
        }
        if let Some((victim, _)) = children_of(pid, &up.prefix)
            .into_iter()
            .find(|(p, n)| n == "bilateral-inference" && !killed.contains(p))
        {
            kill(Pid::from_raw(victim), Signal::SIGKILL).unwrap();
            killed.push(victim);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let (code, stdout, stderr) = up.finish(Duration::from_secs(30));
    assert_eq!(code, 3, "stdout:\n{stdout}\nstderr:\n{stderr}");
    assert_eq!(killed.len(), 5, "5 starts, then it gave up: {stderr}");
    assert!(
        stderr.contains("bilateral-inference failed")
            && stderr.contains("after 5 starts within 60 s; gave up restarting it")
            && stderr.contains("stopped the others (device first)"),
        "{stderr}"
    );
    assert!(
        children_of(-1, &up.prefix).is_empty(),
        "the others are stopped"
    );
}

#[test]
fn killing_up_with_sigkill_takes_its_children_down() {
    let _one = EXCLUSIVE.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().display().to_string();
    let mut up = Up::start("sigkill", &["up", "--seconds", "120", "--out", &out]);
    let pid = up.pid();
    let children = wait_until(Duration::from_secs(60), || {
        let c = children_of(pid, &up.prefix);
        (c.len() == 3).then_some(c)
    })
    .expect("logger, control and device running under up");
    kill(Pid::from_raw(pid), Signal::SIGKILL).unwrap();
    let _ = up.child.take().unwrap().wait();
    let gone = wait_until(Duration::from_secs(20), || {
        children
            .iter()
            .all(|(p, _)| {
                std::fs::read_to_string(format!("/proc/{p}/stat"))
                    .map_or(true, |s| state_of(&s) == Some('Z'))
            })
            .then_some(())
    });
    if gone.is_none() {
        // What each survivor is doing, for the next time this is seen (twice so far): whether
        // SIGTERM is pending, blocked or caught, and where each of its threads sleeps.
        let left = children_of(-1, &up.prefix);
        let report: Vec<String> = left.iter().map(|(p, name)| survivor(*p, name)).collect();
        let (_, stderr) = up.output();
        for (p, _) in &left {
            let _ = kill(Pid::from_raw(*p), Signal::SIGKILL);
        }
        panic!(
            "still running after up was killed: {left:?}\n{}\nlast of the services' log:\n{}",
            report.join("\n"),
            stderr
                .lines()
                .rev()
                .take(30)
                .collect::<Vec<_>>()
                .into_iter()
                .rev()
                .collect::<Vec<_>>()
                .join("\n")
        );
    }
}

/// A running process's signal state (`/proc/PID/status`: state, parent, pending, blocked,
/// caught) and each thread's name, wait channel, system call and kernel stack.
fn survivor(pid: i32, name: &str) -> String {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    let fields: Vec<&str> = status
        .lines()
        .filter(|l| {
            [
                "State", "PPid", "SigPnd", "ShdPnd", "SigBlk", "SigIgn", "SigCgt",
            ]
            .iter()
            .any(|k| l.starts_with(&format!("{k}:")))
        })
        .collect();
    let mut threads = Vec::new();
    if let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) {
        for t in tasks.flatten() {
            let dir = t.path();
            let read = |f: &str| std::fs::read_to_string(dir.join(f)).unwrap_or_default();
            // `syscall`: the system call it is in and its arguments; `stack`: the kernel's
            // stack of it (readable as root, as the test machines run).
            threads.push(format!(
                "{} {} in {} (syscall {}; stack {})",
                t.file_name().to_string_lossy(),
                read("comm").trim(),
                read("wchan").trim(),
                read("syscall").trim(),
                read("stack")
                    .lines()
                    .map(str::trim)
                    .collect::<Vec<_>>()
                    .join(" < ")
            ));
        }
    }
    format!(
        "{pid} {name}: {}; threads: {}",
        fields.join(", "),
        threads.join("; ")
    )
}
