//! The systemd deployment: every unit in `deploy/systemd/`, installed by `deploy/install.sh`
//! into a staging directory, passes `systemd-analyze verify` without a warning, and says what
//! the deployment's topology says (`rig::topology::Topology::deployment`); a service under
//! `Type=notify` sends READY=1 and then feeds its watchdog (WATCHDOG=1) to the socket in
//! `$NOTIFY_SOCKET`, and stops feeding it while its loop is stopped.

mod support;

use nix::sys::signal::Signal;
use rig::process::Service;
use std::os::unix::net::UnixDatagram;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};
use support::Bench;

fn repo() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
}

/// `deploy/install.sh` into a new staging directory (`DESTDIR`: the files only).
fn staged_install() -> tempfile::TempDir {
    let stage = tempfile::tempdir().unwrap();
    let out = Command::new("bash")
        .arg(repo().join("deploy/install.sh"))
        .env("DESTDIR", stage.path())
        .output()
        .expect("bash runs");
    assert!(
        out.status.success(),
        "install.sh failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    stage
}

#[test]
fn installed_units_pass_systemd_analyze_verify() {
    let stage = staged_install();
    let units = stage.path().join("etc/systemd/system");
    let bin = stage.path().join("opt/bilateral/bin");
    assert!(bin.join("bilateral-control").is_file());
    assert!(stage.path().join("etc/bilateral/bilateral.toml").is_file());
    // The units name /opt/bilateral/bin; verify them against the staged binaries.
    let mut files = Vec::new();
    for e in std::fs::read_dir(&units).unwrap() {
        let path = e.unwrap().path();
        let text = std::fs::read_to_string(&path).unwrap();
        std::fs::write(
            &path,
            text.replace("/opt/bilateral/bin", &bin.display().to_string()),
        )
        .unwrap();
        files.push(path);
    }
    assert_eq!(files.len(), 7, "six services and the target");
    let verify = Command::new("systemd-analyze")
        .arg("verify")
        .args(&files)
        .output()
        .expect("systemd-analyze is installed (.ci/run installs systemd)");
    let stderr = String::from_utf8_lossy(&verify.stderr);
    assert!(
        verify.status.success() && stderr.trim().is_empty(),
        "systemd-analyze verify:\n{stderr}"
    );
    // The staged config loads.
    let config = stage.path().join("etc/bilateral/bilateral.toml");
    let c = shared::Config::load(&config).unwrap();
    assert_eq!(c.inference.model, "/var/lib/bilateral/models/model2.onnx");
}

/// Every unit in `deploy/systemd/` is one node of the deployment's topology
/// (`rig::topology::Topology::deployment`) and says what the topology and the installed
/// configuration say: its binary, SCHED_FIFO at `runtime.realtime_priority` on its loop's CPU
/// or normal scheduling at its nice off the device's CPU, its watchdog, and `After=` the units
/// of exactly the nodes it waits on.
#[test]
fn every_unit_agrees_with_the_deployments_topology() {
    use rig::topology::{Scheduling, Topology};
    let stage = staged_install();
    let config = shared::Config::load(&stage.path().join("etc/bilateral/bilateral.toml")).unwrap();
    let rt = &config.runtime;
    let topology = Topology::deployment();
    let unit_of = |service: Service| format!("{}.service", service.binary());
    let mut files: Vec<String> = std::fs::read_dir(repo().join("deploy/systemd"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".service"))
        .collect();
    files.sort();
    let mut expected: Vec<String> = topology.nodes.iter().map(|n| unit_of(n.service)).collect();
    expected.sort();
    assert_eq!(files, expected, "the units and the deployment's nodes");
    for node in &topology.nodes {
        let name = unit_of(node.service);
        let text = std::fs::read_to_string(repo().join("deploy/systemd").join(&name)).unwrap();
        let get = |key: &str| support::unit_value(&text, key);
        let exec = get("ExecStart").unwrap_or_else(|| panic!("{name}: no ExecStart"));
        assert_eq!(
            exec.split_whitespace().next(),
            Some(format!("/opt/bilateral/bin/{}", node.service.binary()).as_str()),
            "{name}: ExecStart"
        );
        match node.service.scheduling() {
            Scheduling::Loop { cpu } => {
                assert_eq!(get("CPUSchedulingPolicy"), Some("fifo"), "{name}");
                assert_eq!(
                    get("CPUSchedulingPriority"),
                    Some(rt.realtime_priority.to_string().as_str()),
                    "{name}: the installed runtime.realtime_priority"
                );
                let want = cpu
                    .of(rt)
                    .unwrap_or_else(|| panic!("the installed {} is set", cpu.key()));
                assert_eq!(
                    get("CPUAffinity"),
                    Some(want.to_string().as_str()),
                    "{name}: the installed {}",
                    cpu.key()
                );
            }
            Scheduling::Normal { nice } => {
                assert_eq!(get("CPUSchedulingPolicy"), None, "{name}: not real time");
                assert_eq!(
                    get("Nice").map_or(0, |n| n.parse::<i8>().unwrap()),
                    nice,
                    "{name}: Nice"
                );
                assert_ne!(
                    get("CPUAffinity").and_then(|c| c.parse::<usize>().ok()),
                    rt.device_cpu,
                    "{name}: never on the device's CPU"
                );
            }
        }
        assert_eq!(
            get("WatchdogSec"),
            Some(node.service.watchdog().as_secs().to_string().as_str()),
            "{name}: WatchdogSec"
        );
        let mut after: Vec<&str> = get("After")
            .unwrap_or("")
            .split_whitespace()
            .filter(|u| u.starts_with("bilateral-"))
            .collect();
        after.sort();
        let mut waits: Vec<String> = topology
            .dependencies(node)
            .iter()
            .map(|d| unit_of(topology.node(d).unwrap().service))
            .collect();
        waits.sort();
        assert_eq!(after, waits, "{name}: After= and the nodes it waits on");
    }
}

/// Messages received on `socket` within `window`.
fn messages(socket: &UnixDatagram, window: Duration) -> Vec<(Instant, String)> {
    messages_until(socket, window, |_| false)
}

/// Messages received on `socket` until `enough` says so of those so far, or `window` ends.
fn messages_until(
    socket: &UnixDatagram,
    window: Duration,
    enough: impl Fn(&[(Instant, String)]) -> bool,
) -> Vec<(Instant, String)> {
    let end = Instant::now() + window;
    let mut out = Vec::new();
    let mut buf = [0u8; 512];
    while Instant::now() < end && !enough(&out) {
        match socket.recv(&mut buf) {
            Ok(n) => out.push((
                Instant::now(),
                String::from_utf8_lossy(&buf[..n]).into_owned(),
            )),
            Err(_) => std::thread::sleep(Duration::from_millis(5)),
        }
    }
    out
}

/// How many of `messages` are `WATCHDOG=1`.
fn watchdogs(messages: &[(Instant, String)]) -> usize {
    messages
        .iter()
        .filter(|(_, m)| m.trim() == "WATCHDOG=1")
        .count()
}

#[test]
fn ready_and_watchdog_reach_the_notify_socket_while_the_loop_runs() {
    let _one = support::exclusive();
    let mut bench = Bench::new("notify");
    let path = bench.dir.path().join("notify.sock");
    let socket = UnixDatagram::bind(&path).unwrap();
    socket.set_nonblocking(true).unwrap();
    let p = path.display().to_string();
    let control = bench.start_with_env(
        Service::Control,
        &["--mode", "teleop"],
        &[("NOTIFY_SOCKET", &p)],
    );
    bench.start(Service::Device, &["--angle", "0"]);
    // Five watchdog messages (half a second of health frames on time), within a generous 10 s:
    // a frame whose window was more than 5 ms late does not feed the watchdog, and a late host
    // (a quiet full run of 20 Dec) made 19 of 20 frames so in the 2 s this test once waited.
    let started = Instant::now();
    let got = messages_until(&socket, Duration::from_secs(10), |m| watchdogs(m) >= 5);
    let texts: Vec<&str> = got.iter().map(|(_, m)| m.trim()).collect();
    assert_eq!(
        texts.first().copied(),
        Some("READY=1"),
        "{texts:?}\n{}",
        bench.log_text()
    );
    assert_eq!(texts.iter().filter(|m| **m == "READY=1").count(), 1);
    let fed = watchdogs(&got);
    println!(
        "{fed} watchdog messages {:.2} s after the start",
        started.elapsed().as_secs_f64()
    );
    assert!(fed >= 5, "{fed} watchdog messages in 10 s: {texts:?}");

    bench.running[control].signal(Signal::SIGSTOP).unwrap();
    let _in_flight = messages(&socket, Duration::from_millis(100));
    let stopped = messages(&socket, Duration::from_millis(600));
    assert!(
        stopped.is_empty(),
        "messages from a stopped process: {stopped:?}"
    );
    bench.running[control].signal(Signal::SIGCONT).unwrap();
    let resumed = messages_until(&socket, Duration::from_secs(10), |m| watchdogs(m) >= 1);
    assert!(
        resumed.iter().any(|(_, m)| m.trim() == "WATCHDOG=1"),
        "no watchdog after SIGCONT: {resumed:?}"
    );
}
