//! The real camera: the 18 Brighton Beach drone photos against a world built from the same
//! survey's DSM and ortho. Each photo starts from its EXIF pose perturbed by 5 m and 3
//! degrees; render, match, PnP, and once more from the PnP pose. EXIF poses are consumer
//! GPS/AHRS (metre-level), so what is judged is consistency: enough inliers, a small
//! reprojection RMS, a camera centre within metres of EXIF and an optical axis within
//! degrees, and the same answer from two different perturbations.

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Rotation3, Unit, Vector3};
use rand_chacha::rand_core::{Rng, SeedableRng};
use vanspr_camera::Camera;
use vanspr_geodesy::{Geodetic, LocalTangentFrame};
use vanspr_render::{RenderOptions, Renderer, ViewPose};
use vanspr_vision::image_io::read_gray;
use vanspr_vision::{FrameMatcher, MatchOptions, PnpSolution};
use vanspr_world::World;

/// The repository's photos are the originals' luma box-averaged by this factor (their
/// PROVENANCE says how), so the camera below is the original's divided by it.
const FACTOR: u32 = 10;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The photo named in the EXIF table, as the repository holds it: 400 x 225 gray PNG.
fn photo_path(exif_image: &str) -> PathBuf {
    repo()
        .join("tiles/brighton-beach-20cm/photos")
        .join(Path::new(exif_image).with_extension("png"))
}

fn brighton_world() -> World {
    let dir = tempfile::tempdir().expect("temp dir");
    vworld::build::build_package(
        &repo().join("worlds/brighton/beach.toml"),
        &dir.path().join("brighton.vw"),
    )
    .expect("the Brighton world builds")
}

/// The DJI FC300S at 400 x 225: 3.61 mm focal length on a 6.17 mm wide sensor, 4000 px
/// across, divided by 10. At 40 m that is 17 cm a pixel, near the ortho's 20 cm: at 800 px
/// the photo is sharper than the render and inliers fall by a third. No distortion model is published for it; none is applied.
fn fc300s() -> Camera {
    let fu = 3.61 / 6.17 * 4000.0 / FACTOR as f64;
    let [w, h] = [4000 / FACTOR, 2250 / FACTOR];
    Camera {
        fu,
        fv: fu,
        cu: (w as f64 - 1.0) / 2.0,
        cv: (h as f64 - 1.0) / 2.0,
        k: [0.0; 3],
        p: [0.0; 2],
        size: [w, h],
    }
}

struct ExifPose {
    image: String,
    position: Geodetic,
    gimbal_pitch_deg: f64,
    gimbal_yaw_deg: f64,
}

fn exif_poses() -> Vec<ExifPose> {
    let mut reader =
        csv::Reader::from_path(repo().join("tiles/brighton-beach-20cm/camera_exif_poses.csv"))
            .expect("poses");
    reader
        .records()
        .map(|r| {
            let r = r.expect("row");
            let f = |i: usize| r[i].trim().parse::<f64>().expect("number");
            ExifPose {
                image: r[0].to_string(),
                position: Geodetic::from_degrees(f(2), f(3), f(4)),
                gimbal_pitch_deg: f(9),
                gimbal_yaw_deg: f(10),
            }
        })
        .collect()
}

/// The camera pose of a DJI gimbal: optical axis at `pitch` below the horizon toward `yaw`,
/// image up toward `yaw`, no roll (the gimbal's roll is 0 in every photo).
fn gimbal_pose(frame: &LocalTangentFrame, exif: &ExifPose) -> ViewPose {
    let (pitch, yaw) = (
        exif.gimbal_pitch_deg.to_radians(),
        exif.gimbal_yaw_deg.to_radians(),
    );
    let heading = Vector3::new(yaw.cos(), yaw.sin(), 0.0);
    let right = Vector3::new(-yaw.sin(), yaw.cos(), 0.0);
    let axis = heading * pitch.cos() - Vector3::z() * pitch.sin();
    let rot_ned = Matrix3::from_columns(&[right, axis.cross(&right), axis]);
    ViewPose {
        eye_local_m: frame.ned_of(&exif.position),
        rot_cam_to_local: frame.rot_ned_at_to_local(&exif.position) * rot_ned,
    }
}

fn perturbed(pose: &ViewPose, seed: u64) -> ViewPose {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut unit = || {
        let v = Vector3::new(
            rng.next_u32() as f64 / u32::MAX as f64 - 0.5,
            rng.next_u32() as f64 / u32::MAX as f64 - 0.5,
            rng.next_u32() as f64 / u32::MAX as f64 - 0.5,
        );
        v.normalize()
    };
    let (shift, axis) = (unit() * 5.0, Unit::new_normalize(unit()));
    ViewPose {
        eye_local_m: pose.eye_local_m + shift,
        rot_cam_to_local: pose.rot_cam_to_local
            * Rotation3::from_axis_angle(&axis, 3f64.to_radians()).matrix(),
    }
}

fn angle_deg(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    Rotation3::from_matrix_unchecked(a.transpose() * b)
        .angle()
        .to_degrees()
}

/// Render at `start`, match, PnP; then again from the PnP pose.
fn solve(
    renderer: &mut Renderer,
    matcher: &mut FrameMatcher,
    gray: &[u8],
    camera: &Camera,
    start: ViewPose,
) -> Option<(PnpSolution, usize, usize)> {
    let mut pose = start;
    let mut last = None;
    for _ in 0..2 {
        let view = renderer.render(&[pose]).expect("render").remove(0);
        let Ok(m) = matcher.match_frame(gray, camera, &view) else {
            return last;
        };
        pose = ViewPose {
            eye_local_m: m.pnp.eye_local_m,
            rot_cam_to_local: m.pnp.rot_cam_to_local,
        };
        last = Some((m.pnp, m.putative, m.keypoints[0]));
    }
    last
}

#[test]
fn real_photos_solve_consistently_against_the_brighton_world() {
    let world = brighton_world();
    let o = world.metadata.origin;
    let frame = LocalTangentFrame::new(Geodetic::from_degrees(o[0], o[1], o[2]));
    let camera = fc300s();
    let mut renderer = Renderer::new(&world, &camera, RenderOptions::default()).expect("renderer");
    let mut matcher = FrameMatcher::new(MatchOptions::default()).expect("SIFT");
    let mut good = 0;
    println!("photo        inliers/putative  RMS px  from EXIF: m  axis deg  yaw deg   two starts agree: m   deg   inliers per keypoint");
    let mut fractions = Vec::new();
    for (k, exif) in exif_poses().iter().enumerate() {
        let photo = read_gray(&photo_path(&exif.image), 1).expect("photo");
        assert_eq!([photo.width, photo.height], camera.size, "{}", exif.image);
        let nominal = gimbal_pose(&frame, exif);
        let a = solve(
            &mut renderer,
            &mut matcher,
            &photo.pixels,
            &camera,
            perturbed(&nominal, 2 * k as u64),
        );
        let b = solve(
            &mut renderer,
            &mut matcher,
            &photo.pixels,
            &camera,
            perturbed(&nominal, 2 * k as u64 + 1),
        );
        let (Some((a, putative, keypoints)), Some((b, _, _))) = (a, b) else {
            println!("{}  no solution", exif.image);
            continue;
        };
        let from_exif = (a.eye_local_m - nominal.eye_local_m).norm();
        let axis_deg = (a.rot_cam_to_local * Vector3::z())
            .angle(&(nominal.rot_cam_to_local * Vector3::z()))
            .to_degrees();
        let yaw_deg = angle_deg(&a.rot_cam_to_local, &nominal.rot_cam_to_local);
        let agree = (a.eye_local_m - b.eye_local_m).norm();
        let agree_deg = angle_deg(&a.rot_cam_to_local, &b.rot_cam_to_local);
        println!(
            "{}  {:>4}/{:<4}          {:>5.2}   {:>6.2}    {:>6.2}   {:>6.1}   {:>8.3} {:>6.3}   {:.3}",
            exif.image,
            a.inliers.len(),
            putative,
            a.reprojection_rms_px,
            from_exif,
            axis_deg,
            yaw_deg,
            agree,
            agree_deg,
            a.inliers.len() as f64 / keypoints.max(1) as f64
        );
        fractions.push(a.inliers.len() as f64 / keypoints.max(1) as f64);
        if a.inliers.len() >= 15
            && a.reprojection_rms_px < 1.5
            && from_exif < 10.0
            && axis_deg < 5.0
            && agree < 1.0
            && agree_deg < 1.5
        {
            good += 1;
        }
    }
    fractions.sort_by(f64::total_cmp);
    println!(
        "inliers per photo keypoint, median of the solved photos: {:.3} (tests/truth_frames.rs holds the simulator's gap to it)",
        fractions.get(fractions.len() / 2).copied().unwrap_or(f64::NAN)
    );
    // Measured: 12 of 18. The first strip (0018-0023) looks mostly at forest the point cloud
    // left void, and gives no solution or an inconsistent one for four of its six photos. In 0024-0029 the EXIF gimbal
    // yaw is 180 degrees from the image's true orientation; SIFT is rotation invariant and
    // PnP finds the flip, which the yaw column shows.
    assert!(good >= 10, "only {good} of 18 photos solved consistently");
}
