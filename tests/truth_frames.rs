//! The simulator's truth frames against the runtime's renders: with the
//! world errors switched off, a truth frame and a model render at the same true pose register
//! within 1-2 px. The two reach that pose by different paths: the truth frame from the ECEF
//! trajectory through the lens map, the render from the log's truth (lat, lon, h, roll, pitch,
//! yaw in NED) through `ViewPose::from_body` with the keypoints undistorted. A convention error
//! in either (a frame, an angle order, a half pixel, a distortion sign) shows here.

use std::path::Path;

use nalgebra::Vector2;
use rand_chacha::rand_core::SeedableRng;
use vanspr_geodesy::{Geodetic, LocalTangentFrame};
use vanspr_render::{BodyPose, RenderOptions, Renderer, ViewPose};
use vanspr_sim::{simulate_frames, FrameSimSpec, Suite, WorldErrors};
use vanspr_vision::image_io::read_gray;
use vanspr_vision::{FrameMatcher, MatchOptions};

/// Inliers per photo keypoint of the real Brighton photos against their world, median of the
/// solved photos (crates/vision/tests/brighton.rs prints each).
const BRIGHTON_MEDIAN_INLIERS_PER_KEYPOINT: f64 = 0.045;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// `scenarios/<name>.toml`, which must read.
fn read_suite(name: &str) -> Suite {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("scenarios/{name}.toml"));
    Suite::from_toml(&std::fs::read_to_string(&path).expect("suite file")).expect("a valid suite")
}

/// Every seed-replica run opens with a manoeuvre and the straight suite's five never do; the
/// thesis suite's 15 runs are 60 s of log each, with its handoff sigmas, in light turbulence.
fn the_suites_are_what_they_say(world: &vanspr_world::World, suite: &Suite) {
    // Every seed-replica run opens with a manoeuvre; the straight suite's runs never do.
    let excited = |r: &vanspr_sim::SuiteRun| {
        r.spec.profile.wing_rock.is_some() || r.spec.profile.pitch_rap.is_some()
    };
    assert!(suite.runs(world).expect("runs").iter().all(excited));
    let straight = read_suite("straight-approach");
    let straight_runs = straight.runs(world).expect("straight runs");
    assert!(straight_runs.len() == 5 && !straight_runs.iter().any(excited));
    // The thesis suite: 60 s of log each, its handoff sigmas on every run, in light turbulence.
    let thesis = read_suite("thesis");
    let thesis_runs = thesis.runs(world).expect("thesis runs");
    assert_eq!(thesis_runs.len(), 15);
    for r in &thesis_runs {
        assert!(
            (r.spec.profile.duration_s - 60.0).abs() < 1e-9,
            "{}",
            r.name
        );
        assert_eq!(r.spec.handoff.pos_ned_m, [80.0, 80.0, 4.0]);
        assert_eq!(r.spec.handoff.vel_ned_mps, [0.8, 0.8, 0.05]);
        assert!(
            r.spec.profile.kinematics(30.0).w_eb_in_b.x != 0.0,
            "turbulence"
        );
    }
}

#[test]
fn truth_frames_and_model_renders_at_the_true_pose_register_within_two_pixels() {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR")).join("worlds/range/range.toml");
    let dir = tempfile::tempdir().expect("dir");
    let world = vworld::build::build_package(&manifest, &dir.path().join("range.vw"))
        .expect("the range world builds");
    let suite = read_suite("seed-replica");
    the_suites_are_what_they_say(&world, &suite);
    let run = suite
        .runs(&world)
        .expect("runs")
        .into_iter()
        .find(|r| r.name == "compound-00")
        .expect("compound-00");
    let profile = run.spec.profile.clone();
    let mut spec = FrameSimSpec::frozen();
    // One frame every 4 s is enough: the last three are compared.
    spec.rig.rate_hz = 0.25;
    spec.world = WorldErrors {
        dem_bias_range_m: [0.0, 0.0],
        dem_bias_variation_m: 0.0,
        ortho_shift_sigma_m: 0.0,
        object_change_fraction: 0.0,
        relief: vanspr_sim::relief::SubGridRelief::none(),
        appearance: vanspr_sim::appearance::AppearanceChange::none(),
        ..WorldErrors::frozen()
    };

    let o = world.metadata.origin;
    let local = LocalTangentFrame::new(Geodetic::from_degrees(o[0], o[1], o[2]));
    let lens = spec.rig.camera;
    let mut renderer =
        Renderer::new(&world, &lens.ideal(), RenderOptions::default()).expect("renderer");
    let mut matcher = FrameMatcher::new(MatchOptions::default()).expect("SIFT");
    let rot_c_to_b = spec.rig.true_rot_c_to_b();
    // A frame's features and its matches against the model's render at the true pose, which
    // comes from the log's truth (NED attitude), not the simulator's ECEF path.
    let match_at_truth =
        |renderer: &mut Renderer, matcher: &mut FrameMatcher, capture_s: f64, file: &Path| {
            let truth = vanspr_sim::truth_at(&profile, 0, capture_s);
            let body = BodyPose {
                position: Geodetic::from_degrees(truth.lat_deg, truth.lon_deg, truth.h_m),
                rpy_rad: truth.rpy_deg.map(f64::to_radians),
            };
            let pose = ViewPose::from_body(
                &local,
                &body,
                &rot_c_to_b,
                &spec.rig.nominal_mount.translation_m,
            );
            let view = renderer.render(&[pose]).expect("render").remove(0);
            let frame = read_gray(file, 1).expect("frame");
            let real = matcher
                .frame_features(&frame.pixels, &lens)
                .expect("features");
            let synthetic = matcher.render_features(&view).expect("features");
            let m = matcher.match_features(&real, &lens, &synthetic, &view, &pose);
            (real, m)
        };
    // With every world error off, and then with the truth's relief below the model's grid
    // alone: the relief is sub-pixel at these ranges and must not shift the frames.
    let relief_alone = WorldErrors {
        relief: vanspr_sim::relief::SubGridRelief::measured(),
        ..spec.world
    };
    for (errors, what) in [
        (spec.world, "world errors off"),
        (relief_alone, "the relief alone"),
    ] {
        let spec = FrameSimSpec {
            world: errors,
            ..spec.clone()
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let data = dir.path().join(what.replace(' ', "-"));
        let frames = simulate_frames(&profile, 0, &world, &spec, &mut rng, &data, &mut |_, _| {})
            .expect("frames");
        let mut medians = Vec::new();
        let mut fractions = Vec::new();
        for k in frames.frames.len() - 3..frames.frames.len() {
            let (real, m) = match_at_truth(
                &mut renderer,
                &mut matcher,
                frames.capture_s[k],
                &data.join(&frames.frames[k].filename),
            );
            let m = m.expect("matches");
            let offsets: Vec<f64> = m
                .inliers
                .iter()
                .map(|c| (c.real_ideal_px - c.synthetic_px).norm())
                .collect();
            let mean_offset: Vector2<f64> = m
                .inliers
                .iter()
                .map(|c| c.real_ideal_px - c.synthetic_px)
                .sum::<Vector2<f64>>()
                / m.inliers.len() as f64;
            let med = median(offsets);
            fractions.push(m.inliers.len() as f64 / real.keypoints.len().max(1) as f64);
            eprintln!("{what}, frame {k}: {} inliers of {} keypoints, median offset {med:.2} px, mean ({:.2}, {:.2}) px", m.inliers.len(), real.keypoints.len(), mean_offset.x, mean_offset.y);
            assert!(m.inliers.len() >= 30, "{} inliers", m.inliers.len());
            assert!(
                mean_offset.norm() < 1.0,
                "a systematic offset of {mean_offset} px between the two paths"
            );
            medians.push(med);
        }
        let worst = medians.iter().copied().fold(0.0, f64::max);
        assert!(worst < 2.0, "{what}: median offsets {medians:?} px");
        eprintln!("inliers per frame keypoint, {what}: {fractions:.3?}");
    }

    // The same frames with the frozen world errors: the gap between a truth frame and the
    // model's render must be no easier than the real one, where the Brighton photos match
    // their world with 0.009-0.075 inliers per photo keypoint, median 0.045
    // (crates/vision/tests/brighton.rs).
    let mut errors_spec = FrameSimSpec::frozen();
    errors_spec.rig.rate_hz = 0.25;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let data = dir.path().join("data-frozen");
    let frozen = simulate_frames(
        &profile,
        0,
        &world,
        &errors_spec,
        &mut rng,
        &data,
        &mut |_, _| {},
    )
    .expect("frames");
    let mut frozen_fractions = Vec::new();
    for k in frozen.frames.len() - 3..frozen.frames.len() {
        let (real, m) = match_at_truth(
            &mut renderer,
            &mut matcher,
            frozen.capture_s[k],
            &data.join(&frozen.frames[k].filename),
        );
        let inliers = m.map_or(0, |m| m.inliers.len());
        frozen_fractions.push(inliers as f64 / real.keypoints.len().max(1) as f64);
    }
    eprintln!("inliers per frame keypoint, frozen world errors: {frozen_fractions:.3?}");
    assert!(
        median(frozen_fractions.clone()) <= BRIGHTON_MEDIAN_INLIERS_PER_KEYPOINT,
        "the simulated gap is easier than the real one: {frozen_fractions:?}"
    );
}

/// A heightfield's relief below a 30 m model, as a 30 m DEM would leave it: the residual about
/// the bilinear interpolation of the field's own 30 m cell means, over interior cells. Returns
/// its RMS (m), its correlation at 10 and 16 m, its median and 99th-percentile |residual| as
/// fractions of the RMS, and the RMS of its 30 m cell means as a fraction of its RMS (what
/// averaging the field to 30 m keeps of the residual).
fn relief_below_30_m(heights_m: &[f64], rows: usize, cols: usize, spacing_m: f64) -> [f64; 6] {
    let cell = (30.0 / spacing_m).round() as usize;
    let (cell_rows, cell_cols) = (rows / cell, cols / cell);
    let means: Vec<f64> = (0..cell_rows * cell_cols)
        .map(|k| {
            let (i, j) = (k / cell_cols, k % cell_cols);
            let sum: f64 = (0..cell * cell)
                .map(|s| heights_m[(i * cell + s / cell) * cols + j * cell + s % cell])
                .sum();
            sum / (cell * cell) as f64
        })
        .collect();
    let model = |r: usize, c: usize| {
        let (y, x) = (
            (r as f64 + 0.5) / cell as f64 - 0.5,
            (c as f64 + 0.5) / cell as f64 - 0.5,
        );
        let (i0, j0) = (y.floor() as usize, x.floor() as usize);
        let (ty, tx) = (y - i0 as f64, x - j0 as f64);
        let m = |i: usize, j: usize| means[i * cell_cols + j];
        (m(i0, j0) * (1.0 - tx) + m(i0, j0 + 1) * tx) * (1.0 - ty)
            + (m(i0 + 1, j0) * (1.0 - tx) + m(i0 + 1, j0 + 1) * tx) * ty
    };
    // Interior: every sample has cell centres on all sides.
    let (r0, r1, c0, c1) = (cell, (cell_rows - 1) * cell, cell, (cell_cols - 1) * cell);
    let width = c1 - c0;
    let residual: Vec<f64> = (r0..r1)
        .flat_map(|r| (c0..c1).map(move |c| (r, c)))
        .map(|(r, c)| heights_m[r * cols + c] - model(r, c))
        .collect();
    let n = residual.len() as f64;
    let mean = residual.iter().sum::<f64>() / n;
    let variance = residual.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n;
    let rms = (residual.iter().map(|r| r * r).sum::<f64>() / n).sqrt();
    let correlation = |lag_m: f64| {
        let lag = (lag_m / spacing_m).round() as usize;
        let (mut sum, mut count) = (0.0, 0usize);
        for r in 0..(r1 - r0) {
            for c in 0..width {
                let here = residual[r * width + c] - mean;
                if c + lag < width {
                    sum += here * (residual[r * width + c + lag] - mean);
                    count += 1;
                }
                if r + lag < r1 - r0 {
                    sum += here * (residual[(r + lag) * width + c] - mean);
                    count += 1;
                }
            }
        }
        sum / count as f64 / variance
    };
    let mut magnitudes: Vec<f64> = residual.iter().map(|r| r.abs()).collect();
    magnitudes.sort_by(f64::total_cmp);
    let quantile = |q: f64| magnitudes[(q * (magnitudes.len() - 1) as f64) as usize] / rms;
    let cells_across = width / cell;
    let cell_means_sq: Vec<f64> = (0..(r1 - r0) / cell * cells_across)
        .map(|k| {
            let (i, j) = (k / cells_across, k % cells_across);
            let sum: f64 = (0..cell * cell)
                .map(|s| residual[(i * cell + s / cell) * width + j * cell + s % cell])
                .sum();
            (sum / (cell * cell) as f64).powi(2)
        })
        .collect();
    let cell_mean_rms = (cell_means_sq.iter().sum::<f64>() / cell_means_sq.len() as f64).sqrt();
    [
        rms,
        correlation(10.0),
        correlation(16.0),
        quantile(0.5),
        quantile(0.99),
        cell_mean_rms / rms,
    ]
}

/// The truth's relief below the model's 30 m grid has the statistics of real bare earth: the
/// 2 m lidar DTM in `tiles/va-lidar-dtm-2m`, measured with the same statistic.
#[test]
fn the_truth_relief_below_30_m_matches_a_real_lidar_dtm() {
    let dtm = Path::new(env!("CARGO_MANIFEST_DIR")).join("tiles/va-lidar-dtm-2m/dtm.tif");
    let field = vworld::ingest::read_geotiff_elevation(&dtm, vworld::VerticalDatum::Wgs84Ellipsoid)
        .expect("the lidar DTM reads");
    let heights: Vec<f64> = field.heights_m.iter().map(|h| *h as f64).collect();
    let real = relief_below_30_m(&heights, field.height, field.width, 2.0);

    let spec = vanspr_sim::relief::SubGridRelief::measured();
    let side_m = 2400.0;
    let relief = vanspr_sim::relief::ReliefField::generate(&spec, [0.0, 0.0, side_m, side_m], 11);
    let samples = (side_m / 2.0) as usize;
    let synthetic: Vec<f64> = (0..samples * samples)
        .map(|k| {
            let (r, c) = ((k / samples) as f64, (k % samples) as f64);
            relief.up_at(2.0 * r + 1.0, 2.0 * c + 1.0)
        })
        .collect();
    let simulated = relief_below_30_m(&synthetic, samples, samples, 2.0);
    let names = [
        "RMS m",
        "correlation at 10 m",
        "at 16 m",
        "median/RMS",
        "p99/RMS",
        "30 m cell means/RMS",
    ];
    for ((name, r), s) in names.iter().zip(real).zip(simulated) {
        eprintln!("{name}: lidar {r:.3}, simulated {s:.3}");
    }
    assert!(
        (simulated[0] / real[0] - 1.0).abs() < 0.2,
        "RMS {simulated:?} against {real:?}"
    );
    for k in 1..3 {
        assert!(
            (simulated[k] - real[k]).abs() < 0.12,
            "correlations {simulated:?} against {real:?}"
        );
    }
    assert!(
        (simulated[3] - real[3]).abs() < 0.12,
        "medians {simulated:?} against {real:?}"
    );
    assert!(
        (simulated[4] / real[4] - 1.0).abs() < 0.25,
        "tails {simulated:?} against {real:?}"
    );
    assert!(
        simulated[5] <= real[5] + 0.05,
        "averaged to 30 m, the truth keeps more relief than real ground: {simulated:?} against {real:?}"
    );
}
