//! Landmark logs (`cam0/landmarks.csv`): known world points observed in simulated frames, for
//! proving the tight update on known correspondences before vision feeds it.
//!
//! Each frame is captured at a regular rate and stamped late by the latency model. Points are
//! tracked while they stay in view (with a small chance of losing each track per frame), and
//! new points are found by casting rays through random pixels onto the terrain. A point's
//! observation is the true point projected through the true pose, the true mount and the true
//! lens at the true capture time, plus pixel noise; a fraction are outliers (a random pixel).
//! The position written for a point is the map's, with its shared and individual errors.

use nalgebra::{Vector2, Vector3};
use rand_chacha::ChaCha8Rng;
use vanspr_geodesy::{Geodetic, LocalTangentFrame};
use vanspr_runlog::{FrameRef, LandmarkAccuracy, LandmarkObservation, MapVerticalSample};

use crate::latency::LatencyModel;
use crate::map_errors::MapErrors;
use crate::profile::FlightProfile;
use crate::rig::CameraRig;
use crate::terrain::SyntheticTerrain;
use crate::{standard_normal, uniform};

/// What to observe and how badly.
#[derive(Clone, Debug)]
pub struct LandmarkSimSpec {
    /// The camera.
    pub rig: CameraRig,
    /// The map's stated accuracy, also the distribution its errors are drawn from.
    pub accuracy: LandmarkAccuracy,
    /// Frame latency.
    pub latency: LatencyModel,
    /// The ground the points lie on.
    pub terrain: SyntheticTerrain,
    /// Points observed per frame (the top-up target).
    pub points_per_frame: usize,
    /// Fraction of observations replaced by a random pixel.
    pub outlier_fraction: f64,
    /// Chance of losing each track from one frame to the next.
    pub track_loss_per_frame: f64,
    /// Farthest point considered, metres.
    pub max_range_m: f64,
}

impl LandmarkSimSpec {
    /// The defaults: the thesis camera, about 150 points per frame at 3 fps, 5 %
    /// outliers, 0.7 px noise, a 2 m site shift, a 1.5 m vertical bias correlated over 300 m
    /// and 0.3 m per point, over rolling terrain at the site.
    pub fn thesis_defaults(terrain: SyntheticTerrain) -> Self {
        Self {
            rig: CameraRig::thesis(),
            accuracy: LandmarkAccuracy {
                pixel_sigma_px: 0.7,
                horizontal_shift_sigma_m: 2.0,
                vertical_bias_sigma_m: 1.5,
                vertical_bias_correlation_m: 300.0,
                point_sigma_m: 0.3,
            },
            latency: LatencyModel::thesis(),
            terrain,
            points_per_frame: 150,
            outlier_fraction: 0.05,
            track_loss_per_frame: 0.05,
            max_range_m: 20_000.0,
        }
    }
}

/// A simulated landmark stream and the truths behind it.
#[derive(Clone, Debug)]
pub struct LandmarkRun {
    /// The frame index (stamps; no images).
    pub frames: Vec<FrameRef>,
    /// Every observation, in stamp order.
    pub observations: Vec<LandmarkObservation>,
    /// True capture time of each frame, seconds after the start.
    pub capture_s: Vec<f64>,
    /// The flight's mean latency, seconds.
    pub flight_latency_s: f64,
    /// The map's true horizontal shift (true = map + shift), north and east, metres.
    pub map_shift_ne_m: [f64; 2],
    /// Each frame's true map vertical offset: the mean over its points of the smooth vertical
    /// bias (map height minus true height), which no camera can tell from a height error.
    /// Frames without points have none.
    pub map_vertical: Vec<MapVerticalSample>,
}

struct Landmark {
    id: u64,
    true_e: Vector3<f64>,
    map: Geodetic,
    /// The smooth vertical bias at the point (map minus true height), without its own error.
    vertical_bias_m: f64,
}

/// A point seen in a frame: its id, map position, true pixel and smooth vertical bias.
struct Seen {
    id: u64,
    map: Geodetic,
    px: Vector2<f64>,
    vertical_bias_m: f64,
}

/// One frame's points: the pool's landmarks still in view (each lost with the track-loss
/// probability), topped up to `points_per_frame` with new ones where random pixels' rays meet
/// the terrain, their map positions drawn with the map's errors.
fn frame_points(
    spec: &LandmarkSimSpec,
    map_errors: &MapErrors,
    (cam_e, rot_c_to_e): (&Vector3<f64>, &nalgebra::Matrix3<f64>),
    pool: &mut Vec<Landmark>,
    next_id: &mut u64,
    rng: &mut ChaCha8Rng,
) -> Vec<Seen> {
    let rig = &spec.rig;
    let [width, height] = rig.camera.size.map(f64::from);
    let project = |p_e: &Vector3<f64>| {
        let p_c = rot_c_to_e.transpose() * (p_e - cam_e);
        (p_c.z > 50.0)
            .then(|| rig.camera.project(&p_c))
            .flatten()
            .filter(|px| rig.camera.contains(px))
    };
    let mut seen: Vec<Seen> = Vec::new();
    pool.retain(|lm| match project(&lm.true_e) {
        Some(px) if uniform(rng) >= spec.track_loss_per_frame => {
            seen.push(Seen {
                id: lm.id,
                map: lm.map,
                px,
                vertical_bias_m: lm.vertical_bias_m,
            });
            true
        }
        _ => false,
    });
    let mut tries = 0;
    while seen.len() < spec.points_per_frame && tries < 4 * spec.points_per_frame {
        tries += 1;
        let px = Vector2::new(uniform(rng) * width - 0.5, uniform(rng) * height - 0.5);
        let Some(ray_c) = rig.camera.ray(&px) else {
            continue;
        };
        let Some(true_e) = spec
            .terrain
            .intersect(cam_e, &(rot_c_to_e * ray_c), spec.max_range_m)
        else {
            continue;
        };
        let Some(px) = project(&true_e) else { continue };
        let at = Geodetic::from_ecef(&true_e);
        let (north, east) = spec.terrain.north_east_m(at.lat_rad, at.lon_rad);
        let map =
            LocalTangentFrame::new(at).geodetic_of(&map_errors.point_error_ned(north, east, rng));
        let vertical_bias_m = map_errors.vertical_bias_m(north, east);
        pool.push(Landmark {
            id: *next_id,
            true_e,
            map,
            vertical_bias_m,
        });
        seen.push(Seen {
            id: *next_id,
            map,
            px,
            vertical_bias_m,
        });
        *next_id += 1;
    }
    seen
}

/// Simulate the landmark observations of a flight.
pub fn simulate_landmarks(
    profile: &FlightProfile,
    t0_ns: i64,
    spec: &LandmarkSimSpec,
    rng: &mut ChaCha8Rng,
) -> LandmarkRun {
    let map_errors = MapErrors::draw(&spec.accuracy, rng);
    let flight_latency_s = spec.latency.draw_flight_mean(rng);
    let rig = &spec.rig;
    let rot_c_to_b = rig.true_rot_c_to_b();
    let [width, height] = rig.camera.size.map(f64::from);
    let mut pool: Vec<Landmark> = Vec::new();
    let mut next_id = 1u64;
    let mut run = LandmarkRun {
        frames: vec![],
        observations: vec![],
        capture_s: vec![],
        flight_latency_s,
        map_shift_ne_m: map_errors.shift_ne_m,
        map_vertical: vec![],
    };
    let mut last_stamp_ns = t0_ns;
    for k in 1.. {
        let capture_s = k as f64 / rig.rate_hz;
        if capture_s > profile.duration_s {
            break;
        }
        let latency = spec.latency.draw_frame(flight_latency_s, rng);
        let stamp_ns = crate::latency::logged_stamp_ns(t0_ns, capture_s, latency, last_stamp_ns);
        if (stamp_ns - t0_ns) as f64 * 1e-9 > profile.duration_s {
            break;
        }
        last_stamp_ns = stamp_ns;
        let kin = profile.kinematics(capture_s);
        let rot_b_to_e = kin.q_b_to_e.to_rotation_matrix();
        let cam_e = kin.p_b_in_e + rot_b_to_e * rig.nominal_mount.translation_m;
        let rot_c_to_e = rot_b_to_e.matrix() * rot_c_to_b;
        let seen = frame_points(
            spec,
            &map_errors,
            (&cam_e, &rot_c_to_e),
            &mut pool,
            &mut next_id,
            rng,
        );
        if !seen.is_empty() {
            run.map_vertical.push(MapVerticalSample {
                t_ns: stamp_ns,
                down_m: seen.iter().map(|p| p.vertical_bias_m).sum::<f64>() / seen.len() as f64,
            });
        }
        for Seen { id, map, px, .. } in seen {
            let measured = if uniform(rng) < spec.outlier_fraction {
                Vector2::new(uniform(rng) * width - 0.5, uniform(rng) * height - 0.5)
            } else {
                px + Vector2::new(standard_normal(rng), standard_normal(rng))
                    * spec.accuracy.pixel_sigma_px
            };
            run.observations.push(LandmarkObservation {
                t_ns: stamp_ns,
                id,
                lat_deg: map.lat_deg(),
                lon_deg: map.lon_deg(),
                h_m: map.h_m,
                u_px: measured.x,
                v_px: measured.y,
            });
        }
        run.frames.push(FrameRef {
            t_ns: stamp_ns,
            filename: format!("{stamp_ns}.png"),
        });
        run.capture_s.push(capture_s);
    }
    run
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_chacha::rand_core::SeedableRng;

    /// Over flat ground with no horizontal or per-point map error, each point's map height
    /// minus the ground's is the smooth vertical bias alone, so a frame's recorded vertical
    /// offset must be their mean, frame by frame.
    #[test]
    fn each_frames_map_vertical_is_the_mean_bias_of_its_points() {
        let ground_h_m = 250.0;
        let terrain = SyntheticTerrain::flat(35.68, -120.75, ground_h_m);
        let mut spec = LandmarkSimSpec::thesis_defaults(terrain);
        spec.accuracy.horizontal_shift_sigma_m = 0.0;
        spec.accuracy.point_sigma_m = 0.0;
        let mut profile = FlightProfile::cruise(35.68, -120.75, ground_h_m, 600.0, 40.0, 10.0);
        profile.rebuild();
        let run = simulate_landmarks(&profile, 0, &spec, &mut ChaCha8Rng::seed_from_u64(7));
        assert_eq!(run.map_vertical.len(), run.frames.len());
        let spread = run
            .map_vertical
            .iter()
            .map(|s| s.down_m.abs())
            .fold(0.0, f64::max);
        assert!(spread > 0.05, "a 1.5 m field should show: {spread}");
        for MapVerticalSample {
            t_ns,
            down_m: recorded,
        } in &run.map_vertical
        {
            let heights: Vec<f64> = run
                .observations
                .iter()
                .filter(|o| o.t_ns == *t_ns)
                .map(|o| o.h_m - ground_h_m)
                .collect();
            let mean = heights.iter().sum::<f64>() / heights.len() as f64;
            assert!(
                (mean - recorded).abs() < 1e-6,
                "frame {t_ns}: points {mean} m, recorded {recorded} m"
            );
        }
    }
}
