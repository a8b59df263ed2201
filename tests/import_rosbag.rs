//! `vanspr import rosbag` against files and writers no one here wrote: the MCAP project's
//! conformance files, and a simulated log written into ROS 2 bags (MCAP and sqlite3) by the
//! rosbags library, imported back and flown to the same bytes as the original.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use vanspr_import::bag::storage::{bag_files, for_each_message};

use crate::util::{fixture, python, stderr, vanspr};

/// The records of one conformance file's JSON twin: each message's topic, log time and bytes.
fn expected_messages(json: &Path) -> Vec<(String, i64, Vec<u8>)> {
    let text = std::fs::read_to_string(json).expect("json");
    let value: serde_json::Value = serde_json::from_str(&text).expect("json");
    let field = |record: &serde_json::Value, name: &str| -> serde_json::Value {
        record["fields"]
            .as_array()
            .and_then(|fields| fields.iter().find(|f| f[0] == name))
            .map(|f| f[1].clone())
            .unwrap_or(serde_json::Value::Null)
    };
    let number = |v: serde_json::Value| {
        v.as_str()
            .and_then(|s| s.parse::<i64>().ok())
            .expect("a number")
    };
    let mut topics = BTreeMap::new();
    let mut messages = Vec::new();
    for record in value["records"].as_array().expect("records") {
        match record["type"].as_str() {
            Some("Channel") => {
                topics.insert(
                    number(field(record, "id")),
                    field(record, "topic").as_str().unwrap_or("").to_string(),
                );
            }
            Some("Message") => {
                let data = field(record, "data")
                    .as_array()
                    .expect("data")
                    .iter()
                    .map(|b| {
                        b.as_str()
                            .and_then(|s| s.parse::<u8>().ok())
                            .expect("a byte")
                    })
                    .collect();
                let topic = topics
                    .get(&number(field(record, "channel_id")))
                    .cloned()
                    .unwrap_or_default();
                messages.push((topic, number(field(record, "log_time")), data));
            }
            _ => {}
        }
    }
    messages
}

/// The conformance cases written as MCAP files by the MCAP project's own Python writer into
/// `dir` (`tests/reference/mcap_conformance.py`: the repository's `.mcap` files are Git LFS
/// objects, their JSON twins are not); each with its JSON.
fn conformance_files(dir: &Path) -> Vec<(PathBuf, PathBuf)> {
    let root = fixture("mcap-conformance");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/reference/mcap_conformance.py");
    let written = Command::new(python())
        .arg(script)
        .arg(&root)
        .arg(dir)
        .output()
        .expect("the MCAP writer");
    assert!(written.status.success(), "mcap: {}", stderr(&written));
    let mut files: Vec<(PathBuf, PathBuf)> = std::fs::read_dir(dir)
        .expect("written cases")
        .map(|e| e.expect("entry").path())
        .map(|mcap| {
            let stem = mcap
                .file_stem()
                .expect("a name")
                .to_string_lossy()
                .into_owned();
            let case = stem.split('-').next().unwrap_or_default().to_string();
            let json = root.join(case).join(format!("{stem}.json"));
            (mcap, json)
        })
        .collect();
    files.sort();
    files
}

#[test]
fn every_mcap_conformance_case_reads_to_its_stated_messages() {
    let dir = tempfile::tempdir().expect("dir");
    let files = conformance_files(dir.path());
    assert!(files.len() > 200, "{} conformance files", files.len());
    let mut with_messages = 0;
    for (file, json) in &files {
        let mut expected = expected_messages(json);
        let (path, storage) = bag_files(file).expect("an MCAP").remove(0);
        let mut read = Vec::new();
        for_each_message(&path, storage, &mut |m| {
            read.push((m.topic.to_string(), m.log_time_ns, m.data.to_vec()));
            Ok(())
        })
        .unwrap_or_else(|e| panic!("{}: {e:#}", file.display()));
        // Chunked files may order messages by time; the set is what the file states.
        read.sort();
        expected.sort();
        assert_eq!(read, expected, "{}", file.display());
        with_messages += usize::from(!read.is_empty());
    }
    assert!(with_messages > 100, "{with_messages} files with messages");
}

/// The range world and one simulated approach with rendered frames and a barometer.
fn world_and_log(dir: &Path) -> (PathBuf, PathBuf) {
    crate::util::tower_run(dir, 11, "[baro]\n")
}

/// Flown tight without the barometer: its pressure altitudes come back through a pressure in
/// pascals, to a micrometre but not to the bit.
fn fly(log: &Path, world: &Path, out: &Path) -> Vec<u8> {
    let run = vanspr(&[
        "fly",
        "--log",
        log.to_str().expect("utf-8"),
        "--world",
        world.to_str().expect("utf-8"),
        "--out",
        out.to_str().expect("utf-8"),
        "--quiet",
        "--no-baro",
    ]);
    assert!(run.status.success(), "{}", stderr(&run));
    std::fs::read(out.join("nav.csv")).expect("nav.csv")
}

#[test]
fn a_log_written_into_bags_by_rosbags_imports_back_and_flies_to_the_same_bytes() {
    let dir = tempfile::tempdir().expect("dir");
    let (world, log) = world_and_log(dir.path());
    let original = fly(&log, &world, &dir.path().join("flown"));
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/reference/log_to_rosbag.py");
    let text = |p: &Path| p.to_str().expect("utf-8").to_string();
    for storage in ["mcap", "sqlite3"] {
        let bag = dir.path().join(format!("bag-{storage}"));
        let written = Command::new(python())
            .arg(&script)
            .arg(&log)
            .arg(&bag)
            .arg(storage)
            .output()
            .expect("rosbags");
        assert!(written.status.success(), "rosbags: {}", stderr(&written));
        let imported = dir.path().join(format!("imported-{storage}"));
        let run = vanspr(&[
            "import",
            "rosbag",
            &text(&bag),
            "--imu",
            "/imu0",
            "--image",
            "/cam0/image_raw",
            "--camera-info",
            "/cam0/camera_info",
            "--pressure",
            "/baro0",
            "--imu-sensor",
            &text(&log.join("imu0/sensor.yaml")),
            "--camera",
            &text(&log.join("cam0/sensor.yaml")),
            "--handoff",
            &text(&log.join("run.toml")),
            "--out",
            &text(&imported),
        ]);
        assert!(run.status.success(), "{storage}: {}", stderr(&run));
        for file in ["imu0/data.csv", "cam0/data.csv", "run.toml"] {
            assert_eq!(
                std::fs::read(log.join(file)).expect("original"),
                std::fs::read(imported.join(file)).expect("imported"),
                "{storage}: {file}"
            );
        }
        let baro = |log: &Path| -> Vec<(i64, f64)> {
            std::fs::read_to_string(log.join("baro0/data.csv"))
                .expect("baro0")
                .lines()
                .skip(1)
                .map(|l| {
                    let (t, h) = l.split_once(',').expect("two fields");
                    (t.parse().expect("stamp"), h.parse().expect("altitude"))
                })
                .collect()
        };
        let (original_baro, imported_baro) = (baro(&log), baro(&imported));
        assert_eq!(
            original_baro.len(),
            imported_baro.len(),
            "{storage}: one row per sample"
        );
        for ((t0, h0), (t1, h1)) in original_baro.iter().zip(&imported_baro) {
            assert!(
                t0 == t1 && (h0 - h1).abs() < 1e-6,
                "{storage}: {t0} {h0} m came back as {t1} {h1} m"
            );
        }
        let flown = fly(
            &imported,
            &world,
            &dir.path().join(format!("flown-{storage}")),
        );
        assert!(
            flown == original,
            "{storage}: nav.csv differs from the original log's"
        );
    }
}

#[test]
fn bad_bags_name_the_file_the_topic_and_what_is_wrong() {
    let dir = tempfile::tempdir().expect("dir");
    let cases = dir.path().join("conformance");
    let conformance = conformance_files(&cases)
        .into_iter()
        .map(|(mcap, _)| mcap)
        .find(|m| m.file_stem().is_some_and(|s| s == "TenMessages"))
        .expect("the plain TenMessages case");
    let cut = dir.path().join("cut.mcap");
    let whole = std::fs::read(&conformance).expect("read");
    std::fs::write(&cut, &whole[..whole.len() / 2]).expect("write");
    let not_a_bag = dir.path().join("notes.mcap");
    std::fs::write(&not_a_bag, "flight notes\n").expect("write");
    let handoff = dir.path().join("run.toml");
    std::fs::write(&handoff, "format = \"vanspr-run/1\"\nname = \"b\"\nepoch = \"unix\"\n[init]\ntimestamp_ns = 1\nlat_deg = 1.0\nlon_deg = 1.0\nh_m = 1.0\nvel_ned_mps = [0.0, 0.0, 0.0]\nrpy_deg = [0.0, 0.0, 0.0]\nsigma_pos_ned_m = [1.0, 1.0, 1.0]\nsigma_vel_ned_mps = [1.0, 1.0, 1.0]\nsigma_rpy_deg = [1.0, 1.0, 1.0]\n").expect("write");
    let out = dir.path().join("run");
    let cases = [
        (
            conformance.clone(),
            "/imu",
            "topic /imu gives 0 IMU messages; the bag holds example (Example, 10)",
        ),
        (
            conformance.clone(),
            "example",
            "topic example is serialized as \"a\", not CDR",
        ),
        (cut, "/imu", "cut.mcap: not a valid MCAP"),
        (not_a_bag, "/imu", "neither MCAP nor SQLite"),
    ];
    for (bag, topic, expected) in cases {
        let run = vanspr(&[
            "import",
            "rosbag",
            bag.to_str().expect("utf-8"),
            "--imu",
            topic,
            "--handoff",
            handoff.to_str().expect("utf-8"),
            "--out",
            out.to_str().expect("utf-8"),
        ]);
        assert_eq!(run.status.code(), Some(2), "{}", bag.display());
        assert!(
            stderr(&run).contains(expected),
            "{}: {}",
            bag.display(),
            stderr(&run)
        );
        assert!(!out.exists(), "a refused import left {}", out.display());
        assert!(
            !dir.path().join("run.partial").exists(),
            "a refused import left its staging folder"
        );
    }
}
