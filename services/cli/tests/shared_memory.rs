//! A deployment's shared memory and its users: a finished run leaves no file of its prefix in
//! /dev/shm that others can write (nothing at all, in fact), and a command run as another user
//! than the deployment's is refused with an error naming the user to run as.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn bilateral(prefix: &str) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_bilateral"));
    cmd.current_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join("../.."))
        .arg("--prefix")
        .arg(prefix)
        .stdin(Stdio::null());
    cmd
}

fn prefix_files(prefix: &str) -> Vec<(String, u32)> {
    shared::shm::prefix_files(Path::new(shared::shm::SHM_DIR), prefix)
        .into_iter()
        .map(|(name, _, mode)| (name, mode))
        .collect()
}

#[test]
fn a_finished_run_leaves_nothing_of_its_prefix_in_dev_shm() {
    let prefix = format!("shmclean{}_", std::process::id());
    let dir = tempfile::tempdir().unwrap();
    let out = bilateral(&prefix)
        .args(["up", "--seconds", "1", "--out"])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "up: {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    let left = prefix_files(&prefix);
    let writable: Vec<_> = left.iter().filter(|(_, mode)| mode & 0o002 != 0).collect();
    assert!(
        writable.is_empty(),
        "world-writable files left: {writable:?}"
    );
    assert!(left.is_empty(), "files left: {left:?}");
    // A short command against nothing leaves nothing either.
    let status = bilateral(&prefix)
        .args(["status", "--wait", "0.1"])
        .output()
        .unwrap();
    assert_eq!(status.status.code(), Some(1));
    assert!(
        prefix_files(&prefix).is_empty(),
        "{:?}",
        prefix_files(&prefix)
    );
}

#[test]
fn another_user_is_told_whose_deployment_it_is() {
    let me = shared::shm::current_uid();
    if me != 0 || !Path::new("/usr/bin/setpriv").exists() {
        // The check needs to switch user; CI runs as root with util-linux.
        eprintln!("skipped: needs root and setpriv (running as uid {me})");
        return;
    }
    let prefix = format!("shmuser{}_", std::process::id());
    let dir = tempfile::tempdir().unwrap();
    let mut up = bilateral(&prefix)
        .args(["up", "--seconds", "20", "--out"])
        .arg(dir.path())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let started = Instant::now();
    let ready = loop {
        let s = bilateral(&prefix)
            .args(["status", "--wait", "0.3"])
            .output()
            .unwrap();
        if s.status.success() {
            break true;
        }
        if started.elapsed() > Duration::from_secs(15) {
            break false;
        }
    };
    // The deployment's files belong to root; `nobody` (65534) asks for its status.
    let nobody = Command::new("/usr/bin/setpriv")
        .args(["--reuid=65534", "--regid=65534", "--clear-groups"])
        .arg(env!("CARGO_BIN_EXE_bilateral"))
        .args(["--prefix", &prefix, "status"])
        .current_dir("/")
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let _ = nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(up.id() as i32),
        nix::sys::signal::Signal::SIGTERM,
    );
    let _ = up.wait();
    assert!(ready, "the deployment did not come up");
    let stderr = String::from_utf8_lossy(&nobody.stderr);
    assert_eq!(nobody.status.code(), Some(3), "{stderr}");
    assert!(stderr.contains("belongs to user root (uid 0)"), "{stderr}");
    assert!(stderr.contains("sudo -u root"), "{stderr}");
}
