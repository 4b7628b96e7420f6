//! `bilateral identify` as a process with its device, on the Touch backend through the stand-in
//! library (`libhd_standin.so`, simulating the arms of a seed drawn apart from the nominal
//! model): the fragment it writes loads as a config and is within 5 % of the stand-in's truth
//! (10 % for Coulomb friction) for every joint of both arms, the figure and `--verify`'s table
//! are there; a device error in the middle stops it with a message naming the error and
//! nothing written; an excitation leaving the envelope is refused before anything starts. The
//! loop runs at the test bench's real-time priority, as the deployment's does; waits are on
//! the process's exit, with generous bounds.

use identify::sim::{draw_arms, truth, Spreads};
use shared::config::{ArmRole, Config};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// One process test at a time: each runs a 1 kHz device and loop on 2 cores.
static EXCLUSIVE: Mutex<()> = Mutex::new(());

/// The built stand-in: `target/<profile>/libhd_standin.so`, beside this test's `deps/`.
fn standin_path() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let deps = exe.parent().unwrap();
    [
        deps.parent().unwrap().join("libhd_standin.so"),
        deps.join("libhd_standin.so"),
    ]
    .into_iter()
    .find(|p| p.is_file())
    .expect("libhd_standin.so is built with the workspace (cargo build --release -p bilateral-hd-standin)")
}

/// A config on the stand-in whose simulated arms are seed `seed`'s, at the bench's priority,
/// plus `extra` TOML; written into `dir`.
fn standin_config(dir: &Path, seed: u64, extra: &str) -> (PathBuf, Config) {
    let drawn = draw_arms(&Config::default().simulator, &Spreads::HARD, seed);
    let arms = cli::identify::arms_toml(&drawn, "drawn arms").unwrap();
    let text = format!(
        "{arms}\n[device]\nbackend = \"touch\"\n\n[device.touch]\nlibrary = {:?}\n\n[runtime]\nrealtime_priority = 40\n{extra}",
        standin_path().display().to_string()
    );
    let path = dir.join("lab.toml");
    std::fs::write(&path, text).unwrap();
    let config = Config::load(&path).unwrap();
    (path, config)
}

/// Runs `bilateral --prefix P --config CONFIG ARGS` with `env`, waits at most `timeout`;
/// exit code, stdout, stderr.
fn bilateral(
    dir: &Path,
    test: &str,
    config: &Path,
    args: &[&str],
    env: &[(&str, &str)],
    timeout: Duration,
) -> (i32, String, String) {
    let prefix = format!("id{}_{test}_", std::process::id());
    let (out, err) = (dir.join("stdout"), dir.join("stderr"));
    let mut child: Child = Command::new(env!("CARGO_BIN_EXE_bilateral"))
        .arg("--prefix")
        .arg(&prefix)
        .arg("--config")
        .arg(config)
        .args(args)
        .envs(env.iter().copied())
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(&out).unwrap())
        .stderr(std::fs::File::create(&err).unwrap())
        .spawn()
        .expect("bilateral starts");
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if start.elapsed() > timeout {
            let _ = child.kill();
            let _ = child.wait();
            panic!(
                "bilateral identify did not end within {timeout:?}\nstdout:\n{}\nstderr:\n{}",
                std::fs::read_to_string(&out).unwrap_or_default(),
                std::fs::read_to_string(&err).unwrap_or_default()
            );
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    shared::ipc::remove_prefix_files(&prefix);
    (
        status.code().expect("exited"),
        std::fs::read_to_string(&out).unwrap(),
        std::fs::read_to_string(&err).unwrap(),
    )
}

/// The RMS values (mN·m) of the `--verify` table row named `row` for `arm`: (old, new), each
/// over the three joints.
fn verify_row(stdout: &str, arm: &str, row: &str) -> (f64, f64) {
    let section = stdout
        .split(&format!("{arm} arm in free air"))
        .nth(1)
        .unwrap_or_else(|| panic!("no --verify table for the {arm}:\n{stdout}"));
    let line = section
        .lines()
        .find(|l| l.starts_with(&format!("| {row} |")))
        .unwrap_or_else(|| panic!("no row {row}:\n{section}"));
    let cells: Vec<&str> = line.split('|').map(str::trim).collect();
    let total = |cell: &str| {
        let rms: Vec<f64> = cell
            .split(", ")
            .map(|v| v.split(' ').next().unwrap().parse::<f64>().unwrap())
            .collect();
        (rms.iter().map(|x| x * x).sum::<f64>() / rms.len() as f64).sqrt()
    };
    (total(cells[2]), total(cells[3]))
}

#[test]
fn identify_through_the_device_process_on_the_touch_standin_finds_the_drawn_arms() {
    let _one = EXCLUSIVE.lock().unwrap_or_else(|p| p.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let (config_path, config) = standin_config(dir.path(), 3, "");
    let out = dir.path().join("identified.toml");
    let (code, stdout, stderr) = bilateral(
        dir.path(),
        "standin",
        &config_path,
        &["identify", "--verify", "--out", out.to_str().unwrap()],
        &[("HD_STANDIN_CONFIG", config_path.to_str().unwrap())],
        Duration::from_secs(300),
    );
    println!("{stdout}");
    assert_eq!(code, 0, "stdout:\n{stdout}\nstderr:\n{stderr}");
    let fragment = Config::load(&out).expect("the fragment loads as a config");
    let s = &config.simulator;
    for arm in ArmRole::BOTH {
        let plant = match arm {
            ArmRole::Master => &s.master,
            ArmRole::Slave => &s.slave,
        };
        let t = truth(plant, &s.kinematics, &config.identify.pose_rad);
        let got = fragment.control.nominal(arm);
        assert!(!fragment.control.arm_table(arm).is_empty());
        for j in 0..3 {
            let at = format!("{} joint {}", arm.name(), j + 1);
            let rel = |a: f64, b: f64| ((a - b) / b).abs();
            let checks = [
                ("inertia", got.inertia_kg_m2[j], t.inertia_kg_m2[j], 0.05),
                (
                    "viscous",
                    got.viscous_nms_per_rad[j],
                    t.viscous_nms_per_rad[j],
                    0.05,
                ),
                ("Coulomb", got.coulomb_nm[j], t.coulomb_nm[j], 0.10),
            ];
            for (what, g, truth, bound) in checks {
                assert!(rel(g, truth) < bound, "{at}: {what} {g} vs truth {truth}");
            }
            if j > 0 {
                let (g, tg) = (got.gravity_nm[j], t.gravity_nm[j]);
                assert!(rel(g, tg) < 0.05, "{at}: gravity {g} vs truth {tg}");
            }
        }
        // In free air, the identified model estimates less force than the nominal one.
        for row in ["reaction force observer", "disturbance observer residual"] {
            let (old, new) = verify_row(&stdout, arm.name(), row);
            assert!(new < old, "{} {row}: {old} -> {new} mN·m", arm.name());
        }
    }
    for ext in ["png", "log"] {
        let f = out.with_extension(ext);
        assert!(
            std::fs::metadata(&f).is_ok_and(|m| m.len() > 0),
            "{} missing",
            f.display()
        );
    }
    assert!(stdout.contains("actuation delay"), "{stdout}");
}

#[test]
fn a_device_error_during_identification_stops_it_and_writes_nothing() {
    let _one = EXCLUSIVE.lock().unwrap_or_else(|p| p.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let (config_path, _) = standin_config(dir.path(), 1, "");
    let out = dir.path().join("identified.toml");
    // The motors overheat 4 s into the stand-in's scheduler: during the excitation.
    let (code, stdout, stderr) = bilateral(
        dir.path(),
        "fault",
        &config_path,
        &["identify", "--out", out.to_str().unwrap()],
        &[
            ("HD_STANDIN_CONFIG", config_path.to_str().unwrap()),
            ("HD_STANDIN_FAULT", "4000:0x0200"),
        ],
        Duration::from_secs(120),
    );
    assert_eq!(code, 1, "stdout:\n{stdout}\nstderr:\n{stderr}");
    assert!(
        stderr.contains("stopped, nothing written")
            && stderr.contains("device reported an error")
            && stderr.contains("HD_WARM_MOTORS"),
        "{stderr}"
    );
    for ext in ["toml", "png", "log"] {
        assert!(
            !out.with_extension(ext).exists(),
            "{ext} written after a device error"
        );
    }
}

#[test]
fn an_excitation_leaving_the_envelope_is_refused_before_anything_moves() {
    let _one = EXCLUSIVE.lock().unwrap_or_else(|p| p.into_inner());
    let dir = tempfile::tempdir().unwrap();
    // Joint 2's sweeps would take the slave's pencil 2 cm under the envelope's floor.
    let (config_path, _) = standin_config(
        dir.path(),
        1,
        "\n[identify]\namplitude_rad = [0.3, 0.45, 0.3]\n",
    );
    let out = dir.path().join("identified.toml");
    let (code, stdout, stderr) = bilateral(
        dir.path(),
        "envelope",
        &config_path,
        &["identify", "--out", out.to_str().unwrap()],
        &[("HD_STANDIN_CONFIG", config_path.to_str().unwrap())],
        Duration::from_secs(60),
    );
    assert_eq!(code, 2, "stdout:\n{stdout}\nstderr:\n{stderr}");
    assert!(
        stderr.contains("refused, nothing moved and nothing written")
            && stderr.contains("`identify.amplitude_rad[1]`")
            && stderr.contains("identify.tip_min_m[2]"),
        "{stderr}"
    );
    assert!(
        !stdout.contains("let go of the master"),
        "the device was started: {stdout}"
    );
    for ext in ["toml", "png", "log"] {
        assert!(!out.with_extension(ext).exists());
    }
}
