//! The real processes over iceoryx2: a recorded demonstration end to end, the device's command
//! watchdog when control is killed, and a killed logger not disturbing the control loop.

mod support;

use cli::supervise::Service;
use nix::sys::signal::Signal;
use shared::frames::{device_status, service_id, DeviceSample, TorqueCommand};
use shared::ipc::{CONTROL_STATE, DEVICE_SAMPLE, TORQUE_COMMAND};
use shared::Config;
use std::collections::{HashMap, HashSet};
use std::time::Duration;
use support::{drain_for, wait_for_file, Bench};

#[test]
fn a_recorded_teleoperation_episode_is_complete_and_draws_along_the_ruler() {
    let _one = support::exclusive();
    let mut bench = Bench::new("record");
    let episodes = bench.episodes();
    let out = episodes.display().to_string();
    bench.start(
        Service::Logger,
        &["--out", &out, "--episode", "demo30", "--ticks", "10000"],
    );
    bench.start(Service::Control, &["--mode", "teleop"]);
    bench.wait_ready(&[service_id::LOGGER, service_id::CONTROL]);
    bench.start(Service::Device, &["--angle", "30", "--seed", "1"]);
    let path = episodes.join("demo30.mcap");
    assert!(
        wait_for_file(&path, Duration::from_secs(30)),
        "no episode\n{}",
        bench.log_text()
    );
    // Stop everything with SIGTERM; each must exit cleanly.
    for i in (0..3).rev() {
        assert!(
            bench.stop(i),
            "service {i} did not exit cleanly\n{}",
            bench.log_text()
        );
    }

    let e = logger::reader::read_episode(&path).unwrap();
    assert!(e.truncated.is_none(), "{:?}", e.truncated);
    assert_eq!(e.device_samples.len(), 10_000);
    let n = e.control_states.len() as i64;
    assert!((n - 10_000).abs() <= 2, "{n} control states");
    // No sequence gap on any 1 kHz topic.
    for (name, seqs) in [
        (
            "device",
            e.device_samples
                .iter()
                .map(|f| f.header.seq)
                .collect::<Vec<_>>(),
        ),
        (
            "state",
            e.control_states.iter().map(|f| f.header.seq).collect(),
        ),
        (
            "command",
            e.torque_commands.iter().map(|f| f.header.seq).collect(),
        ),
        ("truth", e.sim_truth.iter().map(|f| f.header.seq).collect()),
    ] {
        assert!(seqs.windows(2).all(|w| w[1] == w[0] + 1), "gap in {name}");
    }
    // Every control state answers a recorded sample, with the torque command of the same tick.
    let samples: HashMap<u64, &DeviceSample> =
        e.device_samples.iter().map(|s| (s.header.seq, s)).collect();
    let commands: HashMap<u64, &TorqueCommand> = e
        .torque_commands
        .iter()
        .map(|c| (c.header.seq, c))
        .collect();
    for s in &e.control_states {
        let sample = samples
            .get(&s.sample_seq)
            .expect("state answers a recorded sample");
        assert_eq!(s.master.angle, sample.master_angle);
        let c = commands
            .get(&s.header.seq)
            .expect("command of the same tick");
        assert_eq!(c.sample_seq, s.sample_seq);
        assert_eq!(c.slave_torque, s.slave.motor_torque);
    }
    let summary = e.summary.expect("summary");
    assert_eq!(summary["lost_total"], "0");
    // The pencil drew along the ruler.
    let mut world = Config::default().simulator.world;
    world.ruler_angle_deg = 30.0;
    let drawn = device::sim::edge::drawn_length(
        &world,
        e.sim_truth
            .iter()
            .map(|t| (t.pencil_tip, t.pencil_on_paper != 0)),
    );
    assert!(drawn >= 0.02, "drew {:.1} mm", drawn * 1e3);
}

#[test]
fn device_zeroes_torque_within_3_ticks_of_control_dying_and_resumes_after_restart() {
    let _one = support::exclusive();
    let mut bench = Bench::new("control-kill");
    let control = bench.start(Service::Control, &["--mode", "teleop"]);
    bench.wait_ready(&[service_id::CONTROL]);
    bench.start(Service::Device, &["--angle", "30"]);
    bench.wait_ready(&[service_id::DEVICE]);
    let samples = bench.ipc.recording(DEVICE_SAMPLE).unwrap();
    let commands = bench.ipc.recording(TORQUE_COMMAND).unwrap();
    drain_for(&samples, Duration::from_millis(500));
    drain_for(&commands, Duration::from_millis(1));

    bench.running[control].signal(Signal::SIGKILL).unwrap();
    bench.running[control]
        .wait_timeout(Duration::from_secs(5))
        .expect("control died");
    let after = drain_for(&samples, Duration::from_millis(500));
    let last_answered = drain_for(&commands, Duration::from_millis(1))
        .iter()
        .map(|c| c.sample_seq)
        .max()
        .expect("control answered before it died");
    // Sample k+1 reports the torque applied during tick k: after the last answered tick k0
    // the device may apply that command for ticks k0+1 and k0+2, then must apply zero.
    let first_zero = after
        .iter()
        .find(|s| s.status & device_status::COMMAND_STALE != 0)
        .expect("the device noticed control is gone");
    assert!(
        first_zero.header.seq <= last_answered + 4,
        "zero torque only from tick {} after the last command for tick {last_answered}",
        first_zero.header.seq - 1
    );
    for s in after
        .iter()
        .filter(|s| s.header.seq >= first_zero.header.seq)
    {
        assert_eq!(s.applied_slave_torque, [0.0; 3], "tick {}", s.header.seq);
        assert_eq!(s.applied_master_torque, [0.0; 3]);
    }

    // Restart control: it cleans the dead node's resources and the device applies its
    // commands again.
    bench.start(Service::Control, &["--mode", "teleop"]);
    bench.wait_ready(&[service_id::CONTROL]);
    let resumed = drain_for(&samples, Duration::from_millis(500));
    let applied = resumed
        .iter()
        .filter(|s| s.status & device_status::TORQUE_APPLIED != 0)
        .count();
    assert!(
        applied > 400,
        "only {applied} of {} ticks applied commands after the restart",
        resumed.len()
    );
    assert!(
        shared::ipc::clean_dead_nodes(&bench.prefix).unwrap() == 0,
        "dead nodes left behind"
    );
}

#[test]
fn killing_the_logger_neither_blocks_nor_slows_the_control_loop() {
    let _one = support::exclusive();
    let mut bench = Bench::new("logger-kill");
    let out = bench.episodes().display().to_string();
    let logger = bench.start(Service::Logger, &["--out", &out, "--episode", "long"]);
    bench.start(Service::Control, &["--mode", "teleop"]);
    bench.wait_ready(&[service_id::LOGGER, service_id::CONTROL]);
    bench.start(Service::Device, &["--angle", "30"]);
    bench.wait_ready(&[service_id::DEVICE]);
    let states = bench.ipc.recording(CONTROL_STATE).unwrap();
    let samples = bench.ipc.recording(DEVICE_SAMPLE).unwrap();
    drain_for(&states, Duration::from_millis(300));
    drain_for(&samples, Duration::from_millis(1));

    bench.running[logger].signal(Signal::SIGKILL).unwrap();
    bench.running[logger]
        .wait_timeout(Duration::from_secs(5))
        .expect("logger died");
    let after_states = drain_for(&states, Duration::from_secs(3));
    let after_samples = drain_for(&samples, Duration::from_millis(1));

    // The device kept its clock and control answered (nearly) every sample.
    assert!(
        after_samples.len() > 2500,
        "{} samples in 3 s",
        after_samples.len()
    );
    assert!(after_samples
        .windows(2)
        .all(|w| w[1].header.seq == w[0].header.seq + 1));
    let answered: HashSet<u64> = after_states.iter().map(|s| s.sample_seq).collect();
    let missed = after_samples
        .iter()
        .filter(|s| !answered.contains(&s.header.seq))
        .count();
    assert!(
        missed * 100 <= after_samples.len(),
        "control missed {missed} of {} samples after the logger died",
        after_samples.len()
    );
    let stale = after_samples
        .iter()
        .filter(|s| s.status & device_status::COMMAND_STALE != 0)
        .count();
    assert!(stale <= 5, "{stale} ticks without a fresh command");
    // Never blocked: no pause of 20 ms between consecutive control states.
    let worst = after_states
        .windows(2)
        .map(|w| w[1].header.stamp_ns - w[0].header.stamp_ns)
        .max()
        .unwrap();
    assert!(
        worst < 20_000_000,
        "control paused {:.1} ms",
        worst as f64 / 1e6
    );
    // The episode cut short reads back to its last complete chunk.
    let part = bench.episodes().join("long.mcap.part");
    let e = logger::reader::read_episode(&part).unwrap();
    assert!(e.truncated.is_some() || e.summary.is_none());
    assert!(!e.control_states.is_empty());
}

#[test]
fn episodes_start_and_stop_on_request_and_sigterm_closes_the_open_one_with_every_frame() {
    let _one = support::exclusive();
    let mut bench = Bench::new("episodes");
    let out = bench.episodes().display().to_string();
    let logger = bench.start(Service::Logger, &["--out", &out]);
    bench.start(Service::Control, &["--mode", "teleop"]);
    bench.wait_ready(&[service_id::LOGGER, service_id::CONTROL]);
    let device = bench.start(Service::Device, &["--angle", "0"]);
    bench.wait_ready(&[service_id::DEVICE]);
    let samples = bench.ipc.recording(DEVICE_SAMPLE).unwrap();

    let start = |name: &str| cli::episode::EpisodeCommand::Start {
        name: name.into(),
        ticks: 0,
    };
    assert_eq!(
        cli::episode::run(start("first"), &bench.prefix).unwrap(),
        std::process::ExitCode::SUCCESS
    );
    std::thread::sleep(Duration::from_millis(800));
    assert_eq!(
        cli::episode::run(cli::episode::EpisodeCommand::Stop, &bench.prefix).unwrap(),
        std::process::ExitCode::SUCCESS
    );
    assert_eq!(
        cli::episode::run(start("second"), &bench.prefix).unwrap(),
        std::process::ExitCode::SUCCESS
    );
    std::thread::sleep(Duration::from_millis(500));
    // Stop the device first: the last sample it published must be in the episode.
    assert!(bench.stop(device));
    let published = drain_for(&samples, Duration::from_millis(100));
    let last_published = published.last().expect("samples were published").header.seq;
    std::thread::sleep(Duration::from_millis(100));
    assert!(bench.stop(logger), "logger did not exit cleanly on SIGTERM");

    let first = logger::reader::read_episode(&bench.episodes().join("first.mcap")).unwrap();
    let n = first.device_samples.len();
    assert!(
        (600..=1100).contains(&n),
        "{n} device samples in about 0.8 s"
    );
    assert_eq!(first.summary.as_ref().unwrap()["lost_total"], "0");
    let second = logger::reader::read_episode(&bench.episodes().join("second.mcap")).unwrap();
    assert!(
        second.truncated.is_none() && second.summary.is_some(),
        "SIGTERM must finish the file"
    );
    assert_eq!(
        second.device_samples.last().unwrap().header.seq,
        last_published
    );
    let seqs: Vec<u64> = second.device_samples.iter().map(|s| s.header.seq).collect();
    assert!(
        seqs.windows(2).all(|w| w[1] == w[0] + 1),
        "gap in the second episode"
    );
    // The two episodes do not overlap and nothing between them was recorded twice.
    assert!(first.device_samples.last().unwrap().header.seq < second.device_samples[0].header.seq);
    // No .part file is left: both were finished.
    let parts = std::fs::read_dir(bench.episodes())
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .path()
                .extension()
                .is_some_and(|x| x == "part")
        })
        .count();
    assert_eq!(parts, 0);
}

#[test]
fn record_writes_one_complete_episode_per_demonstration() {
    let _one = support::exclusive();
    let bench = Bench::new("record-cmd");
    let args = cli::record::RecordArgs {
        angles: vec![45.0],
        seconds: 1.5,
        out: bench.episodes(),
        seed: 7,
        count: 2,
        fast: false,
    };
    let code = cli::record::run(&args, &Config::default(), &bench.prefix, None).unwrap();
    // 1.5 s is still step 1 of the demonstration: nothing drawn, so record reports failure.
    assert_eq!(code, std::process::ExitCode::from(cli::EXIT_FAILURE));
    for seed in [7, 8] {
        let path = bench.episodes().join(format!("demo_45deg_seed{seed}.mcap"));
        let e = logger::reader::read_episode(&path).unwrap_or_else(|err| panic!("{err}"));
        assert_eq!(e.device_samples.len(), 1500, "{}", path.display());
        assert_eq!(
            e.device_samples[0].header.seq, 0,
            "the episode starts with the demonstration"
        );
        assert!(e.control_states.len() >= 1498);
    }
    // A second run into the same directory refuses to overwrite.
    assert!(cli::record::run(&args, &Config::default(), &bench.prefix, None).is_err());
}
