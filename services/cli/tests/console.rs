//! `bilateral up`'s console as the operator sees it: in a pseudo-terminal it draws one line
//! per service and redraws them in place (the cursor goes up over the block), the last frame
//! shows every service ticking, and the services' own log lines are not on the terminal but in
//! the run's log file; without a terminal the output is plain lines without an escape code,
//! the logs again in the file; with `--verbose` the services log to the terminal as before and
//! there is no log file. Each run is bounded (a watchdog kills it and fails the test).

use nix::pty::{openpty, Winsize};
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{mpsc, Mutex};
use std::time::{Duration, Instant};

/// One process test at a time in this binary: they run real-time services on 2 cores.
static EXCLUSIVE: Mutex<()> = Mutex::new(());

/// The services plain `up` runs, in the order the console shows them.
const SERVICES: [&str; 3] = ["logger", "control", "device"];

/// How long a run may take before the watchdog kills it: far more than its few seconds.
const WATCHDOG: Duration = Duration::from_secs(90);

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// `bilateral up --seconds S --out DIR ...` under a prefix of its own, with the test bench's
/// config (as tests/up.rs), not started yet.
struct Run {
    prefix: String,
    dir: tempfile::TempDir,
}

impl Run {
    fn new(test: &str) -> Self {
        let run = Self {
            prefix: format!("console{}_{test}_", std::process::id()),
            dir: tempfile::tempdir().unwrap(),
        };
        std::fs::write(run.config(), "[runtime]\nrealtime_priority = 40\n").unwrap();
        run
    }

    fn config(&self) -> PathBuf {
        self.dir.path().join("bench.toml")
    }

    fn out(&self) -> PathBuf {
        self.dir.path().join("out")
    }

    fn command(&self, seconds: &str, more: &[&str]) -> Command {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_bilateral"));
        cmd.current_dir(root())
            .arg("--prefix")
            .arg(&self.prefix)
            .arg("--config")
            .arg(self.config())
            .args(["up", "--seconds", seconds, "--out"])
            .arg(self.out())
            .args(more)
            .stdin(Stdio::null());
        cmd
    }

    /// The log files `up` wrote in its --out directory.
    fn logs(&self) -> Vec<PathBuf> {
        let mut logs: Vec<PathBuf> = std::fs::read_dir(self.out())
            .map(|d| d.flatten().map(|e| e.path()).collect())
            .unwrap_or_default();
        logs.retain(|p| p.extension().is_some_and(|x| x == "log"));
        logs
    }
}

impl Drop for Run {
    fn drop(&mut self) {
        shared::ipc::remove_prefix_files(&self.prefix);
    }
}

/// Waits for `child` to exit within [`WATCHDOG`] and returns its exit code; kills it and
/// panics with `what_it_printed()` if it does not.
fn finish(child: &mut Child, what_it_printed: impl Fn() -> String) -> i32 {
    let start = Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status.code().expect("exited, not killed");
        }
        if start.elapsed() > WATCHDOG {
            let _ = child.kill();
            let _ = child.wait();
            panic!(
                "bilateral did not exit within {WATCHDOG:?}; it printed:\n{}",
                what_it_printed()
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Runs `cmd` with its stdout and stderr on a pseudo-terminal of 200 x 50; returns its exit
/// code and everything it wrote there.
fn in_pty(mut cmd: Command) -> (i32, String) {
    let size = Winsize {
        ws_row: 50,
        ws_col: 200,
        ws_xpixel: 0,
        ws_ypixel: 0,
    };
    let pty = openpty(&size, None).expect("a pseudo-terminal");
    // Copies that close on exec (the originals do not): only stdout and stderr reach the
    // child, so the terminal hangs up when it and its services have exited.
    let master = pty.master.try_clone().unwrap();
    let slave = pty.slave.try_clone().unwrap();
    drop(pty);
    let mut child = {
        cmd.stdout(Stdio::from(slave.try_clone().unwrap()))
            .stderr(Stdio::from(slave))
            // A terminal the console draws on, whatever runs the tests.
            .env("TERM", "xterm-256color");
        let child = cmd.spawn().expect("bilateral starts");
        drop(cmd);
        child
    };
    let captured = std::sync::Arc::new(Mutex::new(Vec::new()));
    let (done_tx, done_rx) = mpsc::channel();
    {
        let captured = captured.clone();
        let mut master = std::fs::File::from(master);
        std::thread::spawn(move || {
            let mut buf = [0u8; 4096];
            // EIO once every writer has closed the terminal.
            while let Ok(n) = master.read(&mut buf) {
                if n == 0 {
                    break;
                }
                captured.lock().unwrap().extend_from_slice(&buf[..n]);
            }
            let _ = done_tx.send(());
        });
    }
    let text = || String::from_utf8_lossy(&captured.lock().unwrap()).into_owned();
    let code = finish(&mut child, text);
    // The last bytes: the reader ends when the terminal hangs up, or this gives up on it.
    let _ = done_rx.recv_timeout(Duration::from_secs(10));
    (code, text())
}

/// The ticks a console line reports.
fn ticks(line: &str) -> u64 {
    line.split("ticks ")
        .nth(1)
        .and_then(|t| t.split_whitespace().next())
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("no ticks in {line:?}"))
}

/// Asserts that `log` holds every service's INFO health lines.
fn assert_health_lines_in(log: &Path) {
    let text = std::fs::read_to_string(log).unwrap();
    for s in SERVICES {
        assert!(
            text.lines()
                .any(|l| l.contains("INFO") && l.contains(&format!("{s}: ticks "))),
            "no health line of {s} in {}:\n{text}",
            log.display()
        );
    }
}

#[test]
fn on_a_terminal_up_redraws_one_line_per_service_in_place_and_logs_to_a_file() {
    let _one = EXCLUSIVE.lock().unwrap_or_else(|e| e.into_inner());
    let run = Run::new("pty");
    // Recording, so that the logger ticks too (its ticks are the frames it wrote).
    let (code, text) = in_pty(run.command("4", &["--episode", "console"]));
    assert_eq!(code, 0, "{text}");
    // Redrawn in place: every frame after the first goes up over the block, which has one
    // line per service.
    let ups: Vec<&str> = text.split("\x1b[").skip(1).collect();
    let up_counts: Vec<&str> = ups
        .iter()
        .filter_map(|s| s.split_once('A').map(|(n, _)| n))
        .filter(|n| !n.is_empty() && n.chars().all(|c| c.is_ascii_digit()))
        .collect();
    assert!(up_counts.len() >= 2, "not redrawn in place:\n{text:?}");
    assert!(
        up_counts.iter().all(|n| *n == SERVICES.len().to_string()),
        "{up_counts:?}"
    );
    // The last frame (each starts by turning line wrapping off): each service's line, each
    // ticking.
    let last = text.rsplit_once("\x1b[?7l").unwrap().1;
    let block = last.split("\x1b[J").next().unwrap();
    let lines: Vec<&str> = block
        .split("\r\x1b[2K")
        .skip(1)
        .map(|l| l.trim_end())
        .collect();
    assert_eq!(lines.len(), SERVICES.len(), "{block:?}");
    for (line, s) in lines.iter().zip(SERVICES) {
        assert!(line.starts_with(s), "{line:?} is not {s}'s");
        assert!(ticks(line) > 0, "{s} did not tick: {line:?}");
    }
    // The services' health lines are in the log file, not on the terminal.
    for s in SERVICES {
        assert!(
            !text.contains(&format!("{s}: ticks ")),
            "{s}'s health lines on the terminal:\n{text}"
        );
    }
    let logs = run.logs();
    assert_eq!(logs.len(), 1, "{logs:?}");
    assert!(
        text.contains(&format!("up: service logs in {}", logs[0].display())),
        "the log's path is not printed:\n{text}"
    );
    assert_health_lines_in(&logs[0]);
}

#[test]
fn without_a_terminal_up_prints_plain_lines_without_escape_codes() {
    let _one = EXCLUSIVE.lock().unwrap_or_else(|e| e.into_inner());
    let run = Run::new("plain");
    let (stdout, stderr) = (run.dir.path().join("stdout"), run.dir.path().join("stderr"));
    let mut cmd = run.command("2", &["--episode", "console"]);
    cmd.stdout(std::fs::File::create(&stdout).unwrap())
        .stderr(std::fs::File::create(&stderr).unwrap());
    let mut child = cmd.spawn().expect("bilateral starts");
    let read = |p: &Path| std::fs::read_to_string(p).unwrap_or_default();
    let code = finish(&mut child, || read(&stdout) + &read(&stderr));
    let (out, err) = (read(&stdout), read(&stderr));
    assert_eq!(code, 0, "stdout:\n{out}\nstderr:\n{err}");
    assert!(
        !out.contains('\x1b') && !err.contains('\x1b'),
        "{out:?}\n{err:?}"
    );
    // The summary at the end: a plain line per service, ticking.
    for s in SERVICES {
        let line = out
            .lines()
            .find(|l| l.starts_with("up ") && l.contains(&format!(" s: {s} ")))
            .unwrap_or_else(|| panic!("no summary of {s}:\n{out}"));
        assert!(ticks(line) > 0, "{line}");
        assert!(
            !(out.clone() + &err).contains(&format!("{s}: ticks ")),
            "{out}\n{err}"
        );
    }
    let logs = run.logs();
    assert_eq!(logs.len(), 1, "{logs:?}");
    assert!(out.contains(&format!("up: service logs in {}", logs[0].display())));
    assert_health_lines_in(&logs[0]);
}

#[test]
fn with_verbose_the_services_log_to_the_terminal_and_to_no_file() {
    let _one = EXCLUSIVE.lock().unwrap_or_else(|e| e.into_inner());
    let run = Run::new("verbose");
    let stderr = run.dir.path().join("stderr");
    let mut cmd = run.command("2", &["--verbose"]);
    cmd.stdout(Stdio::null())
        .stderr(std::fs::File::create(&stderr).unwrap());
    let mut child = cmd.spawn().expect("bilateral starts");
    let read = || std::fs::read_to_string(&stderr).unwrap_or_default();
    let code = finish(&mut child, read);
    let err = read();
    assert_eq!(code, 0, "{err}");
    for s in SERVICES {
        assert!(err.contains(&format!("{s}: ticks ")), "{s}:\n{err}");
    }
    assert!(run.logs().is_empty(), "{:?}", run.logs());
}
