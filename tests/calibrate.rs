//! `vanspr calibrate` on a manoeuvring run, and `vanspr fly` taking the written file's offset,
//! mount and sigmas on a straight run of the same camera.

use std::path::Path;

use crate::util::*;

/// A 40 s cruise at 2,000 ft over known points, one camera (every flight's mean latency the
/// same), with `extra` profile keys.
fn simulate(dir: &Path, name: &str, seed: u64, extra: &str) -> std::path::PathBuf {
    simulate_with(dir, name, seed, extra, "")
}

/// [`simulate`] with `landmarks` keys added to its `[landmarks]` table.
fn simulate_with(
    dir: &Path,
    name: &str,
    seed: u64,
    extra: &str,
    landmarks: &str,
) -> std::path::PathBuf {
    let scenario = dir.join(format!("{name}.toml"));
    std::fs::write(
        &scenario,
        format!("format = \"vanspr-scenario/1\"\nname = \"{name}\"\nseed = {seed}\n[profile]\nkind = \"cruise\"\nlat_deg = 35.68\nlon_deg = -120.75\nground_h_m = 250.0\ntrack_deg = 30.0\nagl_ft = 2000.0\nduration_s = 40.0\n{extra}\n[imu]\ngrade = \"hg1700\"\n[landmarks]\nlatency_flight_sigma_s = 0.0\n{landmarks}\n"),
    )
    .expect("scenario");
    let log = dir.join(name);
    let sim = vanspr(&[
        "sim",
        scenario.to_str().expect("utf-8"),
        "--out",
        log.to_str().expect("utf-8"),
        "--quiet",
    ]);
    assert!(sim.status.success(), "{}", stderr(&sim));
    log
}

/// `vanspr calibrate --log LOG --out FILE EXTRA...`, which must succeed; the file it wrote.
fn calibrate(log: &Path, file: &Path, extra: &[&str]) -> vanspr_runlog::CameraSensor {
    let mut args = vec![
        "calibrate",
        "--log",
        log.to_str().expect("utf-8"),
        "--out",
        file.to_str().expect("utf-8"),
        "--quiet",
    ];
    args.extend_from_slice(extra);
    let out = vanspr(&args);
    assert!(out.status.success(), "{}", stderr(&out));
    vanspr_runlog::CameraSensor::read(file).expect("a valid camera file")
}

/// `vanspr fly --update landmarks` of `log` into `out`, which must succeed; its summary.
fn fly_landmarks(log: &Path, out: &Path) -> serde_json::Value {
    let fly = vanspr(&[
        "fly",
        "--log",
        log.to_str().expect("utf-8"),
        "--update",
        "landmarks",
        "--out",
        out.to_str().expect("utf-8"),
        "--quiet",
    ]);
    assert!(fly.status.success(), "{}", stderr(&fly));
    summary(out)
}

/// Remove the lines of the log's `cam0/sensor.yaml` that start with any of `keys`.
fn remove_camera_keys(log: &Path, keys: &[&str]) {
    let path = log.join("cam0/sensor.yaml");
    let text = std::fs::read_to_string(&path).expect("sensor");
    let kept: String = text
        .lines()
        .filter(|l| !keys.iter().any(|k| l.starts_with(k)))
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(&path, kept).expect("write");
}

/// With the stamp jitter unstated and taken as zero, a four-cycle wing rock ended
/// the offset at -0.0685 ± 0.0005 s against -0.0770 s (16.8 sigma). Learned from the frames, the
/// jitter comes out near the simulated 44 ms and the offset inside its sigma. While the
/// per-point gate dropped the points of late frames, the jitter learned was 26 ms and the
/// offset 2.1 sigma off; gated after each frame's own stamp error, 36 ms and 1.1 sigma; with
/// each frame counted once (not by the square of its sharpness), 41.6 ms and 0.3 sigma, used
/// as 44.6 ms with the learned variance's own uncertainty carried (Student's t). Where
/// the latency is fixed the frames say the jitter is zero, and what is left is the thesis's
/// prior of ten frames against the flight's 120: at most 44 ms x sqrt(10 / 130) = 12.2 ms.
#[test]
fn an_unstated_jitter_is_learned_and_the_offset_stays_consistent() {
    let dir = tempfile::tempdir().expect("dir");
    let wing_rock = "wing_rock = { amplitude_deg = 10.0, period_s = 4.0, cycles = 4.0 }";
    for (name, landmarks, jitter_range) in [
        ("jittered", "", 0.03..0.06),
        ("fixed", "latency_jitter_s = 0.0", 0.0..0.0125),
    ] {
        let log = simulate_with(dir.path(), name, 21, wing_rock, landmarks);
        remove_camera_keys(&log, &["timeshift_cam_imu", "timestamp_jitter_s"]);
        let s = fly_landmarks(&log, &dir.path().join(format!("{name}-out")));
        let jitter = &s["options"]["update"]["timestamp_jitter"];
        let used = jitter["used_s"].as_f64().expect("used");
        let offset = &s["calibration"]["time_offset"];
        let normalized = offset["error_ms"].as_f64().expect("error") * 1e-3
            / offset["sigma_s"].as_f64().expect("sigma");
        eprintln!("{name}: jitter learned {used:.4} s, offset {offset}");
        assert_eq!(jitter["stated"], serde_json::Value::Null);
        assert!(jitter_range.contains(&used), "{name}: learned {used}");
        assert!(
            normalized.abs() < 3.0,
            "{name}: offset {normalized:.1} sigma off"
        );
    }
}

#[test]
fn a_calibration_from_a_wing_rock_carries_to_a_straight_run() {
    let dir = tempfile::tempdir().expect("dir");
    let rock = simulate(
        dir.path(),
        "rock",
        21,
        "wing_rock = { amplitude_deg = 10.0, period_s = 4.0, cycles = 4.0 }",
    );
    // The offset is learned from nothing: no timeshift_cam_imu in the log's camera file.
    remove_camera_keys(&rock, &["timeshift_cam_imu"]);
    let file = dir.path().join("cam0.yaml");
    let calibrated = calibrate(&rock, &file, &[]);
    let truth = vanspr_runlog::RunLog::read(&rock)
        .expect("log")
        .truth
        .and_then(|t| t.calibration)
        .expect("calibration truth");
    let (tau, sigma) = (
        calibrated.timeshift_cam_imu_s.expect("offset"),
        calibrated.timeshift_cam_imu_sigma_s.expect("sigma"),
    );
    let true_tau = truth.timeshift_cam_imu_s.expect("true offset");
    eprintln!("offset {tau:.4} ± {sigma:.4} s against {true_tau:.4} s");
    assert!(
        (tau - true_tau).abs() < 3.0 * sigma && sigma < 0.01,
        "{tau} ± {sigma} vs {true_tau}"
    );
    let mount_sigma = calibrated.t_bs_rotation_sigma_deg.expect("mount sigma");
    assert!(
        mount_sigma.iter().all(|s| *s > 0.0 && *s < 0.2),
        "{mount_sigma:?}"
    );
    // A flight-to-flight spread of the mean latency enters the stated sigma, root-sum-square.
    let widened = calibrate(
        &rock,
        &dir.path().join("cam0-spread.yaml"),
        &["--between-flights-sigma-s", "0.015"],
    )
    .timeshift_cam_imu_sigma_s
    .expect("sigma");
    assert!(
        (widened - sigma.hypot(0.015)).abs() < 1e-12,
        "{widened} vs {sigma}"
    );

    // A straight run of the same camera, flown with the calibrated file in place of its own.
    let straight = simulate(dir.path(), "straight", 22, "");
    std::fs::copy(&file, straight.join("cam0/sensor.yaml")).expect("install the calibration");
    let s = fly_landmarks(&straight, &dir.path().join("flown"));
    let offset = &s["calibration"]["time_offset"];
    let (error_ms, sigma_s) = (
        offset["error_ms"].as_f64().expect("error"),
        offset["sigma_s"].as_f64().expect("sigma"),
    );
    eprintln!(
        "straight: offset error {error_ms:.1} ms, sigma {:.1} ms; {}",
        sigma_s * 1e3,
        s["endgame"]
    );
    assert!(
        sigma_s <= sigma + 1e-9,
        "the stated sigma is the prior: {sigma_s} > {sigma}"
    );
    assert!(
        error_ms.abs() < 3e3 * sigma_s,
        "{error_ms} ms against {sigma_s} s"
    );
    let along = s["endgame"]["along_track_m"].as_f64().expect("along").abs();
    let floor = s["endgame_floor"]["along_track_m"].as_f64().expect("floor");
    assert!(
        along < (1.2 * floor).max(1.0) * 3.0,
        "along track {along:.2} m, floor {floor:.2} m"
    );
}
