//! The simulator's truth frames against the runtime's renders (issue 7's acceptance): with the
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

#[test]
fn truth_frames_and_model_renders_at_the_true_pose_register_within_two_pixels() {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR")).join("worlds/range/range.toml");
    let dir = tempfile::tempdir().expect("dir");
    let world = vworld::build::build_package(&manifest, &dir.path().join("range.vw"))
        .expect("the range world builds");
    let suite = Suite::from_toml(
        &std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/seed-replica.toml"),
        )
        .expect("suite"),
    )
    .expect("suite");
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
        appearance: vanspr_sim::appearance::AppearanceChange::none(),
        ..WorldErrors::frozen()
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let data = dir.path().join("data");
    let frames = simulate_frames(&profile, 0, &world, &spec, &mut rng, &data, &mut |_, _| {})
        .expect("frames");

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
        eprintln!("frame {k}: {} inliers of {} keypoints, median offset {med:.2} px, mean ({:.2}, {:.2}) px", m.inliers.len(), real.keypoints.len(), mean_offset.x, mean_offset.y);
        assert!(m.inliers.len() >= 30, "{} inliers", m.inliers.len());
        assert!(
            mean_offset.norm() < 1.0,
            "a systematic offset of {mean_offset} px between the two paths"
        );
        medians.push(med);
    }
    let worst = medians.iter().copied().fold(0.0, f64::max);
    assert!(worst < 2.0, "median offsets {medians:?} px");
    eprintln!("inliers per frame keypoint, world errors off: {fractions:.3?}");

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
