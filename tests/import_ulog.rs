//! `vanspr import ulog` against logs no one here wrote (the pyulog project's samples), checked
//! row for row against pyulog's own decoding of them.

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::util::{fixture, stderr, stdout, vanspr};

fn sample(name: &str) -> PathBuf {
    fixture("ulog").join(name)
}

/// pyulog's decoding of a ULog, from the virtual environment `scripts/setup.sh` makes.
fn reference(ulog: &Path) -> serde_json::Value {
    let python = Path::new(env!("CARGO_MANIFEST_DIR")).join("build/python/bin/python");
    assert!(
        python.exists(),
        "{} is missing: run `make setup` (scripts/setup.sh makes the venv with pyulog)",
        python.display()
    );
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/reference/ulog_reference.py");
    let out = Command::new(python)
        .arg(script)
        .arg(ulog)
        .output()
        .expect("run pyulog");
    assert!(out.status.success(), "pyulog failed: {}", stderr(&out));
    serde_json::from_slice(&out.stdout).expect("pyulog's JSON")
}

fn numbers(value: &serde_json::Value) -> Vec<f64> {
    value
        .as_array()
        .expect("an array")
        .iter()
        .map(|v| v.as_f64().expect("a number"))
        .collect()
}

/// The data rows of a CSV file, as numbers.
fn csv_rows(path: &Path) -> Vec<Vec<f64>> {
    let text = std::fs::read_to_string(path).expect("read csv");
    text.lines()
        .skip(1)
        .map(|l| l.split(',').map(|f| f.parse().expect("a number")).collect())
        .collect()
}

fn handoff_toml(dir: &Path, timestamp_ns: i64) -> PathBuf {
    let path = dir.join("handoff.toml");
    std::fs::write(
        &path,
        format!(
            "format = \"vanspr-run/1\"\nname = \"bench\"\nepoch = \"relative\"\n\n[init]\ntimestamp_ns = {timestamp_ns}\nlat_deg = 47.0\nlon_deg = 8.0\nh_m = 500.0\nvel_ned_mps = [0.0, 0.0, 0.0]\nrpy_deg = [0.0, 0.0, 0.0]\nsigma_pos_ned_m = [5.0, 5.0, 5.0]\nsigma_vel_ned_mps = [0.5, 0.5, 0.5]\nsigma_rpy_deg = [2.0, 2.0, 10.0]\n"
        ),
    )
    .expect("write handoff");
    path
}

fn import(args: &[&str]) -> std::process::Output {
    let mut all = vec!["import", "ulog"];
    all.extend_from_slice(args);
    vanspr(&all)
}

/// Every IMU row equals pyulog's decoding of `sensor_combined`: one row per message, stamps
/// the message's microseconds as nanoseconds, values the float32 fields widened exactly.
fn assert_imu_matches(log: &Path, reference: &serde_json::Value) {
    let rows = csv_rows(&log.join("imu0/data.csv"));
    let imu = &reference["imu"];
    let stamps = numbers(&imu["timestamp_us"]);
    assert_eq!(
        rows.len(),
        stamps.len(),
        "one IMU row per sensor_combined message"
    );
    let gyro: Vec<Vec<f64>> = (0..3).map(|i| numbers(&imu["gyro"][i])).collect();
    let accel: Vec<Vec<f64>> = (0..3).map(|i| numbers(&imu["accel"][i])).collect();
    for (k, row) in rows.iter().enumerate() {
        assert_eq!(row[0], stamps[k] * 1000.0, "row {k}'s stamp");
        for axis in 0..3 {
            assert_eq!(row[1 + axis], gyro[axis][k], "row {k} gyro {axis}");
            assert_eq!(row[4 + axis], accel[axis][k], "row {k} accel {axis}");
        }
        if k > 0 {
            assert!(row[0] > rows[k - 1][0], "row {k}'s stamp does not increase");
        }
    }
}

#[test]
fn a_real_flight_controllers_log_imports_row_for_row_as_pyulog_reads_it() {
    let ulog = sample("sample.ulg");
    let reference = reference(&ulog);
    let dir = tempfile::tempdir().expect("temp dir");
    // The log has no global position to hand off from: the handoff is given.
    let start_us = reference["start_us"].as_i64().expect("start");
    let handoff = handoff_toml(dir.path(), (start_us + 20_000_000) * 1000);
    let out = dir.path().join("run");
    let run = import(&[
        ulog.to_str().expect("path"),
        "--handoff",
        handoff.to_str().expect("path"),
        "--out",
        out.to_str().expect("path"),
    ]);
    assert!(run.status.success(), "{}", stderr(&run));
    assert_imu_matches(&out, &reference);
    let imported = std::fs::read_to_string(out.join("imported.toml")).expect("imported.toml");
    let dropouts = format!(
        "{} dropouts, {} ms in all",
        reference["dropouts"], reference["dropout_ms"]
    );
    assert!(imported.contains(&dropouts), "{imported}");
    // Its barometer fields never held a sample (PX4 marks each row's relative stamp invalid).
    assert!(!out.join("baro0").exists());
    let check = vanspr(&["check-log", out.to_str().expect("path")]);
    assert!(check.status.success(), "{}", stderr(&check));
    // The dropouts show as gaps that check-log names.
    assert!(stdout(&check).contains("gap of"), "{}", stdout(&check));
}

#[test]
fn a_current_px4_log_imports_its_imu_barometer_handoff_and_reference() {
    let ulog = sample("sample_px4_events.ulg");
    let reference = reference(&ulog);
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("run");
    let run = import(&[
        ulog.to_str().expect("path"),
        "--handoff-at",
        "15",
        "--out",
        out.to_str().expect("path"),
    ]);
    assert!(run.status.success(), "{}", stderr(&run));
    assert_imu_matches(&out, &reference);

    // One barometer row per sample, its pressure as standard-atmosphere pressure altitude,
    // which PX4 itself computed beside it (baro_alt_meter, at the standard 1013.25 hPa). PX4
    // takes the air's gas constant as 287.1 J/(kg K) where the standard atmosphere's is
    // 287.053: its altitudes are 1.6e-4 of themselves higher.
    let baro = csv_rows(&out.join("baro0/data.csv"));
    let air = &reference["baro"];
    let stamps = numbers(&air["timestamp_us"]);
    let px4_altitude = numbers(&air["baro_alt_meter"]);
    assert_eq!(baro.len(), stamps.len(), "one row per barometer sample");
    for (k, row) in baro.iter().enumerate() {
        assert_eq!(row[0], stamps[k] * 1000.0, "baro row {k}'s stamp");
        assert!(
            (row[1] - px4_altitude[k]).abs() < 2e-4 * px4_altitude[k].abs() + 0.01,
            "baro row {k}: {} m, PX4 says {} m",
            row[1],
            px4_altitude[k]
        );
    }

    // The handoff is the estimator's sample nearest 15 s into the log, to the bit.
    let run_toml = std::fs::read_to_string(out.join("run.toml")).expect("run.toml");
    let init: toml::Table = toml::from_str(&run_toml).expect("toml");
    let init = init["init"].as_table().expect("[init]");
    let global = &reference["global_position"];
    let target_us = reference["start_us"].as_f64().expect("start") + 15e6;
    let sampled = numbers(&global["timestamp_sample_us"]);
    let nearest = (0..sampled.len())
        .min_by(|a, b| {
            (sampled[*a] - target_us)
                .abs()
                .total_cmp(&(sampled[*b] - target_us).abs())
        })
        .expect("a sample");
    assert_eq!(
        init["timestamp_ns"].as_integer(),
        Some(sampled[nearest] as i64 * 1000)
    );
    assert_eq!(
        init["lat_deg"].as_float(),
        Some(numbers(&global["lat"])[nearest])
    );
    assert_eq!(
        init["lon_deg"].as_float(),
        Some(numbers(&global["lon"])[nearest])
    );
    assert_eq!(
        init["h_m"].as_float(),
        Some(numbers(&global["alt_ellipsoid"])[nearest])
    );

    // The reference is the estimator's solution; the filter never reads it, but scores by it.
    assert!(out.join("truth/tspi.csv").exists() && out.join("truth/gnss.csv").exists());
    let check = vanspr(&["check-log", out.to_str().expect("path")]);
    assert!(check.status.success(), "{}", stderr(&check));
    assert!(
        stdout(&check).contains("baro0  623 samples"),
        "{}",
        stdout(&check)
    );
    let flown = dir.path().join("flown");
    let fly = vanspr(&[
        "fly",
        "--log",
        out.to_str().expect("path"),
        "--mode",
        "ins",
        "--out",
        flown.to_str().expect("path"),
    ]);
    assert!(fly.status.success(), "{}", stderr(&fly));
    let summary = crate::util::summary(&flown);
    let horizontal = summary["endgame"]["horizontal_m"]
        .as_f64()
        .expect("an endgame");
    // 16 s of inertial on the simulator's consumer IMU, scored by its own estimator.
    assert!(horizontal < 50.0, "inertial endgame {horizontal} m");
    // The barometer holds the height that free inertial, flown alongside, loses.
    let accepted = summary["baro"]["accepted"]
        .as_u64()
        .expect("the barometer was used");
    assert!(accepted > 300, "{accepted} barometer samples applied");
    let vertical = summary["endgame"]["vertical_m"].as_f64().expect("vertical");
    let free_vertical = summary["free_inertial_endgame"]["vertical_m"]
        .as_f64()
        .expect("free");
    assert!(
        vertical < free_vertical / 3.0,
        "vertical {vertical} m with the barometer, {free_vertical} m without"
    );
}

#[test]
fn a_truncated_ulog_is_refused_by_byte_or_imported_to_its_cut() {
    let dir = tempfile::tempdir().expect("temp dir");
    let whole = std::fs::read(sample("sample.ulg")).expect("read");
    let cut = dir.path().join("cut.ulg");
    std::fs::write(&cut, &whole[..1_000_000]).expect("write");
    let start_us = u64::from_le_bytes(whole[8..16].try_into().expect("header"));
    let handoff = handoff_toml(dir.path(), (start_us as i64 + 5_000_000) * 1000);
    let out = dir.path().join("run");
    let args = [
        cut.to_str().expect("path"),
        "--handoff",
        handoff.to_str().expect("path"),
        "--out",
        out.to_str().expect("path"),
    ];
    let refused = import(&args);
    assert_eq!(refused.status.code(), Some(2));
    let message = stderr(&refused);
    assert!(
        message.contains("cut.ulg")
            && message.contains("ends inside a message at byte 999930 of 1000000"),
        "{message}"
    );
    assert!(!out.exists(), "nothing is written for a refused import");
    let mut accepted = args.to_vec();
    accepted.push("--accept-truncated");
    let run = import(&accepted);
    assert!(run.status.success(), "{}", stderr(&run));
    // pyulog, too, reads the whole messages before the cut and no more.
    assert_imu_matches(&out, &reference(&cut));
}

#[test]
fn bad_imports_name_the_file_and_what_is_missing() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("run");
    let out_arg = out.to_str().expect("path").to_string();
    let old = sample("sample.ulg");
    let current = sample("sample_px4_events.ulg");
    let not_ulog = dir.path().join("notes.ulg");
    std::fs::write(&not_ulog, "flight notes, not a log\n").expect("write");
    let frames = dir.path().join("frames");
    std::fs::create_dir(&frames).expect("mkdir");
    image::GrayImage::new(8, 6)
        .save(frames.join("0001.png"))
        .expect("frame");
    let camera = dir.path().join("cam.yaml");
    std::fs::write(
        &camera,
        "sensor_type: camera\nrate_hz: 10\nresolution: [8, 6]\ncamera_model: pinhole\nintrinsics: [10, 10, 4, 3]\ndistortion_model: radtan\ndistortion_coefficients: [0, 0, 0, 0]\nT_BS: [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]\n",
    )
    .expect("camera");
    let cases: [(Vec<&str>, &str); 5] = [
        (
            vec![not_ulog.to_str().expect("path"), "--handoff-at", "1"],
            "not a ULog",
        ),
        (
            vec![old.to_str().expect("path"), "--handoff-at", "1"],
            "no estimator solution with a global position",
        ),
        (
            vec![
                old.to_str().expect("path"),
                "--imu-topic",
                "vehicle-imu",
                "--handoff-at",
                "1",
            ],
            "has no vehicle_imu topic",
        ),
        (
            vec![
                current.to_str().expect("path"),
                "--handoff-at",
                "15",
                "--frames",
                frames.to_str().expect("path"),
                "--camera",
                camera.to_str().expect("path"),
            ],
            "no camera_capture or camera_trigger events",
        ),
        (
            vec![current.to_str().expect("path"), "--handoff-at", "2"],
            "no sample within 1 s of 2 s",
        ),
    ];
    for (mut args, expected) in cases {
        args.extend(["--out", &out_arg]);
        let run = import(&args);
        assert_eq!(run.status.code(), Some(2), "{args:?}: {}", stdout(&run));
        let message = stderr(&run);
        assert!(message.contains(expected), "{args:?}: {message}");
        assert!(!out.exists(), "{args:?} left an output");
    }
}

#[test]
fn a_video_written_by_ffmpeg_imports_frame_for_frame_at_its_container_times() {
    let dir = tempfile::tempdir().expect("temp dir");
    let frames = dir.path().join("frames");
    std::fs::create_dir(&frames).expect("mkdir");
    let (width, height) = (64u32, 48u32);
    let pictures: Vec<image::GrayImage> = (0..6u32)
        .map(|k| {
            image::GrayImage::from_fn(width, height, |x, y| {
                image::Luma([((x * 3 + y * 5 + k * 40) % 256) as u8])
            })
        })
        .collect();
    for (k, picture) in pictures.iter().enumerate() {
        picture
            .save(frames.join(format!("{:04}.png", k + 1)))
            .expect("frame");
    }
    let video = dir.path().join("flight.mkv");
    // FFmpeg writes it (lossless FFV1, 5 frames a second): a writer no one here wrote.
    let encoded = Command::new("ffmpeg")
        .args(["-loglevel", "error", "-framerate", "5", "-i"])
        .arg(frames.join("%04d.png"))
        .args(["-c:v", "ffv1", "-pix_fmt", "gray"])
        .arg(&video)
        .output()
        .expect("ffmpeg is installed by scripts/setup.sh");
    assert!(encoded.status.success(), "ffmpeg: {}", stderr(&encoded));
    let camera = dir.path().join("cam.yaml");
    std::fs::write(
        &camera,
        format!("sensor_type: camera\nrate_hz: 5\nresolution: [{width}, {height}]\ncamera_model: pinhole\nintrinsics: [60, 60, 32, 24]\ndistortion_model: radtan\ndistortion_coefficients: [0, 0, 0, 0]\nT_BS: [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]\n"),
    )
    .expect("camera");
    let ulog = sample("sample_px4_events.ulg");
    let start_us = reference(&ulog)["start_us"].as_i64().expect("start");
    let out = dir.path().join("run");
    let import_frames = |frames: &Path| {
        import(&[
            ulog.to_str().expect("path"),
            "--frames",
            frames.to_str().expect("path"),
            "--video-offset",
            "12",
            "--handoff-at",
            "15",
            "--camera",
            camera.to_str().expect("path"),
            "--out",
            out.to_str().expect("path"),
        ])
    };
    let run = import_frames(&video);
    assert!(run.status.success(), "{}", stderr(&run));
    let index = std::fs::read_to_string(out.join("cam0/data.csv")).expect("frames");
    let rows: Vec<(i64, String)> = index
        .lines()
        .skip(1)
        .map(|l| {
            let (t, name) = l.split_once(',').expect("two fields");
            (t.parse().expect("stamp"), name.to_string())
        })
        .collect();
    assert_eq!(rows.len(), pictures.len(), "one row per frame");
    for (k, (t_ns, name)) in rows.iter().enumerate() {
        assert_eq!(
            *t_ns,
            start_us * 1000 + 12_000_000_000 + k as i64 * 200_000_000,
            "frame {k}'s stamp"
        );
        let read = image::open(out.join("cam0/data").join(name))
            .expect("frame")
            .into_luma8();
        assert!(read == pictures[k], "frame {k}'s pixels");
    }
    // Not a video: named as such, nothing written.
    std::fs::remove_dir_all(&out).expect("rm");
    let fake = dir.path().join("notes.mkv");
    std::fs::write(&fake, "not a video\n").expect("write");
    let refused = import_frames(&fake);
    assert_eq!(refused.status.code(), Some(2));
    assert!(
        stderr(&refused).contains("FFmpeg cannot open it as a video"),
        "{}",
        stderr(&refused)
    );
    assert!(!out.exists() && !dir.path().join("run.partial").exists());
}
