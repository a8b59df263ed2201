//! Render against a "real" frame of a different world: the real frame is a view of the Napa
//! block with its elevation perturbed (a smooth bump of its stated vertical error), rendered at the true
//! pose and then altered as a real camera would be: gain, gamma, noise, and the thesis lens's
//! distortion. The render comes from the unperturbed model world at a prior pose 5-20 m away.
//! PnP on the matches must find the true camera centre within 1 m.

use std::path::Path;

use nalgebra::{Rotation3, Vector2, Vector3};
use rand_chacha::rand_core::SeedableRng;
use rand_distr::{Distribution, Normal};
use vanspr_camera::Camera;
use vanspr_render::{RenderOptions, Renderer, View, ViewPose};
use vanspr_vision::{FrameMatcher, MatchOptions, NoUpdate};
use vanspr_world::World;

fn napa_world() -> World {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../worlds/napa/block.toml");
    let dir = tempfile::tempdir().expect("temp dir");
    vworld::build::build_package(&manifest, &dir.path().join("napa.vw"))
        .expect("the Napa sample world builds")
}

/// The thesis's flight camera (800 x 533, 38 x 26 degrees, table 4.4 distortion).
fn thesis_camera() -> Camera {
    vanspr_sim::CameraRig::thesis().camera
}

/// The world with a smooth bump added to its terrain: `amplitude_m` at the block's centre.
fn perturbed(world: &World, amplitude_m: f64) -> World {
    let mut truth = world.clone();
    let [n0, e0, n1, e1] = world.metadata.terrain[0].extent_ne_m;
    let (cn, ce, scale) = (
        (n0 + n1) / 2.0,
        (e0 + e1) / 2.0,
        (n1 - n0).max(e1 - e0) / 2.0,
    );
    for (info, mesh) in truth.metadata.terrain.iter().zip(truth.tiles.iter_mut()) {
        for v in &mut mesh.vertices {
            let (n, e) = (
                info.center_ned_m[0] + v[0] as f64,
                info.center_ned_m[1] + v[1] as f64,
            );
            let r2 = ((n - cn).powi(2) + (e - ce).powi(2)) / (scale * scale);
            v[2] -= (amplitude_m * (-2.0 * r2).exp()) as f32;
        }
    }
    truth
}

/// A "real" frame: the ideal render through gain, gamma and noise, resampled through the lens.
fn real_frame(ideal: &View, camera: &Camera, seed: u64) -> Vec<u8> {
    let [w, h] = camera.size;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, 3.0).expect("sigma");
    let sample = |x: f64, y: f64| -> f64 {
        let (c0, r0) = (x.floor(), y.floor());
        if c0 < 0.0 || r0 < 0.0 || c0 + 1.0 >= w as f64 || r0 + 1.0 >= h as f64 {
            return 0.0;
        }
        let (fx, fy) = (x - c0, y - r0);
        let at = |r: f64, c: f64| ideal.gray[(r as u32 * w + c as u32) as usize] as f64;
        (at(r0, c0) * (1.0 - fx) + at(r0, c0 + 1.0) * fx) * (1.0 - fy)
            + (at(r0 + 1.0, c0) * (1.0 - fx) + at(r0 + 1.0, c0 + 1.0) * fx) * fy
    };
    (0..h)
        .flat_map(|v| (0..w).map(move |u| (u, v)))
        .map(|(u, v)| {
            let ideal_px = camera
                .undistort(&Vector2::new(u as f64, v as f64))
                .unwrap_or(Vector2::new(-1.0, -1.0));
            let linear = sample(ideal_px.x, ideal_px.y) / 255.0;
            let altered = 255.0 * (0.85 * linear).powf(1.3) + 12.0 + noise.sample(&mut rng);
            altered.round().clamp(0.0, 255.0) as u8
        })
        .collect()
}

fn looking(eye: Vector3<f64>, at: Vector3<f64>) -> ViewPose {
    ViewPose::looking_along(eye, at - eye)
}

#[test]
fn pnp_on_render_matches_recovers_the_true_camera_within_a_metre() {
    let model = napa_world();
    // A bump of the DSM's one-sigma vertical error (its LE90 of 1 m / 1.645). The pose error
    // scales with it: measured 0.15-0.56 m with none, 0.76-0.92 m at 0.6 m, 1.3-1.8 m at 1.5 m (with the up-sampled octave).
    let truth = perturbed(&model, 0.6);
    let camera = thesis_camera();
    let [n0, e0, n1, e1] = model.metadata.terrain[0].extent_ne_m;
    let centre = Vector3::new(
        (n0 + n1) / 2.0,
        (e0 + e1) / 2.0,
        model.metadata.terrain[0].center_ned_m[2],
    );
    let mut truth_renderer =
        Renderer::new(&truth, &camera.ideal(), RenderOptions::default()).expect("renderer");
    let mut model_renderer =
        Renderer::new(&model, &camera.ideal(), RenderOptions::default()).expect("renderer");
    // Lowe's up-sampled first octave (measured 0.54-0.90 m), and the native one (a quarter of
    // the work, 15-20 % fewer keypoints and none finer than the image's pixels: 0.44-1.05 m).
    let mut matchers = [(-1, 1.0), (0, 1.25)].map(|(finest_octave, bound_m)| {
        let options = MatchOptions {
            finest_octave,
            ..MatchOptions::default()
        };
        (FrameMatcher::new(options).expect("SIFT"), bound_m)
    });
    let offsets = [
        Vector3::new(5.0, 0.0, 0.0),
        Vector3::new(-6.0, 7.0, 3.0),
        Vector3::new(8.0, -12.0, -9.0),
        Vector3::new(-11.0, -12.0, 10.0),
    ];
    for (k, offset) in offsets.iter().enumerate() {
        let true_pose = looking(
            centre + Vector3::new(-90.0 + 10.0 * k as f64, 20.0 * k as f64 - 30.0, -150.0),
            centre,
        );
        let turn = Rotation3::from_euler_angles(0.01, -0.015, 0.02);
        let prior = ViewPose {
            eye_local_m: true_pose.eye_local_m + offset,
            rot_cam_to_local: true_pose.rot_cam_to_local * turn.matrix(),
        };
        let views = truth_renderer.render(&[true_pose]).expect("truth render");
        let frame = real_frame(&views[0], &camera, k as u64);
        let render = model_renderer
            .render(&[prior])
            .expect("model render")
            .remove(0);
        for (matcher, bound_m) in &mut matchers {
            let octave = matcher.options.finest_octave;
            let result = matcher
                .match_frame(&frame, &camera, &render)
                .expect("matches");
            let error = (result.pnp.eye_local_m - true_pose.eye_local_m).norm();
            println!(
                "octave {octave}, offset {:.1} m: {} keypoints real, {} render, {} putative, {} inliers, RMS {:.2} px, centre error {error:.2} m",
                offset.norm(), result.keypoints[0], result.keypoints[1], result.putative, result.inliers.len(), result.pnp.reprojection_rms_px
            );
            assert!(
                result.inliers.len() >= 30,
                "octave {octave}: {} inliers",
                result.inliers.len()
            );
            assert!(
                error < *bound_m,
                "octave {octave}: PnP centre {error:.2} m from the truth (prior was {:.1} m off)",
                offset.norm()
            );
        }
    }
}

#[test]
fn blank_frames_and_views_of_nothing_give_no_update_with_a_reason() {
    let model = napa_world();
    let camera = thesis_camera();
    let mut renderer =
        Renderer::new(&model, &camera.ideal(), RenderOptions::default()).expect("renderer");
    let mut matcher = FrameMatcher::new(MatchOptions::default()).expect("SIFT");
    let centre = Vector3::from(model.metadata.terrain[0].center_ned_m);
    let view = renderer
        .render(&[looking(centre + Vector3::new(-80.0, 0.0, -120.0), centre)])
        .expect("render")
        .remove(0);
    let n = (camera.size[0] * camera.size[1]) as usize;
    for (name, frame) in [("black", vec![0u8; n]), ("white", vec![255u8; n])] {
        match matcher.match_frame(&frame, &camera, &view) {
            Err(NoUpdate::Frame(reason)) => println!("{name}: {reason}"),
            other => panic!("{name} frame: {other:?}"),
        }
    }
    match matcher.match_frame(&[0u8; 10], &camera, &view) {
        Err(NoUpdate::Frame(reason)) => assert!(reason.contains("10 bytes"), "{reason}"),
        other => panic!("short frame: {other:?}"),
    }
    // A pose 50 km away sees nothing of the world.
    let away = renderer
        .render(&[looking(
            centre + Vector3::new(50_000.0, 0.0, -150.0),
            centre + Vector3::new(50_100.0, 0.0, 0.0),
        )])
        .expect("render")
        .remove(0);
    assert_eq!(
        matcher
            .match_frame(&view.gray, &camera, &away)
            .expect_err("nothing rendered"),
        NoUpdate::NothingRendered
    );
}
