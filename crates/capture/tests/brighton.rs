//! Global capture on a real camera: the 18 Brighton Beach drone photos (40 m above the beach,
//! nadir) with their EXIF positions moved 200 m, stated as a 100 m sigma, and an attitude
//! known to 1.5 degrees, against the map index of the world built from the same survey's DSM
//! and ortho. Each photo's reference pose
//! is the one the predicted-render path solves from its EXIF pose (metres off at most, the
//! way `crates/vision/tests/brighton.rs` checks it): the capture must find it from 200 m away,
//! within its fix's 3 sigmas, and accept nothing where the prediction's region holds no
//! imagery of it.

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Rotation3, Vector3};
use vanspr_camera::Camera;
use vanspr_capture::{GlobalCapture, Prediction};
use vanspr_geodesy::{Geodetic, LocalTangentFrame};
use vanspr_render::{BodyPose, RenderOptions, Renderer, ViewPose};
use vanspr_stages::StageClock;
use vanspr_ukf::chi_square_quantile;
use vanspr_vision::image_io::read_gray;
use vanspr_vision::{FrameMatcher, MatchOptions};
use vanspr_world::World;

fn repo() -> PathBuf {
    vanspr_fixtures::repo_root()
}

/// The DJI FC300S at the repository's 400 x 225 (its originals averaged 10 x 10).
fn fc300s() -> Camera {
    let fu = 3.61 / 6.17 * 4000.0 / 10.0;
    Camera {
        fu,
        fv: fu,
        cu: 199.5,
        cv: 112.0,
        k: [0.0; 3],
        p: [0.0; 2],
        size: [400, 225],
    }
}

/// (photo file, EXIF position, gimbal pitch and yaw in degrees) from the EXIF table.
fn exif() -> Vec<(PathBuf, Geodetic, f64, f64)> {
    let text =
        std::fs::read_to_string(repo().join("tiles/brighton-beach-20cm/camera_exif_poses.csv"))
            .expect("the EXIF table");
    text.lines()
        .skip(1)
        .map(|line| {
            let f: Vec<&str> = line.split(',').map(str::trim).collect();
            let n = |i: usize| f[i].parse::<f64>().expect("a number");
            (
                repo()
                    .join("tiles/brighton-beach-20cm/photos")
                    .join(Path::new(f[0]).with_extension("png")),
                Geodetic::from_degrees(n(2), n(3), n(4)),
                n(9),
                n(10),
            )
        })
        .collect()
}

/// A gimbal's camera pose: optical axis `pitch` below the horizon toward `yaw`, no roll.
fn gimbal_pose(frame: &LocalTangentFrame, at: &Geodetic, pitch_deg: f64, yaw_deg: f64) -> ViewPose {
    let (pitch, yaw) = (pitch_deg.to_radians(), yaw_deg.to_radians());
    let right = Vector3::new(-yaw.sin(), yaw.cos(), 0.0);
    let axis = Vector3::new(yaw.cos(), yaw.sin(), 0.0) * pitch.cos() - Vector3::z() * pitch.sin();
    ViewPose {
        eye_local_m: frame.ned_of(at),
        rot_cam_to_local: frame.rot_ned_at_to_local(at)
            * Matrix3::from_columns(&[right, axis.cross(&right), axis]),
    }
}

/// The pose the render path solves from `start`: render, match, PnP, twice.
fn reference_pose(
    renderer: &mut Renderer,
    matcher: &mut FrameMatcher,
    gray: &[u8],
    camera: &Camera,
    start: ViewPose,
) -> Option<ViewPose> {
    let mut pose = start;
    for _ in 0..2 {
        let view = renderer.render(&[pose]).ok()?.remove(0);
        let m = matcher.match_frame(gray, camera, &view).ok()?;
        pose = ViewPose {
            eye_local_m: m.pnp.eye_local_m,
            rot_cam_to_local: m.pnp.rot_cam_to_local,
        };
    }
    Some(pose)
}

fn prediction(sigma_m: f64) -> Prediction {
    Prediction {
        body: BodyPose {
            position: Geodetic::from_degrees(0.0, 0.0, 0.0),
            rpy_rad: Vector3::zeros(),
        },
        cov_ned_m2: Matrix3::from_diagonal(&Vector3::new(sigma_m.powi(2), sigma_m.powi(2), 25.0)),
        sigma_att_rad: 2f64.to_radians(),
    }
}

/// The reference pose moved 200 m, a different direction for photo `k`. The attitude is the
/// reference's turned by 1.5 degrees, as an INS knows it: EXIF's gimbal yaw is reversed
/// (177-179 degrees off) in six of these photos (crates/fixtures/tests/vision_brighton.rs
/// prints it), which no INS would be, and which the capture's attitude check refuses.
fn moved_200_m(nominal: &ViewPose, reference: &ViewPose, k: usize) -> ViewPose {
    let bearing = (k as f64 * 77.0).to_radians();
    let tilt_axis = Vector3::new(bearing.sin(), 0.3, bearing.cos()).normalize();
    let mut moved = ViewPose {
        eye_local_m: nominal.eye_local_m,
        rot_cam_to_local: *Rotation3::from_axis_angle(
            &nalgebra::Unit::new_normalize(tilt_axis),
            1.5f64.to_radians(),
        )
        .matrix()
            * reference.rot_cam_to_local,
    };
    moved.eye_local_m += Vector3::new(bearing.cos(), bearing.sin(), 0.0) * 200.0;
    moved
}

/// A capture of its own for the prediction `at`, offered the photo three times a third of a
/// second apart (a camera's next frames): the first fix, and every report.
fn offer(
    world: &World,
    camera: &Camera,
    photo: &[u8],
    at: &ViewPose,
    clock: &StageClock,
) -> (Option<vanspr_capture::Fix>, Vec<String>) {
    let mut capture = GlobalCapture::new(world, camera).expect("an index");
    let mut reports = Vec::new();
    for attempt in 0..3 {
        let a = capture.attempt(photo, attempt * 333_000_000, at, &prediction(100.0), clock);
        reports.push(a.report.to_string());
        if a.fix.is_some() {
            return (a.fix, reports);
        }
    }
    (None, reports)
}

#[test]
fn real_photos_moved_200_m_are_captured_where_they_are_and_nowhere_else() {
    let world = vanspr_fixtures::sample_world("worlds/brighton/beach.toml");
    assert!(
        !world.map_index.is_empty(),
        "the Brighton world has a map index"
    );
    let o = world.metadata.origin;
    let frame = LocalTangentFrame::new(Geodetic::from_degrees(o[0], o[1], o[2]));
    let camera = fc300s();
    let mut renderer = Renderer::new(&world, &camera, RenderOptions::default()).expect("renderer");
    let mut matcher = FrameMatcher::new(MatchOptions::default()).expect("SIFT");
    let clock = StageClock::default();
    let (mut referenced, mut captured, mut consistent) = (0, 0, 0);
    for (k, (photo_path, position, pitch, yaw)) in exif().into_iter().enumerate() {
        let photo = read_gray(&photo_path, 1).expect("photo");
        let nominal = gimbal_pose(&frame, &position, pitch, yaw);
        let Some(reference) =
            reference_pose(&mut renderer, &mut matcher, &photo.pixels, &camera, nominal)
        else {
            println!("{}: no reference pose", photo_path.display());
            continue;
        };
        referenced += 1;
        let moved = moved_200_m(&nominal, &reference, k);
        let offer = |at: &ViewPose| offer(&world, &camera, &photo.pixels, at, &clock);
        let (fix, reports) = offer(&moved);
        let Some(fix) = fix else {
            println!(
                "{}: not captured: {}",
                photo_path.display(),
                reports.join(" / ")
            );
            continue;
        };
        captured += 1;
        let error = fix.eye_local_m - reference.eye_local_m;
        let cov = fix.cov_m2 + Matrix3::identity() * 0.05f64.powi(2);
        let d2 = (error.transpose() * cov.try_inverse().expect("invertible") * error)[(0, 0)];
        let within = d2 <= chi_square_quantile(0.9973, 3.0);
        consistent += usize::from(within);
        println!(
            "{}: fix {:.2} m from the reference (sigma {:.2} m, squared distance {d2:.1}){}",
            photo_path
                .file_name()
                .and_then(|n| n.to_str())
                .unwrap_or(""),
            error.norm(),
            fix.cov_m2.trace().sqrt(),
            if within { "" } else { "  BEYOND 3 SIGMA" }
        );
        // Nowhere else: 2 km east of the beach, with a sigma whose region does not reach it.
        let mut far = moved;
        far.eye_local_m = nominal.eye_local_m;
        far.eye_local_m += Vector3::new(0.0, 2000.0, 0.0);
        far.rot_cam_to_local = *Rotation3::from_axis_angle(&Vector3::z_axis(), 0.5f64.to_radians())
            .matrix()
            * far.rot_cam_to_local;
        let (fix_far, reports) = offer(&far);
        assert!(
            fix_far.is_none(),
            "{}: a fix 2 km away: {}",
            photo_path.display(),
            reports.join(" / ")
        );
    }
    println!("{referenced} photos with a reference pose, {captured} captured from 200 m, {consistent} within 3 sigma");
    // 13 of the 18 photos solve from EXIF by the render path (the first five see mostly water);
    // 9 of those were captured from 200 m when this was written.
    assert!(referenced >= 12, "{referenced} reference poses");
    assert!(
        captured * 3 >= referenced * 2,
        "{captured} of {referenced} captured"
    );
    assert_eq!(
        consistent, captured,
        "every accepted fix within 3 sigma of the reference"
    );
}
