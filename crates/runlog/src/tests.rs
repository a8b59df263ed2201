//! Round trips and the defined behaviour for each kind of bad input.

use std::path::Path;

use nalgebra::{Matrix3, Rotation3, Vector3};

use crate::*;

fn sample_log(dir: &Path) -> RunLog {
    let handoff_ns = 1_000_000_000;
    let samples = (1..=200)
        .map(|k| ImuSample {
            t_ns: handoff_ns + k * 10_000_000,
            interval_start_ns: handoff_ns + (k - 1) * 10_000_000,
            // Values that print long in decimal, to exercise the round trip.
            w_radps: Vector3::new(0.1 + 0.2, -1e-300 * k as f64, 7.292115e-5 / 3.0),
            f_mps2: Vector3::new(1.0 / 3.0, -2.0f64.sqrt(), -9.806_65 - k as f64 * 1e-12),
        })
        .collect();
    let mount = Rotation3::from_euler_angles(0.01, -0.2, 1.5);
    let imu_sensor = ImuSensor {
        rate_hz: 100.0,
        t_bs: RigidTransform {
            rot_s_to_b: *mount.matrix(),
            translation_m: Vector3::new(0.3, -0.1, 0.05),
        },
        gyroscope_noise_density: 8.726_646e-5,
        gyroscope_random_walk: 0.0,
        accelerometer_noise_density: 9.5e-3,
        accelerometer_random_walk: 0.0,
        gyroscope_bias_sigma: Some(4.848e-6),
        gyroscope_bias_tau: Some(7200.0),
        accelerometer_bias_sigma: Some(0.0098),
        accelerometer_bias_tau: Some(7200.0),
        gyroscope_scale_factor_ppm: Some(150.0),
        accelerometer_scale_factor_ppm: None,
        gyroscope_range: None,
        accelerometer_range: None,
    };
    let camera = CameraStream {
        sensor: CameraSensor {
            rate_hz: 3.0,
            resolution: [800, 533],
            intrinsics: [1170.3, 1170.3, 399.5, 266.0],
            distortion_coefficients: vec![-0.17362, 0.20613, 0.00116, 0.000014, 0.0],
            t_bs: RigidTransform::identity(),
            timeshift_cam_imu_s: Some(-0.077),
            timestamp_jitter_s: Some(0.044),
            timeshift_cam_imu_sigma_s: Some(0.004),
            t_bs_rotation_sigma_deg: Some([0.05, 0.06, 0.07]),
        },
        frames: vec![
            FrameRef {
                t_ns: handoff_ns + 333_333_333,
                filename: "1333333333.png".into(),
            },
            FrameRef {
                t_ns: handoff_ns + 666_666_667,
                filename: "1666666667.png".into(),
            },
        ],
        landmarks: Some(vec![LandmarkObservation {
            t_ns: handoff_ns + 333_333_333,
            id: 7,
            lat_deg: 34.9,
            lon_deg: -117.9,
            h_m: 700.125,
            u_px: 401.25,
            v_px: 100.0 / 3.0,
        }]),
        landmark_accuracy: Some(LandmarkAccuracy {
            pixel_sigma_px: 0.7,
            ..LandmarkAccuracy::default()
        }),
    };
    let truth = Truth {
        tspi: vec![TruthSample {
            t_ns: handoff_ns,
            lat_deg: 34.9 + 1e-9,
            lon_deg: -117.9,
            h_m: 1250.0,
            v_ned_mps: Vector3::new(-60.0, -55.0, 8.0),
            rpy_deg: Vector3::new(0.0, -8.0, 222.0),
        }],
        imu_errors: Some(vec![ImuErrorSample {
            t_ns: handoff_ns,
            bg_radps: Vector3::new(1e-6, 2e-6, -3e-6),
            ba_mps2: Vector3::new(0.01, 0.0, -0.005),
        }]),
        calibration: Some(TruthCalibration {
            timeshift_cam_imu_s: Some(-0.06),
            camera_mount_rotation_deg: Some([0.1, -0.2, 0.3]),
            map_shift_ne_m: Some([1.5, -0.5]),
            dem_bias_m: Some(-3.2),
            gyro_scale_factor: None,
            accel_scale_factor: None,
            baro_scale: Some(-0.012),
        }),
        map_vertical: Some(vec![MapVerticalSample {
            t_ns: handoff_ns + 1,
            down_m: 0.75,
        }]),
        baro_bias: Some(vec![BaroBiasSample {
            t_ns: handoff_ns + 50_000_000,
            bias_m: -31.25,
        }]),
    };
    RunLog {
        dir: dir.to_path_buf(),
        run: RunToml {
            format: RUN_FORMAT.into(),
            name: "unit".into(),
            epoch: Epoch::Gps,
            init: Handoff {
                timestamp_ns: handoff_ns,
                lat_deg: 34.9,
                lon_deg: -117.9,
                h_m: 1250.0,
                vel_ned_mps: [-60.0, -55.0, 8.0],
                rpy_deg: [0.0, -8.0, 222.0],
                sigma_pos_ned_m: [15.0, 15.0, 15.0],
                sigma_vel_ned_mps: [1.0, 1.0, 1.0],
                sigma_rpy_deg: [0.2, 0.2, 0.5],
            },
        },
        imu: ImuStream {
            sensor: imu_sensor,
            samples,
            gaps: vec![],
        },
        camera: Some(camera),
        baro: Some(BaroStream {
            sensor: BaroSensor {
                rate_hz: 20.0,
                measurement: BaroMeasurement::PressureAltitude,
                altitude_noise_m: 0.4,
                bias_sigma_m: 30.0,
                bias_tau_s: 3600.0,
                scale_sigma: Some(0.02),
            },
            samples: (1..=100)
                .map(|k| BaroSample {
                    t_ns: handoff_ns + k * 50_000_000,
                    pressure_altitude_m: 1200.0 + 1.0 / 3.0 - k as f64 * 0.1,
                })
                .collect(),
        }),
        truth: Some(truth),
        problems: vec![],
    }
}

/// A written sample log with its frame images present.
fn written_log() -> (tempfile::TempDir, RunLog) {
    let dir = tempfile::tempdir().expect("temp dir");
    let log = sample_log(dir.path());
    log.write(dir.path()).expect("write");
    for frame in &log.camera.as_ref().expect("camera").frames {
        std::fs::write(dir.path().join("cam0/data").join(&frame.filename), b"png").expect("frame");
    }
    (dir, log)
}

fn replace_line(path: &Path, line: usize, text: &str) {
    let content = std::fs::read_to_string(path).expect("read");
    let mut lines: Vec<&str> = content.lines().collect();
    lines[line - 1] = text;
    std::fs::write(path, lines.join("\n") + "\n").expect("write");
}

fn read_err(dir: &Path) -> Error {
    RunLog::read(dir).expect_err("the log should be rejected")
}

#[test]
fn a_written_log_reads_back_identical_to_the_bit() {
    let (dir, log) = written_log();
    let back = RunLog::read(dir.path()).expect("read");
    assert_eq!(back, log);
    assert!(back.problems.is_empty(), "{:?}", back.problems);
}

#[test]
fn missing_required_files_are_named() {
    let (dir, _) = written_log();
    std::fs::remove_file(dir.path().join("imu0/data.csv")).expect("rm");
    let err = read_err(dir.path());
    assert_eq!(err.kind(), ErrorKind::MissingFile);
    assert!(
        err.to_string().ends_with("imu0/data.csv: file not found"),
        "{err}"
    );

    let (dir, _) = written_log();
    std::fs::remove_file(dir.path().join("cam0/sensor.yaml")).expect("rm");
    let err = read_err(dir.path());
    assert_eq!(err.kind(), ErrorKind::MissingFile);
    assert!(err.path().ends_with("cam0/sensor.yaml"));

    assert_eq!(
        read_err(&dir.path().join("nope")).kind(),
        ErrorKind::MissingFile
    );
}

#[test]
fn a_log_without_camera_or_truth_is_valid() {
    let (dir, _) = written_log();
    std::fs::remove_dir_all(dir.path().join("cam0")).expect("rm");
    std::fs::remove_dir_all(dir.path().join("truth")).expect("rm");
    let log = RunLog::read(dir.path()).expect("read");
    assert!(log.camera.is_none() && log.truth.is_none());
}

#[test]
fn a_wrong_header_says_what_was_expected() {
    let (dir, _) = written_log();
    replace_line(
        &dir.path().join("imu0/data.csv"),
        1,
        "#timestamp,wx,wy,wz,ax,ay,az",
    );
    let err = read_err(dir.path());
    assert_eq!((err.kind(), err.line()), (ErrorKind::Header, Some(1)));
    assert!(
        err.message()
            .contains("expected `#timestamp [ns],w_RS_S_x [rad s^-1]"),
        "{err}"
    );
}

#[test]
fn nan_and_garbage_name_line_and_field() {
    let (dir, _) = written_log();
    let path = dir.path().join("imu0/data.csv");
    replace_line(&path, 43, "1420000000,0,0,NaN,0,0,-9.8");
    let err = read_err(dir.path());
    assert_eq!((err.kind(), err.line()), (ErrorKind::NotFinite, Some(43)));
    assert!(
        err.to_string()
            .contains("imu0/data.csv:43: field `w_RS_S_z [rad s^-1]` is NaN"),
        "{err}"
    );

    replace_line(&path, 43, "1420000000,0,0,zero,0,0,-9.8");
    let err = read_err(dir.path());
    assert_eq!((err.kind(), err.line()), (ErrorKind::Parse, Some(43)));

    replace_line(&path, 43, "1420000000,0,0,0,0,0");
    assert!(read_err(dir.path())
        .message()
        .contains("expected 7 fields, got 6"));
}

#[test]
fn timestamps_going_backwards_are_an_error_with_the_line() {
    let (dir, _) = written_log();
    replace_line(
        &dir.path().join("imu0/data.csv"),
        11,
        "1050000000,0,0,0,0,0,-9.8",
    );
    let err = read_err(dir.path());
    assert_eq!((err.kind(), err.line()), (ErrorKind::Timestamp, Some(11)));
    assert!(
        err.message().starts_with("timestamp goes backwards"),
        "{err}"
    );
}

#[test]
fn a_repeated_row_is_dropped_but_a_conflicting_repeat_is_an_error() {
    let (dir, _) = written_log();
    let path = dir.path().join("imu0/data.csv");
    let content = std::fs::read_to_string(&path).expect("read");
    let line5 = content.lines().nth(4).expect("line 5").to_string();
    replace_line(&path, 6, &line5);
    // Line 6 now repeats line 5, so sample 5 (t = 1.05 s) is gone and line 7 spans 20 ms.
    let log = RunLog::read(dir.path()).expect("read");
    assert_eq!(log.imu.samples.len(), 199);
    assert!(log
        .problems
        .iter()
        .any(|p| p.line == Some(6) && p.message == "duplicate row dropped"));
    assert_eq!(log.imu.gaps, vec![(1_040_000_000, 1_060_000_000)]);

    let conflicting = line5.replacen(",0.30000000000000004,", ",0.5,", 1);
    replace_line(&path, 6, &conflicting);
    let err = read_err(dir.path());
    assert_eq!((err.kind(), err.line()), (ErrorKind::Timestamp, Some(6)));
}

#[test]
fn gaps_are_reported_and_the_row_spans_the_gap() {
    let (dir, _) = written_log();
    let path = dir.path().join("imu0/data.csv");
    let content = std::fs::read_to_string(&path).expect("read");
    let kept: Vec<&str> = content
        .lines()
        .enumerate()
        .filter(|(i, _)| !(20..30).contains(i))
        .map(|(_, l)| l)
        .collect();
    std::fs::write(&path, kept.join("\n")).expect("write");
    let log = RunLog::read(dir.path()).expect("read");
    assert_eq!(log.imu.gaps.len(), 1);
    let after_gap = log
        .imu
        .samples
        .iter()
        .find(|s| s.dt_s() > 0.015)
        .expect("gap sample");
    assert!(
        (after_gap.dt_s() - 0.11).abs() < 1e-12,
        "{}",
        after_gap.dt_s()
    );
    assert!(log
        .problems
        .iter()
        .any(|p| p.message.starts_with("gap of 110.0 ms")));
}

#[test]
fn rows_before_the_handoff_are_skipped_and_the_first_interval_starts_at_it() {
    let (dir, mut log) = written_log();
    log.run.init.timestamp_ns = 1_015_000_000;
    log.run.write(&dir.path().join("run.toml")).expect("write");
    let back = RunLog::read(dir.path()).expect("read");
    assert_eq!(back.imu.samples[0].t_ns, 1_020_000_000);
    assert_eq!(back.imu.samples[0].interval_start_ns, 1_015_000_000);
    assert!(back
        .problems
        .iter()
        .any(|p| p.message.starts_with("1 rows at or before the handoff")));
}

#[test]
fn a_non_identity_mount_round_trips_and_a_bad_one_is_rejected() {
    let (dir, log) = written_log();
    let back = RunLog::read(dir.path()).expect("read");
    assert!(!back.imu.sensor.t_bs.is_identity());
    assert_eq!(back.imu.sensor.t_bs, log.imu.sensor.t_bs);

    let yaml = dir.path().join("imu0/sensor.yaml");
    let text = std::fs::read_to_string(&yaml).expect("read");
    let scaled = text.replacen("data: [", "data: [2.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]\n  old: [", 1);
    std::fs::write(&yaml, scaled).expect("write");
    let err = read_err(dir.path());
    assert_eq!(err.kind(), ErrorKind::Invalid);
    assert!(err.message().contains("not a proper rotation"), "{err}");
}

#[test]
fn euroc_yaml_with_an_opencv_directive_and_list_rows_reads() {
    let dir = tempfile::tempdir().expect("dir");
    let path = dir.path().join("sensor.yaml");
    std::fs::write(&path, "%YAML:1.0\nsensor_type: imu\nrate_hz: 200\nT_BS: [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]\ngyroscope_noise_density: 1.6968e-04\ngyroscope_random_walk: 1.9393e-05\naccelerometer_noise_density: 2.0e-3\naccelerometer_random_walk: 3.0e-3\n").expect("write");
    let imu = ImuSensor::read(&path).expect("read");
    assert_eq!(imu.rate_hz, 200.0);
    assert_eq!(imu.t_bs.rot_s_to_b, Matrix3::identity());
    assert!(imu.gyroscope_bias_tau.is_none());
}

#[test]
fn a_newer_run_format_is_refused_by_version() {
    let (dir, _) = written_log();
    let path = dir.path().join("run.toml");
    let text = std::fs::read_to_string(&path)
        .expect("read")
        .replace("vanspr-run/1", "vanspr-run/2");
    std::fs::write(&path, text).expect("write");
    let err = read_err(dir.path());
    assert_eq!(err.kind(), ErrorKind::Version);
    assert!(err.message().contains("this vanspr reads \"vanspr-run/1\""));
}

#[test]
fn run_toml_typos_and_bad_sigmas_are_caught() {
    let (dir, _) = written_log();
    let path = dir.path().join("run.toml");
    let good = std::fs::read_to_string(&path).expect("read");
    std::fs::write(&path, good.replace("lat_deg", "latitude_deg")).expect("write");
    let err = read_err(dir.path());
    assert_eq!(err.kind(), ErrorKind::Parse);
    assert!(err.line().is_some(), "{err}");
    std::fs::write(
        &path,
        good.replace("sigma_pos_ned_m = [15.0", "sigma_pos_ned_m = [-15.0"),
    )
    .expect("write");
    assert!(read_err(dir.path())
        .message()
        .contains("sigma_pos_ned_m must be positive"));
}

#[test]
fn missing_frame_images_are_a_problem_not_an_error() {
    let (dir, _) = written_log();
    std::fs::remove_file(dir.path().join("cam0/data/1666666667.png")).expect("rm");
    let log = RunLog::read(dir.path()).expect("read");
    assert_eq!(log.camera.as_ref().expect("camera").frames.len(), 2);
    assert!(log
        .problems
        .iter()
        .any(|p| p.message.starts_with("1 listed frames are missing")));
}

#[test]
fn check_report_counts_what_the_log_holds() {
    let (dir, _) = written_log();
    let report = check::report(&RunLog::read(dir.path()).expect("read"));
    assert_eq!(report.imu.count, 200);
    assert!((report.duration_s - 2.0).abs() < 1e-12);
    assert!((report.imu.measured_rate_hz - 100.0).abs() < 1e-9);
    assert_eq!(report.frames.as_ref().map(|f| f.count), Some(2));
    assert_eq!(report.landmarks, Some((1, 1)));
    let text = report.to_string();
    assert!(text.contains("200 samples over 1.990 s"), "{text}");
    assert!(text.contains("no problems found"), "{text}");
}

#[test]
fn solution_files_round_trip() {
    let dir = tempfile::tempdir().expect("dir");
    let pose = TruthSample {
        t_ns: 5,
        lat_deg: 0.1 + 0.2,
        lon_deg: -117.9,
        h_m: 1e-7,
        v_ned_mps: Vector3::new(1.0, 2.0, 3.0),
        rpy_deg: Vector3::new(0.5, -0.25, 359.9),
    };
    let rows = vec![solution::NavRow {
        pose,
        sigma_ned_m: Vector3::new(15.0, 14.0, 3.0),
    }];
    let path = dir.path().join("out/nav.csv");
    solution::write_nav(&path, &rows).expect("write");
    assert_eq!(solution::read_nav(&path).expect("read"), rows);

    // updates.csv reads back as written: counts, flags, a NaN NIS, a reason's commas as ';'.
    let update = |t_ns: i64, nis: f64, reason: &str| solution::UpdateRow {
        t_ns,
        mode: "tight".into(),
        matches: 42,
        inliers: 17,
        nis,
        dof: 34,
        accepted: nis.is_finite(),
        reason: reason.into(),
        residual_rms_px: 0.75,
        correction_m: 3.5,
        diverged: false,
    };
    let updates = vec![
        update(1_000, 12.5, ""),
        update(2_000, f64::NAN, "h1 12 votes, 9 inliers: refused"),
    ];
    let path = dir.path().join("out/updates.csv");
    solution::write_updates(&path, &updates).expect("write");
    let back = solution::read_updates(&path).expect("read");
    assert_eq!(back[0], updates[0]);
    assert!(back[1].nis.is_nan() && !back[1].accepted);
    assert_eq!(back[1].reason, "h1 12 votes; 9 inliers: refused");
    assert_eq!(
        (back[1].t_ns, back[1].inliers, back[1].dof),
        (2_000, 17, 34)
    );

    let table = solution::StatesTable {
        columns: vec!["a [m]".into()],
        rows: vec![(1, vec![1.0, 2.0])],
    };
    let err = table
        .write(&dir.path().join("states.csv"))
        .expect_err("mismatched row");
    assert_eq!(err.kind(), ErrorKind::Invalid);
}

#[test]
fn truth_interpolates_across_the_yaw_wrap() {
    let sample = |t_ns, yaw| TruthSample {
        t_ns,
        lat_deg: 0.0,
        lon_deg: 0.0,
        h_m: 0.0,
        v_ned_mps: Vector3::zeros(),
        rpy_deg: Vector3::new(0.0, 0.0, yaw),
    };
    let truth = Truth {
        tspi: vec![sample(0, 359.0), sample(10, 3.0)],
        imu_errors: None,
        calibration: None,
        map_vertical: None,
        baro_bias: None,
    };
    let mid = truth.at(5).expect("inside");
    assert!((mid.rpy_deg.z - 361.0).abs() < 1e-12, "{}", mid.rpy_deg.z);
    assert!(truth.at(11).is_none() && truth.at(-1).is_none());
    assert_eq!(truth.at(10).expect("end").rpy_deg.z, 3.0);
}

#[test]
fn a_landmark_only_log_needs_no_images() {
    let (dir, _) = written_log();
    for name in ["1333333333.png", "1666666667.png"] {
        std::fs::remove_file(dir.path().join("cam0/data").join(name)).expect("rm");
    }
    let log = RunLog::read(dir.path()).expect("read");
    assert!(log.problems.is_empty(), "{:?}", log.problems);
    std::fs::remove_file(dir.path().join("cam0/landmarks.csv")).expect("rm");
    let log = RunLog::read(dir.path()).expect("read");
    assert!(log
        .problems
        .iter()
        .any(|p| p.message.starts_with("2 listed frames are missing")));
}

/// The IMU rows of a written sample log, header first, for tests that damage them.
fn imu_lines(dir: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(dir.join("imu0/data.csv")).expect("read");
    text.lines().map(str::to_string).collect()
}

fn write_imu_lines(dir: &Path, lines: &[String], final_newline: bool) {
    let mut text = lines.join("\n");
    if final_newline {
        text.push('\n');
    }
    std::fs::write(dir.join("imu0/data.csv"), text).expect("write");
}

/// One field of 1e12 (or 1e4 m/s^2, 1,000 g) is no measurement: the row is dropped, named by
/// line and field, and the next row spans its interval as after any gap.
#[test]
fn an_imu_value_beyond_the_sensors_range_drops_its_row() {
    for (column, value, unit) in [(1usize, "1e12", "rad/s"), (6, "1e4", "m/s^2")] {
        let (dir, _) = written_log();
        let mut lines = imu_lines(dir.path());
        let mut fields: Vec<String> = lines[50].split(',').map(str::to_string).collect();
        fields[column] = value.into();
        lines[50] = fields.join(",");
        write_imu_lines(dir.path(), &lines, true);
        let log = RunLog::read(dir.path()).expect("the log is still usable");
        assert_eq!(log.imu.samples.len(), 199, "{value}");
        let problem = log
            .problems
            .iter()
            .find(|p| p.message.contains("beyond"))
            .unwrap_or_else(|| panic!("no range problem: {:?}", log.problems));
        assert_eq!(problem.line, Some(51));
        let printed = format!("= {} {unit}", value.parse::<f64>().expect("number"));
        assert!(problem.message.contains(&printed), "{problem}");
        assert_eq!(log.imu.gaps.len(), 1, "the next row spans the dropped one");
        assert!(log.imu.samples.iter().all(|s| s.w_radps.x.abs() < 1.0));
    }
}

/// A stated range replaces the default: 12 m/s^2 is kept under the default 100 g and dropped
/// under a stated 10.5 m/s^2.
#[test]
fn a_stated_imu_range_is_used() {
    let (dir, mut log) = written_log();
    let mut lines = imu_lines(dir.path());
    let mut fields: Vec<String> = lines[80].split(',').map(str::to_string).collect();
    fields[4] = "12.0".into();
    lines[80] = fields.join(",");
    write_imu_lines(dir.path(), &lines, true);
    assert_eq!(
        RunLog::read(dir.path()).expect("read").imu.samples.len(),
        200
    );
    log.imu.sensor.accelerometer_range = Some(10.5);
    log.imu
        .sensor
        .write(&dir.path().join("imu0/sensor.yaml"))
        .expect("write");
    let back = RunLog::read(dir.path()).expect("read");
    assert_eq!(back.imu.sensor.accelerometer_range, Some(10.5));
    assert_eq!(back.imu.samples.len(), 199);
    assert!(back
        .problems
        .iter()
        .any(|p| p.line == Some(81) && p.message.contains("range of 10.5 m/s^2")));
}

/// A last line with no line end was cut while written: `-9.867` cut to `-9` parses, so the
/// row is not used and the cut is reported.
#[test]
fn a_last_imu_line_cut_short_is_not_read() {
    let (dir, _) = written_log();
    let mut lines = imu_lines(dir.path());
    let last = lines.len() - 1;
    let cut = lines[last].len() - 10;
    lines[last].truncate(cut);
    write_imu_lines(dir.path(), &lines, false);
    let log = RunLog::read(dir.path()).expect("read");
    assert_eq!(log.imu.samples.len(), 199);
    let problem = log
        .problems
        .iter()
        .find(|p| p.message.contains("no line end"))
        .expect("reported");
    assert_eq!(problem.line, Some(201));
    // A solution file cut the same way is refused: it is not the whole solution.
    let nav = dir.path().join("nav.csv");
    let rows = vec![solution::NavRow {
        pose: log.truth.as_ref().expect("truth").tspi[0],
        sigma_ned_m: Vector3::new(1.0, 2.0, 3.0),
    }];
    solution::write_nav(&nav, &rows).expect("write nav");
    let text = std::fs::read_to_string(&nav).expect("read nav");
    std::fs::write(&nav, &text[..text.len() - 3]).expect("cut nav");
    let err = solution::read_nav(&nav).expect_err("cut nav").to_string();
    assert!(err.contains("truncated"), "{err}");
}

/// Stamps in microseconds read as a 100,000 Hz stream: an error that names the unit.
#[test]
fn imu_stamps_in_microseconds_are_an_error() {
    let (dir, mut log) = written_log();
    log.run.init.timestamp_ns = 1_000_000;
    log.run.write(&dir.path().join("run.toml")).expect("write");
    let lines: Vec<String> = imu_lines(dir.path())
        .into_iter()
        .enumerate()
        .map(|(i, line)| {
            if i == 0 {
                return line;
            }
            let (t, rest) = line.split_once(',').expect("row");
            format!("{},{rest}", t.parse::<i64>().expect("stamp") / 1000)
        })
        .collect();
    write_imu_lines(dir.path(), &lines, true);
    let err = read_err(dir.path());
    assert_eq!(err.kind(), ErrorKind::Invalid);
    let text = err.to_string();
    assert!(
        text.contains("microseconds") && text.contains("imu0/data.csv"),
        "{text}"
    );
}

/// A final row at i64::MAX is a clock jump, not a 292-year sample: the stream ends before it.
#[test]
fn an_imu_clock_jump_ends_the_stream() {
    let (dir, _) = written_log();
    let mut lines = imu_lines(dir.path());
    let last = lines.len() - 1;
    let (_, rest) = lines[last].split_once(',').expect("row");
    lines[last] = format!("{},{rest}", i64::MAX);
    write_imu_lines(dir.path(), &lines, true);
    let log = RunLog::read(dir.path()).expect("read");
    assert_eq!(log.imu.samples.len(), 199);
    assert!(log.imu.samples.iter().all(|s| s.dt_s() < 0.02));
    let problem = log
        .problems
        .iter()
        .find(|p| p.message.contains("jump"))
        .expect("reported");
    assert_eq!(problem.line, Some(201));
    assert!(problem.message.contains("1 rows are not used"), "{problem}");
}

/// Frame stamps whose spacing contradicts `rate_hz` (µs read as ns) are a problem, named.
#[test]
fn frame_stamps_off_the_stated_rate_are_a_problem() {
    let (dir, mut log) = written_log();
    let camera = log.camera.as_mut().expect("camera");
    camera.landmarks = None;
    camera.frames = (0..8)
        .map(|k| FrameRef {
            t_ns: 1_000_333_333 + k * 333_333,
            filename: format!("{k}.png"),
        })
        .collect();
    std::fs::remove_file(dir.path().join("cam0/landmarks.csv")).expect("no landmarks");
    log.write(dir.path()).expect("write");
    let back = RunLog::read(dir.path()).expect("read");
    assert!(
        back.problems
            .iter()
            .any(|p| p.message.contains("frames are a median 0.333 ms apart")),
        "{:?}",
        back.problems
    );
    assert!(!written_log()
        .1
        .problems
        .iter()
        .any(|p| p.message.contains("median")));
}

#[test]
fn a_frame_outside_cam0_data_is_refused_by_line() {
    // Built from parts: the repository's own check refuses a literal path that climbs out.
    let climbing = ["..", "..", "..", "x.png"].join("/");
    for name in [climbing.as_str(), "/etc/passwd", "sub/123.png", ".."] {
        let text = format!("#timestamp [ns],filename\n1000,{name}\n");
        let err = parse::parse_frames(
            Path::new("run7/cam0/data.csv"),
            text.as_bytes(),
            false,
            &mut Vec::new(),
        )
        .expect_err("outside cam0/data");
        let message = err.to_string();
        assert!(
            message.contains("not a file name inside cam0/data/") && message.contains(":2"),
            "{name}: {message}"
        );
    }
    assert!(parse::is_plain_file_name("1403636579763555584.png"));
}

#[test]
fn a_barometer_in_static_pressure_reads_as_pressure_altitude() {
    let (dir, _) = written_log();
    let sensor = dir.path().join("baro0/sensor.yaml");
    let text = std::fs::read_to_string(&sensor).expect("read");
    std::fs::write(
        &sensor,
        text.replace("pressure_altitude", "static_pressure"),
    )
    .expect("write");
    let data = dir.path().join("baro0/data.csv");
    std::fs::write(
        &data,
        "#timestamp [ns],static_pressure [Pa]\n1050000000,101325\n1100000000,89874.6\n",
    )
    .expect("write");
    let log = RunLog::read(dir.path()).expect("read");
    let samples = &log.baro.expect("a barometer").samples;
    assert!(samples[0].pressure_altitude_m.abs() < 1e-9);
    assert!(
        (samples[1].pressure_altitude_m - 1000.0).abs() < 0.5,
        "{:?}",
        samples[1]
    );
    // A header for the other measurement than sensor.yaml states is refused on line 1.
    std::fs::write(&sensor, text).expect("write");
    let err = read_err(dir.path());
    assert_eq!(err.line(), Some(1), "{err}");
    assert!(err.to_string().contains("pressure_altitude [m]"), "{err}");
}

#[test]
fn implausible_barometer_values_are_named_by_line() {
    let (dir, _) = written_log();
    let data = dir.path().join("baro0/data.csv");
    replace_line(&data, 3, "1100000000,1013.25e3");
    let err = read_err(dir.path());
    assert_eq!(err.line(), Some(3), "{err}");
    assert!(err.to_string().contains("not an aircraft's"), "{err}");
    let (dir, _) = written_log();
    std::fs::remove_file(dir.path().join("baro0/sensor.yaml")).expect("rm");
    let err = read_err(dir.path());
    assert_eq!(err.kind(), ErrorKind::MissingFile, "{err}");
    assert!(err.to_string().contains("baro0/sensor.yaml"), "{err}");
}
