//! `bilateral identify` as a process with its device, on the Touch backend through the stand-in
//! library (`libhd_standin.so`, simulating the arms of a seed drawn apart from the nominal
//! model): the fragment it writes loads as a config and is within 5 % of the stand-in's truth
//! (10 % for Coulomb friction), or within two of the standard errors the fit printed, for every
//! joint of both arms, the figure and `--verify`'s table
//! are there (the identified models estimate less force in free air); teleoperation through
//! the processes (`bilateral up`: device, control, logger) on those arms with the identified
//! models against the nominal one, three runs of each, alternating, judged against the
//! stand-in's truth: the medians of the reaction force observer's error in sustained contact
//! and without contact are smaller, that of the action-reaction error no worse. A device error in the middle stops the identification with a message naming
//! the error and nothing written; an excitation leaving the envelope is refused before anything
//! starts. The loops run at the test bench's real-time priority, as the deployment's do; waits
//! are on the processes' exit, with generous bounds.

use device::sim::operator::Phase;
use harness::metrics::Metrics;
use harness::Tick;
use identify::sim::{draw_arms, truth, Spreads};
use identify::study::TeleopFigures;
use shared::config::{ArmRole, Config};
use shared::frames::SimTruth;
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

/// The standard error (SI) `bilateral identify` printed for `arm`'s `parameter` (the table's
/// label, e.g. "viscous (mN m s/rad)", whose values are in thousandths of SI) at `joint` (1-3).
fn standard_error(stdout: &str, arm: &str, parameter: &str, joint: usize) -> f64 {
    let section = stdout
        .split(&format!("{arm} arm\n"))
        .nth(1)
        .unwrap_or_else(|| panic!("no table for the {arm}:\n{stdout}"));
    let line = section
        .lines()
        .find(|l| l.starts_with(&format!("| {parameter} | {joint} |")))
        .unwrap_or_else(|| panic!("no row {parameter} {joint}:\n{section}"));
    let cells: Vec<&str> = line.split('|').map(str::trim).collect();
    cells[5].parse::<f64>().unwrap() * 1e-3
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
        let pct = |a: [f64; 3], b: [f64; 3], joints: std::ops::Range<usize>| {
            joints
                .map(|j| format!("{:+.2} %", 100.0 * (a[j] - b[j]) / b[j]))
                .collect::<Vec<_>>()
                .join(" ")
        };
        println!(
            "{} against the stand-in's truth: inertia {}, viscous {}, Coulomb {}, gravity (joints 2, 3) {}",
            arm.name(),
            pct(got.inertia_kg_m2, t.inertia_kg_m2, 0..3),
            pct(got.viscous_nms_per_rad, t.viscous_nms_per_rad, 0..3),
            pct(got.coulomb_nm, t.coulomb_nm, 0..3),
            pct(got.gravity_nm, t.gravity_nm, 1..3),
        );
        for j in 0..3 {
            let at = format!("{} joint {}", arm.name(), j + 1);
            let rel = |a: f64, b: f64| ((a - b) / b).abs();
            // Each within its share of the truth, or, where the fit itself is that uncertain,
            // within two of the standard errors it printed (joint 2's viscous friction, under
            // gravity's 90 mN m, is known to about 8 % only).
            let checks = [
                (
                    "inertia",
                    "inertia (1e-3 kg m²)",
                    got.inertia_kg_m2[j],
                    t.inertia_kg_m2[j],
                    0.05,
                ),
                (
                    "viscous",
                    "viscous (mN m s/rad)",
                    got.viscous_nms_per_rad[j],
                    t.viscous_nms_per_rad[j],
                    0.05,
                ),
                (
                    "Coulomb",
                    "Coulomb (mN m)",
                    got.coulomb_nm[j],
                    t.coulomb_nm[j],
                    0.10,
                ),
            ];
            for (what, label, g, truth, bound) in checks {
                let se = standard_error(&stdout, arm.name(), label, j + 1);
                assert!(
                    rel(g, truth) < bound || (g - truth).abs() < 2.0 * se,
                    "{at}: {what} {g} vs truth {truth} (standard error {se})"
                );
            }
            if j > 0 {
                let (g, tg) = (got.gravity_nm[j], t.gravity_nm[j]);
                let se = standard_error(&stdout, arm.name(), "gravity (mN m)", j + 1);
                assert!(
                    rel(g, tg) < 0.05 || (g - tg).abs() < 2.0 * se,
                    "{at}: gravity {g} vs truth {tg} (standard error {se})"
                );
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

    // Teleoperation on the same arms through the processes, nominal and identified.
    let with_fragment = dir.path().join("identified-lab.toml");
    std::fs::write(
        &with_fragment,
        format!(
            "{}\n{}",
            std::fs::read_to_string(&config_path).unwrap(),
            std::fs::read_to_string(&out).unwrap()
        ),
    )
    .unwrap();
    // One run through the processes on this shared 2-core machine now and then comes out far
    // worse than its models (either models; with the device's counts of stale, aged and late
    // ticks many times a quiet run's, not with the phase of the device loop against the
    // stand-in's servo thread: runs with most commands missing the next servo tick came out as
    // good as the others). So PAIRS runs of each, alternating (the order within a pair swapped each time
    // against any drift of the machine's load), compared by their medians, strictly: one bad
    // run on either side cannot decide it, identified models worse in most runs still fail.
    let mut runs: Vec<(&str, Run)> = Vec::new();
    for pair in 0..PAIRS {
        let mut both = [
            ("nominal", config_path.as_path()),
            ("identified", with_fragment.as_path()),
        ];
        if pair % 2 == 1 {
            both.reverse();
        }
        for (models, path) in both {
            // A run the machine disturbed (the device's own counts of ticks without a fresh
            // command, applying an older sample's or woken late, many times a quiet run's) is
            // not judged and run again, as the timing tests do (docs/faults.md): quiet runs
            // here count 2-10, 0-35 and 2-45; disturbed ones 39-55, 163-229 and 196-782.
            let mut attempt = 0;
            let run = loop {
                attempt += 1;
                let name = format!("{models}_{pair}_{attempt}");
                let run = teleoperate(dir.path(), &name, path, &config);
                if !run.disturbed() {
                    break run;
                }
                println!(
                    "{name}: not judged, disturbed ({} stale, {} aged, {} late ticks)",
                    run.stale, run.aged, run.late
                );
                assert!(
                    attempt < DISTURBED_ATTEMPTS,
                    "{name}: the machine disturbed {DISTURBED_ATTEMPTS} runs in a row; never judged"
                );
            };
            runs.push((models, run));
        }
    }
    let of = |models: &str, f: fn(&TeleopFigures) -> f64| {
        median(
            runs.iter()
                .filter(|(m, _)| *m == models)
                .map(|(_, r)| f(&r.figures))
                .collect(),
        )
    };
    let figures = |models: &str| TeleopFigures {
        observer_error_rms_nm: of(models, |f| f.observer_error_rms_nm),
        observer_error_ratio: of(models, |f| f.observer_error_ratio),
        free_residual_rms_nm: of(models, |f| f.free_residual_rms_nm),
        action_reaction_rms_nm: of(models, |f| f.action_reaction_rms_nm),
        action_reaction_ratio: of(models, |f| f.action_reaction_ratio),
        estimated_action_reaction_rms_nm: of(models, |f| f.estimated_action_reaction_rms_nm),
        drawn_m: of(models, |f| f.drawn_m),
    };
    let (nominal, identified) = (figures("nominal"), figures("identified"));
    println!(
        "teleoperation through the processes on the stand-in (demonstration {DEMO_SEED}, {DEMO_ANGLE} deg, {DEMO_SECONDS} s), medians of {PAIRS} runs each, mN m RMS, nominal -> identified: RFOB error in sustained contact {:.2} ({:.1} %) -> {:.2} ({:.1} %); without contact {:.2} -> {:.2}; action-reaction error (true) {:.2} ({:.1} %) -> {:.2} ({:.1} %); the loop's own {:.2} -> {:.2}; drawn {:.1} -> {:.1} mm",
        nominal.observer_error_rms_nm * 1e3,
        100.0 * nominal.observer_error_ratio,
        identified.observer_error_rms_nm * 1e3,
        100.0 * identified.observer_error_ratio,
        nominal.free_residual_rms_nm * 1e3,
        identified.free_residual_rms_nm * 1e3,
        nominal.action_reaction_rms_nm * 1e3,
        100.0 * nominal.action_reaction_ratio,
        identified.action_reaction_rms_nm * 1e3,
        100.0 * identified.action_reaction_ratio,
        nominal.estimated_action_reaction_rms_nm * 1e3,
        identified.estimated_action_reaction_rms_nm * 1e3,
        nominal.drawn_m * 1e3,
        identified.drawn_m * 1e3,
    );
    let all = runs
        .iter()
        .map(|(m, r)| {
            format!(
                "{m}: read {:.0} us after the servo tick, {:.1} % missed the next, {} stale, {} aged, {} late: {:?}",
                r.after_tick_us,
                100.0 * r.missed_next_tick,
                r.stale,
                r.aged,
                r.late,
                r.figures
            )
        })
        .collect::<Vec<_>>()
        .join("\n");
    assert!(
        identified.observer_error_rms_nm < nominal.observer_error_rms_nm,
        "medians {nominal:?} -> {identified:?}; runs:\n{all}"
    );
    assert!(
        identified.free_residual_rms_nm < nominal.free_residual_rms_nm,
        "medians {nominal:?} -> {identified:?}; runs:\n{all}"
    );
    assert!(
        identified.action_reaction_rms_nm <= nominal.action_reaction_rms_nm,
        "medians {nominal:?} -> {identified:?}; runs:\n{all}"
    );
}

/// Teleoperation runs with each set of models.
const PAIRS: usize = 3;

/// How many times one teleoperation run is tried before a machine that disturbs every run
/// fails the test.
const DISTURBED_ATTEMPTS: usize = 3;

/// The median of an odd number of values.
fn median(mut v: Vec<f64>) -> f64 {
    assert!(v.len() % 2 == 1, "{} values", v.len());
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// One teleoperation run: its figures and its timing against the stand-in's servo thread.
#[derive(Debug, Clone, Copy)]
struct Run {
    figures: TeleopFigures,
    /// Median time from the stand-in's servo tick to the device reading its sample (µs).
    after_tick_us: f64,
    /// Share of the ticks whose command reached the device after the next servo tick had
    /// already run (two ticks of delay, not one).
    missed_next_tick: f64,
    /// Ticks the device applied zero torque for want of a fresh command.
    stale: usize,
    /// Ticks it applied the command of an older sample than the tick's own.
    aged: usize,
    /// Ticks it woke more than 200 µs after its deadline.
    late: usize,
}

impl Run {
    /// Whether the machine disturbed the run: the device's own counts well beyond a quiet
    /// run's (see the caller).
    fn disturbed(&self) -> bool {
        self.stale > 25 || self.aged > 100 || self.late > 100
    }
}

/// The demonstration both teleoperation runs perform.
const DEMO_SEED: u64 = 1;
const DEMO_ANGLE: f64 = 30.0;
const DEMO_SECONDS: f64 = 12.0;

/// One teleoperation demonstration through `bilateral up` on the stand-in with `config_path`,
/// recorded by the logger; the observers judged against the stand-in's truth.
fn teleoperate(dir: &Path, name: &str, config_path: &Path, config: &Config) -> Run {
    let episodes = dir.join(format!("episodes-{name}"));
    std::fs::create_dir_all(&episodes).unwrap();
    let truth_file = dir.join(format!("truth-{name}.csv"));
    let ticks = (DEMO_SECONDS * 1000.0) as u64;
    let (code, stdout, stderr) = bilateral(
        dir,
        name,
        config_path,
        &[
            "up",
            "--verbose",
            "--episode",
            name,
            "--ticks",
            &ticks.to_string(),
            "--seconds",
            &(DEMO_SECONDS + 4.0).to_string(),
            "--out",
            episodes.to_str().unwrap(),
        ],
        &[
            ("HD_STANDIN_CONFIG", config_path.to_str().unwrap()),
            ("HD_STANDIN_OPERATOR", &format!("{DEMO_SEED}:{DEMO_ANGLE}")),
            ("HD_STANDIN_TRUTH", truth_file.to_str().unwrap()),
        ],
        Duration::from_secs(60),
    );
    assert_eq!(
        code, 0,
        "up ({name}):
stdout:
{stdout}
stderr:
{stderr}"
    );
    let episode = std::fs::read_dir(&episodes)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|x| x == "mcap"))
        .unwrap_or_else(|| panic!("no episode in {}: {stderr}", episodes.display()));
    let recorded = logger::reader::read_episode(&episode).unwrap();
    let states = recorded.control_states;
    assert!(
        states.len() as u64 > ticks * 9 / 10,
        "{} states",
        states.len()
    );
    let truth = read_truth(&truth_file);
    let mut world = config.clone();
    world.simulator.world.ruler_angle_deg = DEMO_ANGLE;
    let mut metrics = Metrics::new(&world);
    let mut at = 0;
    // How long after the stand-in's servo tick the device read each sample (µs): the phase of
    // the two asynchronous loops, set anew at each start, which decides whether a command
    // catches the next servo tick. Printed to tell a run's timing from its models.
    let mut after_tick_us = Vec::with_capacity(states.len());
    for state in &states {
        // The stand-in's newest tick when the device read this sample.
        while at + 1 < truth.len() && truth[at + 1].0 <= state.header.stamp_ns {
            at += 1;
        }
        let (stamp, phase, t, _) = &truth[at];
        after_tick_us.push(state.header.stamp_ns.saturating_sub(*stamp) as f64 / 1e3);
        metrics.record(&Tick {
            time_s: 0.0,
            sample: Default::default(),
            command: Default::default(),
            state: *state,
            truth: *t,
            phase: *phase,
        });
    }
    // Whether each tick's command reached the device before the next servo tick: the device
    // read sample k at its stamp and got control's answer round_trip_ns later (recorded with
    // sample k + 1); the servo tick after the read takes the torque the device last wrote.
    let samples = &recorded.device_samples;
    let (mut at, mut missed, mut answered) = (0, 0usize, 0usize);
    for (k, next) in samples.iter().skip(1).enumerate() {
        let read = samples[k].header.stamp_ns;
        while at + 1 < truth.len() && truth[at + 1].0 <= read {
            at += 1;
        }
        if next.round_trip_ns == 0 || at + 1 >= truth.len() || truth[at].0 > read {
            continue;
        }
        answered += 1;
        if read + next.round_trip_ns > truth[at + 1].0 {
            missed += 1;
        }
    }
    assert!(
        answered as u64 > ticks * 9 / 10,
        "{answered} answered device samples"
    );
    let missed_next_tick = missed as f64 / answered as f64;
    // The device's own record of what reached the motors: ticks with zero torque for want of
    // a fresh command, ticks applying an older sample's command, and ticks woken late.
    let stale = samples
        .iter()
        .filter(|s| s.command_age_ticks == shared::frames::NO_COMMAND)
        .count();
    let aged = samples
        .iter()
        .filter(|s| s.command_age_ticks != shared::frames::NO_COMMAND && s.command_age_ticks > 0)
        .count();
    let late = samples
        .iter()
        .filter(|s| s.wake_lateness_ns > 200_000)
        .count();
    after_tick_us.sort_by(f64::total_cmp);
    let pct = |q: f64| after_tick_us[((after_tick_us.len() - 1) as f64 * q) as usize];
    let drawn = truth.last().map_or(0.0, |t| t.3);
    let figures = TeleopFigures::of(&metrics.report(DEMO_SEED, DEMO_SECONDS, drawn, None));
    println!(
        "teleoperation ({name}): the device read its samples {:.0} us after the stand-in's servo tick (median; 10-90 %: {:.0}-{:.0} us), {:.1} % of the commands missed the next servo tick; of {} ticks {stale} without a fresh command, {aged} applying an older sample's, {late} woken more than 200 us late; mN m RMS: RFOB error in sustained contact {:.2}, without contact {:.2}, action-reaction error (true) {:.2}, the loop's own {:.2}",
        pct(0.5),
        pct(0.1),
        pct(0.9),
        100.0 * missed_next_tick,
        samples.len(),
        figures.observer_error_rms_nm * 1e3,
        figures.free_residual_rms_nm * 1e3,
        figures.action_reaction_rms_nm * 1e3,
        figures.estimated_action_reaction_rms_nm * 1e3,
    );
    Run {
        figures,
        after_tick_us: pct(0.5),
        missed_next_tick,
        stale,
        aged,
        late,
    }
}

/// The stand-in's truth file: (stamp, phase, truth, length drawn) per servo tick.
fn read_truth(path: &Path) -> Vec<(u64, Phase, SimTruth, f64)> {
    let text = std::fs::read_to_string(path).unwrap();
    text.lines()
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            let phase = match v[1] as u32 {
                1 => Phase::Approach,
                2 => Phase::Slide,
                3 => Phase::Done,
                _ => Phase::Hold,
            };
            let three = |i: usize| [v[i], v[i + 1], v[i + 2]];
            let truth = SimTruth {
                contact_force: three(2),
                touching_edge: v[5] as u32,
                pencil_on_paper: v[6] as u32,
                slave_external_torque: three(7),
                master_external_torque: three(10),
                ..SimTruth::default()
            };
            (
                l.split(',').next().unwrap().parse().unwrap(),
                phase,
                truth,
                v[13],
            )
        })
        .collect()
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
    // The message docs/identification.md quotes.
    println!("{}", stderr.trim_end());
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
    // The message docs/identification.md quotes.
    println!("{}", stderr.trim_end());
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
