//! `bilateral doctor`'s verdicts on faked system descriptions: a root directory with the files
//! the doctor reads (`/proc`, `/sys`, `/dev`), a fit lab PC and an unfit laptop, and the exit
//! code of the command on each. Nothing here reads or changes the real kernel's settings.

use cli::doctor::{judge, Facts, Level};
use shared::witness::{Record, Tick};
use std::path::Path;
use std::process::Command;

fn write(root: &Path, path: &str, text: &str) {
    let p = root.join(path);
    std::fs::create_dir_all(p.parent().unwrap()).unwrap();
    std::fs::write(p, text).unwrap();
}

const LIMITS_FIT: &str = "Limit                     Soft Limit           Hard Limit           Units\nMax locked memory         unlimited            unlimited            bytes\nMax realtime priority     99                   99\n";
const LIMITS_UNFIT: &str = "Limit                     Soft Limit           Hard Limit           Units\nMax locked memory         8388608              8388608              bytes\nMax realtime priority     0                    0\n";

/// A lab PC: PREEMPT_RT, CPU 1 isolated, performance governor, the user may lock memory and
/// take FIFO priorities, the ONNX Runtime library present.
fn fit(root: &Path) -> shared::Config {
    write(root, "sys/kernel/realtime", "1\n");
    write(
        root,
        "proc/version",
        "Linux version 6.1.0-27-rt-amd64 #1 SMP PREEMPT_RT Debian 6.1.115-1\n",
    );
    write(
        root,
        "proc/cmdline",
        "root=/dev/sda1 isolcpus=1 nohz_full=1\n",
    );
    write(root, "sys/devices/system/cpu/isolated", "1\n");
    for cpu in ["cpu0", "cpu1"] {
        write(
            root,
            &format!("sys/devices/system/cpu/{cpu}/cpufreq/scaling_governor"),
            "performance\n",
        );
    }
    write(
        root,
        "proc/self/status",
        "Name:\tbilateral\nUid:\t998\t998\t998\t998\nCapEff:\t0000000000804000\n",
    );
    write(root, "proc/self/limits", LIMITS_FIT);
    write(root, "dev/cpu_dma_latency", "");
    write(root, "opt/onnxruntime/libonnxruntime.so", "");
    std::fs::create_dir_all(root.join("dev/shm")).unwrap();
    let mut config = shared::Config::default();
    config.runtime.realtime_priority = 80;
    config.inference.onnxruntime_library = root
        .join("opt/onnxruntime/libonnxruntime.so")
        .display()
        .to_string();
    config
}

/// A laptop: a desktop kernel, no isolation, powersave, an ordinary user without limits,
/// no ONNX Runtime, the Touch backend configured without its library.
fn unfit(root: &Path) -> shared::Config {
    write(
        root,
        "proc/version",
        "Linux version 6.8.0-45-generic #45-Ubuntu SMP PREEMPT_DYNAMIC\n",
    );
    write(root, "proc/cmdline", "root=/dev/nvme0n1p2 quiet splash\n");
    write(root, "sys/devices/system/cpu/isolated", "\n");
    write(
        root,
        "sys/devices/system/cpu/cpu0/cpufreq/scaling_governor",
        "powersave\n",
    );
    write(
        root,
        "proc/self/status",
        "Name:\tbilateral\nUid:\t1000\t1000\t1000\t1000\nCapEff:\t0000000000000000\n",
    );
    write(root, "proc/self/limits", LIMITS_UNFIT);
    let mut config = shared::Config::default();
    config.runtime.realtime_priority = 80;
    config.inference.onnxruntime_library =
        root.join("nowhere/libonnxruntime.so").display().to_string();
    config.device.backend = shared::config::DeviceBackend::Touch;
    config.device.touch.library = "/opt/openhaptics/lib/libHD.so".into();
    config
}

fn level(checks: &[cli::doctor::Check], name: &str) -> Level {
    checks
        .iter()
        .find(|c| c.name == name)
        .unwrap_or_else(|| panic!("no check {name}"))
        .level
}

/// A witness record of 1000 ticks, `late` of them 500 us late.
fn witness(late: usize) -> Record {
    Record {
        period_ns: 1_000_000,
        ticks: (0..1000u64)
            .map(|k| {
                let deadline = 1_000_000 * (k + 1);
                let lateness = if (k as usize) < late { 500_000 } else { 20_000 };
                Tick {
                    deadline_ns: deadline,
                    wake_ns: deadline + lateness,
                }
            })
            .collect(),
        granted: "FIFO 80 on CPU 1".into(),
    }
}

#[test]
fn a_fit_lab_pc_passes_every_check() {
    let dir = tempfile::tempdir().unwrap();
    let config = fit(dir.path());
    let facts = Facts::gather(dir.path(), &config, false);
    let checks = judge(&facts, &config, Some(&witness(0)));
    let report = cli::doctor::report(&checks);
    println!("{report}");
    for c in &checks {
        assert_eq!(c.level, Level::Pass, "{}: {}", c.name, c.finding);
    }
    assert!(report.contains("PREEMPT_RT"), "{report}");
    assert!(report.contains("isolated 1, nohz_full 1"), "{report}");
    assert!(
        checks.iter().all(|c| c.name != "Touch library"),
        "no Touch check for the simulator"
    );
}

#[test]
fn an_unfit_laptop_fails_on_permissions_and_libraries_and_warns_on_tuning() {
    let dir = tempfile::tempdir().unwrap();
    let config = unfit(dir.path());
    let facts = Facts::gather(dir.path(), &config, false);
    let checks = judge(&facts, &config, Some(&witness(20)));
    let report = cli::doctor::report(&checks);
    println!("{report}");
    assert_eq!(level(&checks, "kernel preemption"), Level::Warn);
    assert!(report.contains("PREEMPT_DYNAMIC (not PREEMPT_RT)"));
    assert_eq!(level(&checks, "real-time priority"), Level::Fail);
    assert_eq!(level(&checks, "memory locking"), Level::Fail);
    assert_eq!(level(&checks, "isolated CPUs"), Level::Warn);
    assert_eq!(level(&checks, "CPU frequency governor"), Level::Warn);
    assert_eq!(level(&checks, "/dev/cpu_dma_latency"), Level::Warn);
    assert_eq!(level(&checks, "timing witness"), Level::Fail);
    assert_eq!(level(&checks, "ONNX Runtime library"), Level::Fail);
    assert_eq!(level(&checks, "Touch library"), Level::Fail);
    // Every warning and failure says how to fix it.
    for c in checks.iter().filter(|c| c.level != Level::Pass) {
        assert!(
            c.fix.is_some() || c.name == "timing witness",
            "{} has no fix",
            c.name
        );
    }
    assert!(report.contains("cpupower frequency-set -g performance"));
    assert!(report.contains("libHD.so"));
}

#[test]
fn without_a_real_time_request_missing_permissions_only_warn() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = unfit(dir.path());
    config.runtime.realtime_priority = 0;
    let facts = Facts::gather(dir.path(), &config, false);
    let checks = judge(&facts, &config, None);
    assert_eq!(level(&checks, "real-time priority"), Level::Warn);
    assert_eq!(level(&checks, "memory locking"), Level::Warn);
    assert_eq!(level(&checks, "timing witness"), Level::Warn);
}

#[test]
fn the_witness_verdict_follows_the_share_of_late_deadlines() {
    let dir = tempfile::tempdir().unwrap();
    let config = fit(dir.path());
    let facts = Facts::gather(dir.path(), &config, false);
    let at = |late| {
        level(
            &judge(&facts, &config, Some(&witness(late))),
            "timing witness",
        )
    };
    assert_eq!(at(0), Level::Pass);
    assert_eq!(at(5), Level::Warn);
    assert_eq!(at(11), Level::Fail);
}

#[test]
fn the_exit_code_says_whether_the_pc_is_fit() {
    for (build, expected) in [(fit as fn(&Path) -> shared::Config, 0), (unfit, 1)] {
        let dir = tempfile::tempdir().unwrap();
        let config = build(dir.path());
        let file = dir.path().join("bilateral.toml");
        std::fs::write(&file, config.to_toml()).unwrap();
        let out = Command::new(env!("CARGO_BIN_EXE_bilateral"))
            .arg("--config")
            .arg(&file)
            .args(["doctor", "--witness-seconds", "0", "--root"])
            .arg(dir.path())
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert_eq!(
            out.status.code(),
            Some(expected),
            "{stdout}{}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(stdout.contains("ONNX Runtime library"), "{stdout}");
    }
}
