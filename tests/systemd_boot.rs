//! The lab-PC deployment under a real systemd: each test boots a Debian root file system with
//! systemd as PID 1 (`systemd-nspawn`, see `support::nspawn`), with the project installed by
//! `deploy/install.sh`, and checks one scenario of the deployment against that systemd:
//! bring-up (`enable --now`), control killed, stopped (watchdog) and crash-looping (start
//! limit), the target stopped in order, model swaps through the running units, and
//! `uninstall.sh --purge`. What the services did is read from the container's journal, from
//! `systemctl show`, from `bilateral` run as the `bilateral` user and from the episodes the
//! logger wrote (the device's applied torque on every tick).
//!
//! Needs root, debootstrap and systemd-nspawn (`deploy/setup.sh` installs them); the first
//! test builds the root file system into `target/systemd-rootfs/` (a few minutes, once).

mod support;

use logger::reader::{read_episode, Episode};
use shared::frames::{device_status, DeviceSample};
use std::path::PathBuf;
use std::time::Duration;
use support::nspawn::{monotonic_us, Container, Output};

/// The four services, in their start order.
const SERVICES: [&str; 4] = ["device", "control", "inference", "logger"];
/// The operator's command, as installed.
const BILATERAL: &str = "/opt/bilateral/bin/bilateral";
/// The models and episodes, as installed.
const MODELS: &str = "/var/lib/bilateral/models";
const EPISODES: &str = "var/lib/bilateral/episodes";

fn unit(service: &str) -> String {
    format!("bilateral-{service}.service")
}

/// The value of `key=` in the installed unit of `service`.
fn unit_setting(c: &Container, service: &str, key: &str) -> Option<String> {
    let text =
        std::fs::read_to_string(c.root().join("etc/systemd/system").join(unit(service))).ok()?;
    support::unit_value(&text, key).map(str::to_owned)
}

/// A time setting of the installed unit in microseconds (plain seconds, as the units write them).
fn unit_seconds_us(c: &Container, service: &str, key: &str) -> u64 {
    let v = unit_setting(c, service, key).unwrap_or_else(|| panic!("{service}: no {key}="));
    let s: f64 = v
        .parse()
        .unwrap_or_else(|_| panic!("{service}: {key}={v} is not plain seconds"));
    (s * 1e6) as u64
}

fn main_pid(c: &Container, service: &str) -> u32 {
    c.show(&unit(service), "MainPID").parse().unwrap()
}

/// Sends `signal` (`KILL`, `STOP`) to the container's process `pid` (the shell's `kill`:
/// minbase has no procps).
fn signal(c: &Container, pid: u32, signal: &str) {
    let pid = pid.to_string();
    c.check(&["sh", "-c", &format!("kill -{signal} \"$1\""), "sh", &pid]);
}

fn n_restarts(c: &Container, service: &str) -> u32 {
    c.show(&unit(service), "NRestarts").parse().unwrap()
}

/// `ActiveState` of every service, in [`SERVICES`] order.
fn states(c: &Container) -> Vec<String> {
    let mut args = vec!["systemctl", "show", "-p", "ActiveState", "--value"];
    let units: Vec<String> = SERVICES.iter().map(|s| unit(s)).collect();
    args.extend(units.iter().map(String::as_str));
    // One value per unit, the units separated by empty lines.
    let states: Vec<String> = c
        .check(&args)
        .lines()
        .filter(|l| !l.is_empty())
        .map(str::to_owned)
        .collect();
    assert_eq!(states.len(), SERVICES.len(), "{states:?}");
    states
}

/// Boots the deployment and starts it as a lab would: `systemctl enable --now bilateral.target`.
fn up(test: &str) -> Container {
    let c = Container::boot(test);
    c.check(&["systemctl", "enable", "--now", "bilateral.target"]);
    c.wait_for("all four services active", Duration::from_secs(60), |c| {
        states(c).iter().all(|s| s == "active")
    });
    c
}

/// `bilateral ARGS` as the `bilateral` user (iceoryx2's files are private to it).
fn bilateral(c: &Container, args: &[&str]) -> Output {
    let mut all = vec![BILATERAL];
    all.extend_from_slice(args);
    c.exec_as("bilateral", &all)
}

fn start_episode(c: &Container, name: &str) {
    let out = bilateral(c, &["episode", "start", name]);
    assert!(out.success(), "episode start {name}: {out}");
}

fn stop_episode(c: &Container) {
    let out = bilateral(c, &["episode", "stop"]);
    assert!(out.success(), "episode stop: {out}");
}

fn episode_path(c: &Container, name: &str) -> PathBuf {
    c.root().join(EPISODES).join(format!("{name}.mcap"))
}

fn episode(c: &Container, name: &str) -> Episode {
    let path = episode_path(c, name);
    read_episode(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn applied(s: &DeviceSample) -> bool {
    s.status & device_status::TORQUE_APPLIED != 0
}

fn stale(s: &DeviceSample) -> bool {
    s.status & device_status::COMMAND_STALE != 0
}

/// Every sample the device marked as without a fresh command applied exactly zero torque.
fn assert_zero_torque_whenever_stale(samples: &[DeviceSample]) {
    for s in samples.iter().filter(|s| stale(s)) {
        assert_eq!(s.applied_slave_torque, [0.0; 3], "tick {}", s.header.seq);
        assert_eq!(s.applied_master_torque, [0.0; 3], "tick {}", s.header.seq);
    }
}

/// The longest run of consecutive samples without a fresh command: `[start, end)`.
fn longest_stale_run(samples: &[DeviceSample]) -> Option<(usize, usize)> {
    let mut best: Option<(usize, usize)> = None;
    let mut start = None;
    for (i, s) in samples.iter().enumerate() {
        match (stale(s), start) {
            (true, None) => start = Some(i),
            (false, Some(a)) => {
                if best.is_none_or(|(x, y)| i - a > y - x) {
                    best = Some((a, i));
                }
                start = None;
            }
            _ => {}
        }
    }
    if let Some(a) = start {
        if best.is_none_or(|(x, y)| samples.len() - a > y - x) {
            best = Some((a, samples.len()));
        }
    }
    best
}

/// The sample's stamp in microseconds of CLOCK_MONOTONIC (the journal's clock).
fn stamp_us(s: &DeviceSample) -> u64 {
    s.header.stamp_ns / 1_000
}

/// The device applied control's commands before `before_us`, then zero torque through a run
/// of stale ticks that began after `from_us`, lasted at least `min_us`, and ended with
/// control's commands applied again, on at least 300 ticks.
fn assert_zero_torque_gap(samples: &[DeviceSample], from_us: u64, min_us: u64) {
    assert_zero_torque_whenever_stale(samples);
    let (a, b) = longest_stale_run(samples).expect("the device never went without a command");
    let before = samples[..a].iter().filter(|s| applied(s)).count();
    assert!(before >= 300, "only {before} ticks applied commands before");
    assert!(
        stamp_us(&samples[a]) + 100_000 >= from_us,
        "the longest zero-torque stretch began {} ms before the fault",
        (from_us - stamp_us(&samples[a])) / 1000
    );
    assert!(
        b < samples.len(),
        "the device never applied a command again"
    );
    let gap = stamp_us(&samples[b]) - stamp_us(&samples[a]);
    assert!(
        gap >= min_us,
        "zero torque for only {} ms (ticks {}..{})",
        gap / 1000,
        samples[a].header.seq,
        samples[b].header.seq
    );
    let after = samples[b..].iter().filter(|s| applied(s)).count();
    assert!(
        after >= 300,
        "only {after} of {} ticks applied commands after the restart",
        samples.len() - b
    );
}

/// The journal entries of systemd (PID 1) about `service` whose message starts with `prefix`.
fn systemd_says(
    journal: &[support::nspawn::JournalEntry],
    service: &str,
    prefix: &str,
) -> Vec<u64> {
    let u = unit(service);
    journal
        .iter()
        .filter(|e| e.pid == Some(1) && e.unit.as_deref() == Some(u.as_str()))
        .filter(|e| e.message.starts_with(prefix))
        .map(|e| e.monotonic_us)
        .collect()
}

/// A CPU list of systemd's (`1`, `0-1`, `0 2`) as an affinity mask.
fn cpu_mask(list: &str) -> u64 {
    list.split([' ', ','])
        .filter(|p| !p.is_empty())
        .map(|p| match p.split_once('-') {
            Some((a, b)) => {
                (a.parse::<u32>().unwrap()..=b.parse().unwrap()).fold(0, |m, cpu| m | 1u64 << cpu)
            }
            None => 1u64 << p.parse::<u32>().unwrap(),
        })
        .fold(0, |m, x| m | x)
}

/// A `kB` field of `/proc/PID/status`.
fn status_kb(status: &str, field: &str) -> u64 {
    status
        .lines()
        .find_map(|l| l.strip_prefix(&format!("{field}:")))
        .and_then(|v| v.split_whitespace().next()?.parse().ok())
        .unwrap_or_else(|| panic!("no {field} in {status}"))
}

#[test]
fn enable_now_starts_all_four_ready_real_time_locked_answering_and_sandboxed() {
    let _one = support::exclusive();
    let c = up("enable");

    // READY=1 comes from the first health frame, which a loop publishes one health period
    // after it starts: no unit can be active sooner after its process started. systemd stamps
    // the start when it records the forked PID, which a loaded host delays by milliseconds
    // after the child began (98.7 ms was seen with three busy processes on two cores), so
    // 20 ms of that are allowed; a READY sent at start-up would be active within a few ms.
    let config = shared::Config::load(&c.root().join("etc/bilateral/bilateral.toml")).unwrap();
    let health_us = (config.runtime.health_period_s * 1e6) as u64;
    for s in SERVICES {
        let started: u64 = c
            .show(&unit(s), "ExecMainStartTimestampMonotonic")
            .parse()
            .unwrap();
        let active: u64 = c
            .show(&unit(s), "ActiveEnterTimestampMonotonic")
            .parse()
            .unwrap();
        assert!(
            active + 20_000 >= started + health_us,
            "{s} was active {} us after its process started, before its first health frame",
            active.saturating_sub(started)
        );
    }

    // Scheduling, CPUs and locked memory, as the kernel reports them.
    for s in SERVICES {
        let pid = main_pid(&c, s).to_string();
        let chrt = c.check(&["chrt", "-p", &pid]);
        match unit_setting(&c, s, "CPUSchedulingPriority") {
            Some(priority) => {
                assert!(
                    chrt.contains("policy: SCHED_FIFO")
                        && chrt.contains(&format!("priority: {priority}\n")),
                    "{s}: {chrt}"
                );
                let status = c.check(&["cat", &format!("/proc/{pid}/status")]);
                assert!(
                    status_kb(&status, "VmLck") > 0,
                    "{s}: no memory locked\n{status}"
                );
            }
            None => assert!(chrt.contains("policy: SCHED_OTHER"), "{s}: {chrt}"),
        }
        let cpus = unit_setting(&c, s, "CPUAffinity").expect("every unit names its CPUs");
        let taskset = c.check(&["taskset", "-p", &pid]);
        assert_eq!(
            taskset.trim().rsplit(' ').next(),
            Some(format!("{:x}", cpu_mask(&cpus)).as_str()),
            "{s}: CPUAffinity={cpus} but {taskset}"
        );
    }

    // The operator's commands answer as the bilateral user.
    let status = bilateral(&c, &["status"]);
    assert!(status.success(), "bilateral status: {status}");
    for s in SERVICES {
        assert!(
            status.stdout.lines().any(|l| l.starts_with(s)),
            "{s} missing from bilateral status:\n{status}"
        );
    }
    let show = bilateral(&c, &["model", "show"]);
    assert!(
        show.success() && show.stdout.contains(&format!("{MODELS}/model2.onnx")),
        "bilateral model show: {show}"
    );

    // The logger writes its episodes under /var/lib/bilateral ...
    start_episode(&c, "bring-up");
    std::thread::sleep(Duration::from_secs(1));
    stop_episode(&c);
    let path = episode_path(&c, "bring-up");
    let owner = std::os::unix::fs::MetadataExt::uid(&std::fs::metadata(&path).unwrap());
    let passwd = std::fs::read_to_string(c.root().join("etc/passwd")).unwrap();
    let bilateral_uid = passwd
        .lines()
        .find_map(|l| l.strip_prefix("bilateral:x:"))
        .and_then(|rest| rest.split(':').next()?.parse::<u32>().ok())
        .expect("install.sh created the bilateral user");
    assert_eq!(
        owner,
        bilateral_uid,
        "{} is not the bilateral user's",
        path.display()
    );
    let e = episode(&c, "bring-up");
    assert!(
        e.device_samples.len() >= 500,
        "{} samples",
        e.device_samples.len()
    );

    // ... the only writable place of its sandbox besides iceoryx2's /dev/shm and /tmp.
    let logger = c
        .host_pid(main_pid(&c, "logger"))
        .expect("the logger's host PID");
    for (dir, writable) in [
        ("/var/lib/bilateral/episodes", true),
        ("/dev/shm", true),
        ("/tmp", true),
        ("/opt/bilateral", false),
        ("/etc/bilateral", false),
        ("/usr/local", false),
        ("/var/tmp", false),
        ("/root", false),
    ] {
        let probe = format!("{dir}/.bilateral-write-probe");
        let out = support::nspawn::run_bounded(
            std::process::Command::new("nsenter")
                .args(["--target", &logger.to_string(), "--mount", "--"])
                .args(["sh", "-c", "touch \"$1\" && rm \"$1\"", "sh", &probe]),
            None,
            Duration::from_secs(10),
        )
        .unwrap();
        assert_eq!(
            out.success(),
            writable,
            "{dir} in the logger's sandbox: {out}"
        );
    }

    // The journal holds every service's health lines, and nothing about unlocked memory.
    let journal = c.journal();
    for s in SERVICES {
        let u = unit(s);
        let lines = journal
            .iter()
            .filter(|e| e.sender_unit.as_deref() == Some(u.as_str()))
            .filter(|e| e.message.contains(&format!("{s}: ticks ")))
            .count();
        assert!(lines >= 2, "{lines} health lines of {s} in the journal");
    }
    let unlocked: Vec<&str> = journal
        .iter()
        .filter(|e| e.message.contains("memory not locked"))
        .map(|e| e.message.as_str())
        .collect();
    assert!(unlocked.is_empty(), "{unlocked:?}");
    c.shut_down().unwrap();
}

#[test]
fn control_killed_with_sigkill_is_restarted_after_restart_sec_with_zero_torque_in_between() {
    let _one = support::exclusive();
    let c = up("kill9");
    let device = main_pid(&c, "device");
    let restart_us = unit_seconds_us(&c, "control", "RestartSec");
    start_episode(&c, "kill9");
    std::thread::sleep(Duration::from_secs(1));

    let victim = main_pid(&c, "control");
    let killed_at = monotonic_us();
    signal(&c, victim, "KILL");
    c.wait_for("control restarted", Duration::from_secs(20), |c| {
        let pid = main_pid(c, "control");
        pid != 0 && pid != victim && c.show(&unit("control"), "ActiveState") == "active"
    });
    std::thread::sleep(Duration::from_millis(1500));
    stop_episode(&c);

    assert_eq!(n_restarts(&c, "control"), 1);
    assert_eq!(main_pid(&c, "device"), device, "the device was restarted");
    assert_eq!(n_restarts(&c, "device"), 0);
    let journal = c.journal();
    let exited = systemd_says(
        &journal,
        "control",
        "bilateral-control.service: Main process exited, code=killed, status=9/KILL",
    );
    assert_eq!(exited.len(), 1, "{}", c.journal_text(60));
    let starting: Vec<u64> = systemd_says(&journal, "control", "Starting ")
        .into_iter()
        .filter(|t| *t > exited[0])
        .collect();
    let restarted = *starting.first().expect("a start after the kill");
    assert!(
        restarted - exited[0] >= restart_us * 95 / 100,
        "restarted {} ms after the kill, RestartSec is {} ms",
        (restarted - exited[0]) / 1000,
        restart_us / 1000
    );

    let e = episode(&c, "kill9");
    assert_zero_torque_gap(&e.device_samples, killed_at, restart_us);
    c.shut_down().unwrap();
}

#[test]
fn control_stopped_with_sigstop_is_restarted_by_its_watchdog_and_only_control_is() {
    let _one = support::exclusive();
    let c = up("sigstop");
    let device = main_pid(&c, "device");
    let watchdog_us = unit_seconds_us(&c, "control", "WatchdogSec");
    start_episode(&c, "sigstop");
    std::thread::sleep(Duration::from_secs(1));

    let victim = main_pid(&c, "control");
    let stopped_at = monotonic_us();
    signal(&c, victim, "STOP");
    c.wait_for("control restarted", Duration::from_secs(30), |c| {
        let pid = main_pid(c, "control");
        pid != 0 && pid != victim && c.show(&unit("control"), "ActiveState") == "active"
    });
    std::thread::sleep(Duration::from_millis(1500));
    stop_episode(&c);

    let journal = c.journal();
    let fired = systemd_says(
        &journal,
        "control",
        "bilateral-control.service: Watchdog timeout",
    );
    assert_eq!(fired.len(), 1, "{}", c.journal_text(60));
    // Its last WATCHDOG=1 came at most a few health periods before the stop.
    assert!(
        fired[0] >= stopped_at + watchdog_us / 2,
        "the watchdog fired {} ms after the stop, WatchdogSec is {} ms",
        fired[0].saturating_sub(stopped_at) / 1000,
        watchdog_us / 1000
    );
    assert_eq!(n_restarts(&c, "control"), 1);
    // The device's own loop kept running: same process, its watchdog fed throughout.
    let device_fired = systemd_says(
        &journal,
        "device",
        "bilateral-device.service: Watchdog timeout",
    );
    assert!(device_fired.is_empty(), "{}", c.journal_text(60));
    assert_eq!(main_pid(&c, "device"), device, "the device was restarted");
    assert_eq!(n_restarts(&c, "device"), 0);

    let e = episode(&c, "sigstop");
    assert_zero_torque_gap(&e.device_samples, stopped_at, watchdog_us / 2);
    c.shut_down().unwrap();
}

#[test]
fn control_crashing_past_its_start_limit_fails_for_good_and_the_device_keeps_zero_torque() {
    let _one = support::exclusive();
    let c = up("crashloop");
    let device = main_pid(&c, "device");
    let burst: u32 = unit_setting(&c, "control", "StartLimitBurst")
        .expect("StartLimitBurst")
        .parse()
        .unwrap();
    start_episode(&c, "crashloop");
    std::thread::sleep(Duration::from_secs(1));

    // Kill every control systemd starts, each once it is active, until systemd gives up.
    let mut crashes = 0;
    let mut victim = 0;
    while crashes <= burst + 2 {
        c.wait_for(
            "control active again, or failed",
            Duration::from_secs(20),
            |c| {
                let state = c.show(&unit("control"), "ActiveState");
                let pid = main_pid(c, "control");
                state == "failed" || (state == "active" && pid != 0 && pid != victim)
            },
        );
        if c.show(&unit("control"), "ActiveState") == "failed" {
            break;
        }
        victim = main_pid(&c, "control");
        signal(&c, victim, "KILL");
        crashes += 1;
    }
    let failed_at = monotonic_us();
    // systemd 252 keeps the result of the last failure ("signal") and says why it gave up.
    let journal = c.journal();
    let gave_up = systemd_says(
        &journal,
        "control",
        "bilateral-control.service: Start request repeated too quickly",
    );
    assert_eq!(
        gave_up.len(),
        1,
        "after {crashes} crashes:\n{}",
        c.journal_text(80)
    );
    assert_eq!(c.show(&unit("control"), "ActiveState"), "failed");
    // The first start and `burst - 1` restarts used up the limit of `burst` starts a minute.
    assert_eq!(crashes, burst, "crashes until systemd gave up");

    // For good: nothing restarts it.
    std::thread::sleep(Duration::from_secs(2));
    assert_eq!(c.show(&unit("control"), "ActiveState"), "failed");
    assert_eq!(main_pid(&c, "control"), 0);
    stop_episode(&c);
    assert_eq!(main_pid(&c, "device"), device, "the device was restarted");
    assert_eq!(n_restarts(&c, "device"), 0);

    let e = episode(&c, "crashloop");
    assert_zero_torque_whenever_stale(&e.device_samples);
    let after: Vec<&DeviceSample> = e
        .device_samples
        .iter()
        .filter(|s| stamp_us(s) >= failed_at)
        .collect();
    assert!(
        after.len() >= 1000,
        "{} device ticks recorded after control failed",
        after.len()
    );
    assert!(
        after.iter().all(|s| stale(s)),
        "the device applied a command after control failed for good"
    );
    c.shut_down().unwrap();
}

#[test]
fn stopping_the_target_stops_the_device_last_and_completes_the_open_episode() {
    let _one = support::exclusive();
    let c = up("stop");
    start_episode(&c, "stop");
    std::thread::sleep(Duration::from_secs(1));
    c.check(&["systemctl", "stop", "bilateral.target"]);
    c.wait_for("all four services inactive", Duration::from_secs(60), |c| {
        states(c).iter().all(|s| s == "inactive")
    });

    let journal = c.journal();
    let stopped = |s: &str| {
        *systemd_says(&journal, s, "Stopped ")
            .last()
            .unwrap_or_else(|| panic!("no 'Stopped' of {s}:\n{}", c.journal_text(60)))
    };
    let device_stopping = *systemd_says(&journal, "device", "Stopping ")
        .last()
        .expect("the device was stopped");
    for s in ["control", "inference", "logger"] {
        assert!(
            stopped(s) <= device_stopping,
            "{s} stopped {} ms after the device began to stop",
            (stopped(s) - device_stopping) / 1000
        );
    }
    for s in SERVICES {
        assert_eq!(c.show(&unit(s), "Result"), "success", "{s}");
        assert_eq!(c.show(&unit(s), "ExecMainStatus"), "0", "{s} exit code");
    }

    let path = episode_path(&c, "stop");
    assert!(
        !path.with_extension("mcap.part").exists(),
        "the episode was left open"
    );
    let e = episode(&c, "stop");
    assert_eq!(e.truncated, None);
    assert!(
        e.summary.is_some(),
        "no summary: the episode was not closed"
    );
    assert_eq!(e.lost_total(), Some("0"));
    assert!(e.device_samples.len() >= 500);
    for w in e.device_samples.windows(2) {
        assert_eq!(w[1].header.seq, w[0].header.seq + 1, "a gap in the samples");
    }
    c.shut_down().unwrap();
}

#[test]
fn model_load_through_the_running_units_refuses_model1_and_accepts_a_copy_of_model2() {
    let _one = support::exclusive();
    let c = up("model");
    let model1 = format!("{MODELS}/model1.onnx");
    let model2 = format!("{MODELS}/model2.onnx");
    let copy = format!("{MODELS}/model2-copy.onnx");

    let refused = bilateral(&c, &["model", "load", &model1]);
    assert_eq!(refused.code, Some(1), "{refused}");
    assert!(
        refused.stderr.contains("refused") && refused.stderr.contains("model_kind"),
        "{refused}"
    );
    let show = bilateral(&c, &["model", "show"]);
    assert!(show.stdout.contains(&model2), "{show}");

    let cp = c.exec_as("bilateral", &["cp", &model2, &copy]);
    assert!(cp.success(), "{cp}");
    let loaded = bilateral(&c, &["model", "load", &copy]);
    assert!(
        loaded.success() && loaded.stdout.contains(&format!("loaded {copy}")),
        "{loaded}"
    );
    let show = bilateral(&c, &["model", "show"]);
    assert!(show.stdout.contains(&copy), "{show}");
    for s in SERVICES {
        assert_eq!(n_restarts(&c, s), 0, "{s} restarted");
    }
    c.shut_down().unwrap();
}

#[test]
fn uninstall_purge_leaves_nothing_of_the_project_behind() {
    let _one = support::exclusive();
    let c = up("purge");
    start_episode(&c, "purge");
    std::thread::sleep(Duration::from_millis(500));
    stop_episode(&c);
    let script = std::fs::read(support::nspawn::repo().join("deploy/uninstall.sh")).unwrap();
    let out = c
        .try_exec(
            &["bash", "-s", "--", "--purge"],
            Some(&script),
            Duration::from_secs(120),
        )
        .unwrap();
    assert!(out.success(), "uninstall.sh --purge: {out}");

    // No unit, no process.
    let units = c.check(&[
        "systemctl",
        "list-units",
        "--all",
        "--no-legend",
        "bilateral*",
    ]);
    assert!(units.trim().is_empty(), "units left: {units}");
    // (list-unit-files exits 1 when nothing matches)
    let files = c.exec(&["systemctl", "list-unit-files", "--no-legend", "bilateral*"]);
    assert!(files.stdout.trim().is_empty(), "unit files left: {files}");
    let running: Vec<String> = c
        .host_pids()
        .into_iter()
        .filter_map(|p| std::fs::read_to_string(format!("/proc/{p}/comm")).ok())
        .filter(|comm| comm.starts_with("bilateral"))
        .collect();
    assert!(running.is_empty(), "still running: {running:?}");

    // No file: everything written since the clean root file system, minus the system's own
    // bookkeeping, names nothing of the project.
    let mut left = Vec::new();
    let changes = c.changes();
    let mut stack = vec![changes.clone()];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).unwrap().flatten() {
            let path = e.path();
            if path.to_string_lossy().contains("bilateral") {
                left.push(path.strip_prefix(&changes).unwrap().display().to_string());
            }
            if e.file_type().unwrap().is_dir() {
                stack.push(path);
            }
        }
    }
    assert!(left.is_empty(), "files left: {left:?}");
    for db in ["passwd", "group", "shadow", "gshadow"] {
        let text = std::fs::read_to_string(c.root().join("etc").join(db)).unwrap();
        assert!(
            !text.lines().any(|l| l.starts_with("bilateral:")),
            "/etc/{db} still has the bilateral user"
        );
    }
    // Nor anything in the container's own /dev/shm and /tmp (not in the overlay).
    let shm = c.check(&["sh", "-c", "ls -A /dev/shm /tmp"]);
    assert!(
        !shm.contains("bilateral") && !shm.contains("iceoryx2"),
        "shared memory left:\n{shm}"
    );
    c.shut_down().unwrap();
}

#[test]
fn a_container_whose_test_panics_leaves_nothing_running_or_mounted() {
    let _one = support::exclusive();
    let seen = std::sync::Arc::new(std::sync::Mutex::new(None));
    let record = std::sync::Arc::clone(&seen);
    let outcome = std::thread::spawn(move || {
        let c = Container::boot("panic");
        let pids = c.host_pids();
        *record.lock().unwrap() = Some((c.nspawn_pid().unwrap(), pids, c.root().to_path_buf()));
        panic!("a failing test");
    })
    .join();
    assert!(outcome.is_err(), "the test thread was meant to panic");
    let (nspawn, pids, root) = seen.lock().unwrap().take().expect("the container booted");
    assert!(pids.len() > 1, "the container's processes: {pids:?}");
    for pid in pids.iter().chain([&nspawn]) {
        assert!(
            !std::path::Path::new(&format!("/proc/{pid}")).exists(),
            "process {pid} still runs"
        );
    }
    let mounts = std::fs::read_to_string("/proc/self/mountinfo").unwrap();
    assert!(
        !mounts.contains(&root.display().to_string()),
        "{} still mounted",
        root.display()
    );
    let run = root.parent().unwrap();
    assert!(!run.exists(), "{} left", run.display());
    let name = run.file_name().unwrap().to_string_lossy().into_owned();
    for hierarchy in ["", "unified/", "systemd/"] {
        let group = format!("/sys/fs/cgroup/{hierarchy}bilateral-nspawn-{name}");
        assert!(!std::path::Path::new(&group).exists(), "{group} left");
    }
}
