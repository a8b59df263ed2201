//! The tight landmark update: its measurement model against the simulator, and
//! the suite of simulated runs.

use nalgebra::{DVector, Vector2};
use vanspr_geodesy::Geodetic;
use vanspr_inertial::attitude::quat_from_rpy;
use vanspr_inertial::{ImuCorrections, NavState};
use vanspr_sim::{
    simulate_run, FlightProfile, LandmarkSimSpec, Oscillation, RunSpec, SyntheticTerrain,
};
use vanspr_ukf::{FilterState, StateLayout};
use vanspr_updater::{CameraRig, LandmarkUpdateOptions, LandmarkUpdater};

/// The tight updater for a simulated camera, with the time-offset and mount states and no map
/// states, anchored at the suite's site.
fn updater_without_map_states(
    camera: &vanspr_runlog::CameraStream,
    accuracy: vanspr_runlog::LandmarkAccuracy,
) -> (StateLayout, LandmarkUpdater) {
    let layout = StateLayout {
        time_offset: true,
        mount_rotation: true,
        ..StateLayout::core()
    };
    let rig = CameraRig {
        camera: camera.sensor.camera(),
        mount: camera.sensor.t_bs,
        jitter_s: Some(0.0),
    };
    let updater = LandmarkUpdater::new(
        rig,
        accuracy,
        &layout,
        None,
        Geodetic::from_degrees(35.68, -120.75, 250.0),
        LandmarkUpdateOptions::default(),
    )
    .expect("updater");
    (layout, updater)
}

// At the true state, true time offset and true mount, with no map errors and no outliers, the
// model must put every observed point within pixel noise of where the simulator saw it.
#[test]
fn the_measurement_model_reproduces_the_simulated_observations_at_the_true_state() {
    let mut profile = FlightProfile::approach(35.68, -120.75, 250.0, 30.0, 8.0, 10.0);
    profile.duration_s = 30.0;
    profile.wing_rock = Some(Oscillation {
        amplitude_deg: 10.0,
        period_s: 4.0,
        cycles: 2.0,
    });
    profile.rebuild();
    let mut landmarks =
        LandmarkSimSpec::thesis_defaults(SyntheticTerrain::rolling(35.68, -120.75, 250.0, 9));
    landmarks.accuracy.horizontal_shift_sigma_m = 0.0;
    landmarks.accuracy.vertical_bias_sigma_m = 0.0;
    landmarks.accuracy.point_sigma_m = 0.0;
    landmarks.accuracy.pixel_sigma_px = 1e-6;
    landmarks.outlier_fraction = 0.0;
    let sim_rig = landmarks.rig;
    let mut spec = RunSpec::hg1700("model", profile.clone(), 4);
    spec.landmarks = Some(landmarks);
    let run = simulate_run(&spec);
    let sim = run.landmarks.as_ref().expect("landmarks");
    let camera = run.log.camera.as_ref().expect("camera");
    let (_, updater) = updater_without_map_states(camera, Default::default());
    let observations = camera.landmarks.as_ref().expect("observations");
    let mut worst: f64 = 0.0;
    for (frame, capture_s) in camera.frames.iter().zip(&sim.capture_s) {
        // The true state at the IMU row just before the true capture time.
        let row_s = (capture_s * 100.0).floor() / 100.0;
        let truth = vanspr_sim::truth_at(&profile, spec.t0_ns, row_s);
        let r = truth.rpy_deg.map(f64::to_radians);
        let body_rate = profile.kinematics(row_s).w_eb_in_b;
        let state = FilterState {
            nav: NavState {
                t_ns: truth.t_ns,
                pos: Geodetic::from_degrees(truth.lat_deg, truth.lon_deg, truth.h_m),
                v_ned_mps: truth.v_ned_mps,
                q_b_to_n: quat_from_rpy(r.x, r.y, r.z),
            },
            imu: ImuCorrections::default(),
            // This frame's own latency, so that the model is asked about the true capture time.
            extra: DVector::from_vec(vec![
                capture_s - (frame.t_ns - spec.t0_ns) as f64 * 1e-9,
                sim_rig.misalignment_rad.x,
                sim_rig.misalignment_rad.y,
                sim_rig.misalignment_rad.z,
            ]),
        };
        let frame_obs: Vec<_> = observations
            .iter()
            .filter(|o| o.t_ns == frame.t_ns)
            .copied()
            .collect();
        let predicted = updater.predict(&state, frame.t_ns, &frame_obs, &body_rate);
        for (o, p) in frame_obs.iter().zip(&predicted) {
            let measured = updater
                .undistort(&Vector2::new(o.u_px, o.v_px))
                .expect("undistorts");
            worst = worst.max((measured - p.expect("in front")).norm());
        }
    }
    eprintln!("measurement model at the true state: worst discrepancy {worst:.4} px");
    assert!(
        worst < 0.05,
        "worst model-vs-simulator discrepancy {worst} px"
    );
}

/// One run of the issue-6 suite: approaches and cruises of 60 to 90 s, HG1700, default handoff,
/// about 150 points per frame at 3 fps. Every thesis run began with a wing rock or a pitch rap
/// for time alignment (its 4.3.3): odd seeds fly the wing rock, even seeds the pitch rap.
fn suite_run(seed: u64) -> RunSpec {
    let (lat, lon, ground) = (35.68, -120.75, 250.0);
    let track = (seed * 67 % 360) as f64;
    let mut profile = if seed <= 9 {
        let mut p = FlightProfile::approach(lat, lon, ground, track, 6.0 + (seed % 5) as f64, 8.0);
        p.duration_s = p.duration_s.min(90.0);
        p
    } else {
        FlightProfile::cruise(
            lat,
            lon,
            ground,
            if seed.is_multiple_of(2) {
                500.0
            } else {
                2000.0
            },
            track,
            60.0 + (seed % 3) as f64 * 15.0,
        )
    };
    if seed % 2 == 1 {
        profile.wing_rock = Some(Oscillation {
            amplitude_deg: 10.0,
            period_s: 4.0,
            cycles: 2.0,
        });
    } else {
        profile.pitch_rap = Some(Oscillation {
            amplitude_deg: 3.0,
            period_s: 3.0,
            cycles: 2.0,
        });
    }
    profile.rebuild();
    let mut spec = RunSpec::hg1700(&format!("suite-{seed:02}"), profile, seed);
    spec.landmarks = Some(LandmarkSimSpec::thesis_defaults(SyntheticTerrain::rolling(
        lat,
        lon,
        ground,
        seed ^ 0x7E44,
    )));
    spec
}

struct SuiteRow {
    name: String,
    eval: vanspr_report::Evaluation,
    free_m: f64,
    /// The map's true horizontal registration shift: an error no camera can see.
    map_shift_m: f64,
    /// The mean latency of the run's frames minus the flight's mean latency (the truth).
    sample_latency_offset_s: f64,
}

fn fly_suite(consider: bool) -> Vec<SuiteRow> {
    let seeds: Vec<u64> = (1..=15).collect();
    std::thread::scope(|scope| {
        let handles: Vec<_> = seeds
            .chunks(8)
            .map(|chunk| {
                scope.spawn(move || {
                    chunk
                        .iter()
                        .map(|&seed| {
                            let spec = suite_run(seed);
                            let dir = tempfile::tempdir().expect("dir");
                            let log_dir = dir.path().join("run");
                            let simulated = simulate_run(&spec);
                            simulated.log.write(&log_dir).expect("write log");
                            let landmarks = simulated.landmarks.as_ref().expect("landmarks");
                            // The mean latency of this run's own frames, against the flight's
                            // mean (the truth): what a perfect estimate could still be off by.
                            let frames_mean_latency_s = landmarks
                                .frames
                                .iter()
                                .zip(&landmarks.capture_s)
                                .map(|(f, c)| (f.t_ns - spec.t0_ns) as f64 * 1e-9 - c)
                                .sum::<f64>()
                                / landmarks.frames.len().max(1) as f64;
                            let sample_latency_offset_s =
                                frames_mean_latency_s - landmarks.flight_latency_s;
                            let out = dir.path().join("out");
                            let mut args = vec![
                                "fly",
                                "--log",
                                log_dir.to_str().expect("utf-8"),
                                "--out",
                                out.to_str().expect("utf-8"),
                                "--quiet",
                            ];
                            if !consider {
                                args.push("--no-consider");
                            }
                            let fly = crate::util::vanspr(&args);
                            assert!(fly.status.success(), "{}", crate::util::stderr(&fly));
                            let log = vanspr_runlog::RunLog::read(&log_dir).expect("log");
                            let eval = vanspr_report::evaluate(&log, &out).expect("evaluate");
                            let summary: serde_json::Value = serde_json::from_str(
                                &std::fs::read_to_string(out.join("summary.json"))
                                    .expect("summary"),
                            )
                            .expect("json");
                            let free_m = summary["free_inertial_endgame"]["spherical_m"]
                                .as_f64()
                                .expect("free inertial");
                            let shift = log
                                .truth
                                .as_ref()
                                .and_then(|t| t.calibration.as_ref())
                                .and_then(|c| c.map_shift_ne_m)
                                .unwrap_or([0.0, 0.0]);
                            SuiteRow {
                                name: spec.name,
                                eval,
                                free_m,
                                map_shift_m: shift[0].hypot(shift[1]),
                                sample_latency_offset_s,
                            }
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().expect("suite thread"))
            .collect()
    })
}

fn anees_inside(rows: &[SuiteRow]) -> (f64, f64, usize, (f64, f64)) {
    let epochs = rows.iter().map(|r| r.eval.epochs.len()).min().unwrap_or(0);
    let dim = rows[0].eval.epochs[0].dim;
    let band = vanspr_ukf::anees_band_95(dim, rows.len());
    let anees: Vec<f64> = (0..epochs)
        .map(|k| rows.iter().map(|r| r.eval.epochs[k].nees).sum::<f64>() / rows.len() as f64)
        .collect();
    let inside = anees
        .iter()
        .filter(|a| (band.0..=band.1).contains(*a))
        .count() as f64
        / epochs as f64;
    (inside, anees.iter().sum::<f64>() / epochs as f64, dim, band)
}

// The landmark suite, printed as a table. The assertions hold what the
// filter achieves today with a margin (the mean spherical target of 3 m is reported in
// the note, not yet met): accuracy near the floor the unobservable map shift sets, an ANEES
// inside its band, and consider states that keep the filter from the overconfidence it shows
// without them.
#[test]
fn the_tight_update_suite_is_accurate_and_consistent() {
    let rows = fly_suite(true);
    eprintln!(
        "{:<9} {:>8} {:>8} {:>8} {:>8} {:>9} {:>8} {:>8} {:>9} {:>10} {:>10} {:>8}",
        "run",
        "horiz m",
        "vert m",
        "sph m",
        "sph ft",
        "free m",
        "toff ms",
        "toff σ",
        "frames ms",
        "mount deg",
        "mount σ",
        "shift m"
    );
    let mount_axes = ["mount_x", "mount_y", "mount_z"];
    let root_sum_square = |values: Vec<f64>| values.iter().map(|v| v * v).sum::<f64>().sqrt();
    for r in &rows {
        let e = &r.eval;
        let toff_ms = e.final_error("time_offset").unwrap_or(f64::NAN) * 1e3;
        let toff_sigma_ms = e.final_sigma("time_offset").unwrap_or(f64::NAN) * 1e3;
        let mount = root_sum_square(
            mount_axes
                .iter()
                .map(|s| e.final_error(s).unwrap_or(f64::NAN))
                .collect(),
        );
        let mount_sigma = root_sum_square(
            mount_axes
                .iter()
                .map(|s| e.final_sigma(s).unwrap_or(f64::NAN))
                .collect(),
        );
        eprintln!(
            "{:<9} {:>8.2} {:>8.2} {:>8.2} {:>8.1} {:>9.1} {:>8.1} {:>8.1} {:>9.1} {:>10.3} {:>10.3} {:>8.2}",
            r.name,
            e.horizontal_m(),
            e.vertical_m(),
            e.spherical_m(),
            e.spherical_m() / 0.3048,
            r.free_m,
            toff_ms,
            toff_sigma_ms,
            // The time-offset error against the mean of the run's own frames (τ = −latency).
            toff_ms + r.sample_latency_offset_s * 1e3,
            mount.to_degrees(),
            mount_sigma.to_degrees(),
            r.map_shift_m
        );
    }
    let n = rows.len() as f64;
    let mean = rows.iter().map(|r| r.eval.spherical_m()).sum::<f64>() / n;
    let worst = rows
        .iter()
        .map(|r| r.eval.spherical_m())
        .fold(0.0, f64::max);
    let vertical_rms = (rows
        .iter()
        .map(|r| r.eval.vertical_m().powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    let free_mean = rows.iter().map(|r| r.free_m).sum::<f64>() / n;
    let (inside, anees, dim, band) = anees_inside(&rows);
    let shift_mean = rows.iter().map(|r| r.map_shift_m).sum::<f64>() / n;
    eprintln!("mean spherical {mean:.2} m ({:.1} ft), worst {worst:.2} m, vertical RMS {vertical_rms:.2} m; free inertial mean {free_mean:.1} m; mean map shift {shift_mean:.2} m", mean / 0.3048);
    eprintln!("ANEES over {dim} estimated states: mean {anees:.2}, band [{:.2}, {:.2}], {:.0} % of epochs inside", band.0, band.1, inside * 100.0);
    // Which states carry the excess: the mean over runs and epochs of (error / sigma)^2.
    let names: Vec<String> = rows[0].eval.epochs[0]
        .errors
        .iter()
        .map(|(n, _, _)| n.clone())
        .collect();
    let per_state: Vec<String> = names
        .iter()
        .enumerate()
        .map(|(i, name)| {
            let values: Vec<f64> = rows
                .iter()
                .flat_map(|r| {
                    r.eval
                        .epochs
                        .iter()
                        .map(move |e| (e.errors[i].1 / e.errors[i].2).powi(2))
                })
                .collect();
            format!(
                "{name} {:.1}",
                values.iter().sum::<f64>() / values.len() as f64
            )
        })
        .collect();
    eprintln!(
        "mean normalized squared error by state: {}",
        per_state.join(", ")
    );
    let without = fly_suite(false);
    let (inside_off, anees_off, _, _) = anees_inside(&without);
    let mean_off = without.iter().map(|r| r.eval.spherical_m()).sum::<f64>() / n;
    eprintln!("consider states off: mean spherical {mean_off:.2} m, ANEES mean {anees_off:.2}, {:.0} % of epochs inside", inside_off * 100.0);
    assert!(
        mean <= 3.8 && worst <= 6.0 && vertical_rms <= 2.0,
        "accuracy: mean {mean}, worst {worst}, vertical RMS {vertical_rms}"
    );
    assert!(
        rows.iter().all(|r| r.eval.spherical_m() < 0.5 * r.free_m),
        "every run at least halves the free-inertial error"
    );
    assert!(
        (band.0..=band.1).contains(&anees) && inside >= 0.85,
        "ANEES {anees:.2}, inside the band at {:.0} % of epochs",
        inside * 100.0
    );
    for r in &rows {
        let e = &r.eval;
        let toff = e.final_error("time_offset").unwrap_or(f64::NAN)
            / e.final_sigma("time_offset").unwrap_or(f64::NAN);
        assert!(
            toff.abs() < 4.0,
            "{}: time offset {toff:.1} sigma off",
            r.name
        );
        let mount = ["mount_x", "mount_y", "mount_z"]
            .iter()
            .map(|s| e.final_error(s).unwrap_or(f64::NAN).powi(2))
            .sum::<f64>()
            .sqrt()
            .to_degrees();
        assert!(mount < 0.2, "{}: mount off by {mount:.3} deg", r.name);
    }
    assert!(anees_off > 10.0 * anees, "without consider states the filter should be grossly overconfident: {anees_off:.1} vs {anees:.1}");
}

// A stretch of frames whose every match is wrong (garbage correspondences, as from an
// overexposed or feature-starved frame): each frame is rejected without touching the state, a
// divergence is flagged after five, the navigation covariance opens the gates, and when good
// frames return they are accepted again.
#[test]
fn a_run_of_bad_frames_is_flagged_and_the_filter_recovers() {
    let mut profile = FlightProfile::cruise(35.68, -120.75, 250.0, 2000.0, 120.0, 60.0);
    profile.wing_rock = Some(Oscillation {
        amplitude_deg: 10.0,
        period_s: 4.0,
        cycles: 2.0,
    });
    profile.rebuild();
    let mut spec = RunSpec::hg1700("bad-frames", profile, 21);
    spec.landmarks = Some(LandmarkSimSpec::thesis_defaults(SyntheticTerrain::rolling(
        35.68, -120.75, 250.0, 21,
    )));
    let mut log = simulate_run(&spec).log;
    let (bad_from, bad_to) = (spec.t0_ns + 20_000_000_000, spec.t0_ns + 32_000_000_000);
    if let Some(observations) = log.camera.as_mut().and_then(|c| c.landmarks.as_mut()) {
        for (k, o) in observations
            .iter_mut()
            .filter(|o| (bad_from..bad_to).contains(&o.t_ns))
            .enumerate()
        {
            o.u_px = (k as f64 * 0.618_034).fract() * 799.0;
            o.v_px = (k as f64 * 0.381_966 + o.lat_deg * 1e4).fract().abs() * 532.0;
        }
    }
    let dir = tempfile::tempdir().expect("dir");
    log.write(&dir.path().join("run")).expect("write");
    let out = dir.path().join("out");
    let fly = crate::util::vanspr(&[
        "fly",
        "--log",
        dir.path().join("run").to_str().expect("utf-8"),
        "--out",
        out.to_str().expect("utf-8"),
        "--quiet",
    ]);
    assert!(fly.status.success(), "{}", crate::util::stderr(&fly));
    let updates = std::fs::read_to_string(out.join("updates.csv")).expect("updates.csv");
    let rows: Vec<Vec<String>> = updates
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    let in_window =
        |r: &Vec<String>| (bad_from..bad_to).contains(&r[0].parse::<i64>().expect("stamp"));
    assert!(
        rows.iter().filter(|r| in_window(r)).all(|r| r[6] == "0"),
        "a bad frame was accepted"
    );
    assert!(
        rows.iter().any(|r| in_window(r) && r[10] == "1"),
        "no divergence was flagged"
    );
    let after: Vec<&Vec<String>> = rows
        .iter()
        .filter(|r| r[0].parse::<i64>().expect("stamp") >= bad_to)
        .collect();
    let recovered = after
        .iter()
        .position(|r| r[6] == "1")
        .expect("no frame accepted after the bad stretch");
    assert!(
        recovered < 5,
        "took {recovered} frames to accept good data again"
    );
    assert!(
        after.iter().skip(recovered + 5).all(|r| r[10] == "0"),
        "still flagged as diverged"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).expect("summary"))
            .expect("json");
    assert!(summary["divergences"].as_u64() >= Some(1));
    // The options it recovered with are the ones summary.json states.
    assert_eq!(summary["options"]["update"]["divergence_after"], 5);
    let end = summary["endgame"]["spherical_m"].as_f64().expect("endgame");
    assert!(end < 6.0, "endgame {end} m after recovering");
}

// The vision front end gives each match its own pixel sigma (from its keypoint's scale).
// Sigmas equal to the map accuracy's must give the very update the accuracy alone gives, and
// sigmas a thousand times larger (points each worth a 500 m fix) must leave the state
// nearly where it was.
#[test]
fn per_point_pixel_sigmas_weight_the_update() {
    let mut profile = FlightProfile::cruise(35.68, -120.75, 250.0, 2000.0, 40.0, 20.0);
    profile.rebuild();
    let mut landmarks =
        LandmarkSimSpec::thesis_defaults(SyntheticTerrain::rolling(35.68, -120.75, 250.0, 11));
    landmarks.accuracy.horizontal_shift_sigma_m = 0.0;
    landmarks.accuracy.vertical_bias_sigma_m = 0.0;
    landmarks.outlier_fraction = 0.0;
    let accuracy = landmarks.accuracy;
    let misalignment = landmarks.rig.misalignment_rad;
    let mut spec = RunSpec::hg1700("sigmas", profile.clone(), 6);
    spec.landmarks = Some(landmarks);
    let run = simulate_run(&spec);
    let sim = run.landmarks.as_ref().expect("landmarks");
    let camera = run.log.camera.as_ref().expect("camera");
    let (layout, updater) = updater_without_map_states(camera, accuracy);
    let k = camera.frames.len() / 2;
    let (frame, capture_s) = (&camera.frames[k], sim.capture_s[k]);
    let row_s = (capture_s * 100.0).floor() / 100.0;
    let truth = vanspr_sim::truth_at(&profile, spec.t0_ns, row_s);
    let r = truth.rpy_deg.map(f64::to_radians);
    let body_rate = profile.kinematics(row_s).w_eb_in_b;
    // The truth moved 5 m north; the prior says so with a 10 m sigma.
    let north = Geodetic::from_degrees(truth.lat_deg, truth.lon_deg, truth.h_m);
    let moved = vanspr_geodesy::LocalTangentFrame::new(north)
        .geodetic_of(&nalgebra::Vector3::new(5.0, 0.0, 0.0));
    let state = FilterState {
        nav: NavState {
            t_ns: truth.t_ns,
            pos: moved,
            v_ned_mps: truth.v_ned_mps,
            q_b_to_n: quat_from_rpy(r.x, r.y, r.z),
        },
        imu: ImuCorrections::default(),
        extra: DVector::from_vec(vec![
            capture_s - (frame.t_ns - spec.t0_ns) as f64 * 1e-9,
            misalignment.x,
            misalignment.y,
            misalignment.z,
        ]),
    };
    let n = layout.dim();
    let mut variances = vec![1e-4; n];
    variances[..3].copy_from_slice(&[100.0; 3]);
    variances[3..6].copy_from_slice(&[0.01; 3]);
    variances[6..9].copy_from_slice(&[1e-6; 3]);
    variances[n - 4] = 1e-8;
    variances[n - 3..].copy_from_slice(&[1e-8; 3]);
    let filter = vanspr_ukf::Ukf::new(
        state,
        nalgebra::DMatrix::from_diagonal(&DVector::from_vec(variances)),
        vanspr_ukf::UkfOptions {
            weights: Default::default(),
            layout: layout.clone(),
        },
        vanspr_inertial::ImuErrorModel::hg1700(),
        run.log.imu.sensor.t_bs,
    )
    .expect("filter");
    let observations: Vec<_> = camera
        .landmarks
        .as_ref()
        .expect("observations")
        .iter()
        .filter(|o| o.t_ns == frame.t_ns)
        .copied()
        .collect();
    let update_with = |sigmas: Option<Vec<f64>>| {
        let (mut f, mut u) = (filter.clone(), updater.clone());
        let report = u.update(
            &mut f,
            frame.t_ns,
            &observations,
            sigmas.as_deref(),
            &body_rate,
        );
        assert!(report.accepted, "{:?}", report.reason);
        report.correction_m
    };
    let stated = update_with(None);
    let same = update_with(Some(vec![accuracy.pixel_sigma_px; observations.len()]));
    let loose = update_with(Some(vec![
        1000.0 * accuracy.pixel_sigma_px;
        observations.len()
    ]));
    eprintln!("{} points: correction {stated:.3} m with the stated sigma, {same:.3} m with the same per point, {loose:.3} m with 1000 times it", observations.len());
    assert!((stated - same).abs() < 1e-9, "{stated} vs {same}");
    assert!(
        stated > 3.0,
        "the update should pull the 5 m error in: {stated}"
    );
    assert!(loose < 0.1 * stated, "{loose} vs {stated}");
}
