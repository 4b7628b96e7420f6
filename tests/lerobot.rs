//! The demonstrations as a LeRobot dataset and back: the 15 demonstrations the committed models
//! were trained on (`bilateral record --fast --angle 0,30,60 --count 5 --seconds 18`, their
//! cards' command) exported with `bilateral export lerobot`, read back by LeRobot's own dataset
//! code (`ledataset.LeRobotDataset`, in the interop environment) frame for frame equal to the
//! exporter's period means of the episodes, and trained on here: `models::dataset` reads the
//! dataset into the same sequences as the episodes, and a dataset filtered in Python with
//! pandas trains too. Bad arguments are refused naming what is wrong.

mod support;

use models::dataset::{self, ModelKind};
use models::lerobot;
use shared::Config;
use std::path::Path;
use std::time::Duration;

fn record(dir: &Path) {
    let out = support::bilateral(
        &[
            "record",
            "--fast",
            "--angle",
            "0,30,60",
            "--count",
            "5",
            "--seconds",
            "18",
            "--out",
            dir.to_str().unwrap(),
        ],
        Duration::from_secs(900),
    );
    assert!(
        out.status.success(),
        "record failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn export(data: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "export",
        "lerobot",
        "--data",
        data.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    support::bilateral(&args, Duration::from_secs(300))
}

#[test]
fn the_demonstrations_export_read_back_by_lerobot_and_train_here_as_from_the_episodes() {
    let dir = tempfile::tempdir().unwrap();
    let (data, ds) = (dir.path().join("data"), dir.path().join("dataset"));
    record(&data);
    let out = export(&data, &ds, &[]);
    let text = String::from_utf8_lossy(&out.stdout);
    println!("{text}");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("15 episodes"), "{text}");

    // What the exporter computed, from the episodes themselves.
    let config = Config::default();
    let step = lerobot::ticks_per_frame(50, config.control.period_s).unwrap();
    let skip = (config.training.drop_first_s / config.control.period_s).round() as usize;
    let files = dataset::episode_files(&data).unwrap();
    let expected: Vec<Vec<lerobot::Frame>> = files
        .iter()
        .map(|f| lerobot::frames(&dataset::checked_states(f).unwrap(), step, skip))
        .collect();
    let total: usize = expected.iter().map(Vec::len).sum();
    assert!(
        text.contains(&format!("{total} frames at 50 fps")),
        "{text}"
    );

    // LeRobot's own reader: every frame, in order, with the exporter's values.
    let read = support::interop_python(&["python/tests/read_lerobot.py", ds.to_str().unwrap()]);
    let got: serde_json::Value = serde_json::from_slice(&read.stdout).unwrap();
    assert_eq!(got["len"], total);
    assert_eq!(got["num_episodes"], 15);
    assert_eq!(got["fps"], 50);
    assert_eq!(
        got["names"]["observation.state"][8],
        "slave.reaction_torque[2]"
    );
    assert_eq!(got["names"]["action"][0], "master.angle[0]");
    assert!(got["stats_keys"]
        .as_array()
        .unwrap()
        .contains(&"observation.state".into()));
    let frames = got["frames"].as_array().unwrap();
    let mut index = 0;
    let keys = [
        "observation.state",
        "action",
        "observation.slave_torque_reference",
    ];
    for (e, episode) in expected.iter().enumerate() {
        let origin = dataset::checked_states(&files[e]).unwrap()[0]
            .header
            .stamp_ns;
        for (i, f) in episode.iter().enumerate() {
            let row = &frames[index];
            assert_eq!(row["episode_index"], e, "frame {index}");
            assert_eq!(row["frame_index"], i, "frame {index}");
            assert_eq!(row["index"], index);
            assert_eq!(row["episode_tick"], f.tick, "frame {index}");
            assert_eq!(row["task"], "draw a line along the ruler");
            let t = (f.stamp_ns - origin) as f64 / 1e9;
            assert_eq!(
                row["timestamp"].as_f64().unwrap(),
                f64::from(t as f32),
                "frame {index}"
            );
            for (k, key) in keys.iter().enumerate() {
                let values: Vec<f64> = serde_json::from_value(row[key].clone()).unwrap();
                let want: Vec<f64> = f.values[k].iter().map(|v| f64::from(*v as f32)).collect();
                assert_eq!(values, want, "frame {index} {key}");
            }
            index += 1;
        }
    }
    // Its size beside the episode files'.
    let size = |p: &Path| -> u64 {
        walk(p)
            .iter()
            .map(|f| std::fs::metadata(f).unwrap().len())
            .sum()
    };
    let (mcap, parquet) = (size(&data), size(&ds));
    println!(
        "{total} frames of 15 episodes: the dataset {:.2} MB, the episode files {:.2} MB ({:.1} %)",
        parquet as f64 / 1e6,
        mcap as f64 / 1e6,
        100.0 * parquet as f64 / mcap as f64
    );
    assert!(parquet < mcap);

    // Trained on here: the same sequences as from the episodes, to float32's rounding.
    for kind in [ModelKind::MasterCommand, ModelKind::TorqueReference] {
        let a = dataset::load(&data, kind, &config).unwrap();
        let b = dataset::load(&ds, kind, &config).unwrap();
        assert_ne!(a.data_hash, b.data_hash);
        let (sa, sb): (Vec<_>, Vec<_>) = (
            a.train.iter().chain([&a.validation]).collect(),
            b.train.iter().chain([&b.validation]).collect(),
        );
        assert_eq!(sa.len(), sb.len());
        let mut worst = 0.0f32;
        for (x, y) in sa.iter().zip(&sb) {
            assert_eq!(x.name, y.name);
            assert_eq!(x.inputs.len(), y.inputs.len(), "{}", x.name);
            for (p, q) in [
                (&x.inputs, &y.inputs),
                (&x.targets, &y.targets),
                (&x.current, &y.current),
            ] {
                for (u, v) in p.iter().zip(q.iter()) {
                    assert_eq!(u.len(), v.len());
                    for (s, t) in u.iter().zip(v) {
                        worst = worst.max((s - t).abs());
                    }
                }
            }
        }
        println!(
            "model {}: {} sequences from the dataset within {worst:e} of the episodes'",
            kind as u32,
            sa.len()
        );
        assert!(worst < 1e-5, "model {}: {worst:e}", kind as u32);
    }

    // Filtered in Python (three episodes dropped with pandas): LeRobot reads it, and so does
    // the trainer.
    let filtered = dir.path().join("filtered");
    support::interop_python(&[
        "python/tests/filter_lerobot.py",
        ds.to_str().unwrap(),
        filtered.to_str().unwrap(),
        "0",
        "5",
        "10",
    ]);
    let read =
        support::interop_python(&["python/tests/read_lerobot.py", filtered.to_str().unwrap()]);
    let got: serde_json::Value = serde_json::from_slice(&read.stdout).unwrap();
    assert_eq!(got["num_episodes"], 12);
    let b = dataset::load(&filtered, ModelKind::MasterCommand, &config).unwrap();
    let names: Vec<&str> = b
        .train
        .iter()
        .chain([&b.validation])
        .map(|s| s.name.as_str())
        .collect();
    assert_eq!(names.len(), 12);
    for dropped in [0, 5, 10] {
        let name = files[dropped].file_stem().unwrap().to_string_lossy();
        assert!(
            !names.contains(&name.as_ref()),
            "{name} is still there: {names:?}"
        );
    }
}

fn walk(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else {
            out.push(p);
        }
    }
    out
}

#[test]
fn bad_export_arguments_are_refused_naming_what_is_wrong() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    std::fs::create_dir(&data).unwrap();
    let mut c = Config::default();
    c.simulator.world.ruler_angle_deg = 30.0;
    harness::record::record_episode(&c, 1, 1.0, &data, "short").unwrap();
    let out = export(&data, &dir.path().join("ds30"), &["--fps", "30"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr)
        .contains("30 frames per second is not a whole number of 1 ms control periods"));
    assert!(!dir.path().join("ds30").exists());
    let out = export(&data, &data, &[]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("exists: give a new directory"));
    let out = export(&dir.path().join("nowhere"), &dir.path().join("ds"), &[]);
    assert_eq!(
        out.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // One good second at 50 fps: 50 frames less the first period's partial one.
    let out = export(&data, &dir.path().join("ds"), &[]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("1 episodes, 49 frames at 50 fps"), "{text}");
}
