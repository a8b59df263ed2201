//! A whole inertial run log: run.toml, imu0/, baro0/ where asked, and truth/.

use nalgebra::Vector3;
use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;
use vanspr_geodesy::{rot_ecef_to_ned, Geodetic};
use vanspr_inertial::attitude::rpy_deg_from_quat;
use vanspr_inertial::ImuErrorModel;
use vanspr_runlog::{
    CameraStream, Epoch, ImuSensor, ImuStream, RigidTransform, RunLog, RunToml, Truth,
    TruthCalibration, TruthSample, RUN_FORMAT,
};

use crate::baro::{simulate_baro, BaroSimSpec};
use crate::handoff::{draw_handoff, HandoffSigmas};
use crate::imu_synth::{synthesize_imu, ImuErrorRealization};
use crate::landmarks::{simulate_landmarks, LandmarkRun, LandmarkSimSpec};
use crate::profile::FlightProfile;

/// What to simulate.
#[derive(Clone, Debug)]
pub struct RunSpec {
    /// Run name for `run.toml`.
    pub name: String,
    /// The trajectory.
    pub profile: FlightProfile,
    /// The IMU's error model; `None` for a perfect IMU.
    pub imu_errors: Option<ImuErrorModel>,
    /// The IMU's mounting in the body.
    pub imu_mount: RigidTransform,
    /// IMU rate.
    pub imu_rate_hz: f64,
    /// Handoff time (the profile's time zero), ns.
    pub t0_ns: i64,
    /// Handoff error sigmas; zero sigmas are not allowed by `run.toml`, so a perfect handoff
    /// is `exact_handoff` instead.
    pub handoff: HandoffSigmas,
    /// Hand off the exact truth (still stating `handoff`'s sigmas).
    pub exact_handoff: bool,
    /// A lost handoff: its horizontal position error exactly this long, metres, in a
    /// direction drawn from the seed (the other errors drawn as usual).
    pub lost_by_m: Option<f64>,
    /// Truth output rate.
    pub truth_rate_hz: f64,
    /// Seed of every random draw.
    pub seed: u64,
    /// Landmark observations to simulate with the run, if any.
    pub landmarks: Option<LandmarkSimSpec>,
    /// A barometer to simulate with the run, if any.
    pub baro: Option<BaroSimSpec>,
}

impl RunSpec {
    /// An HG1700 run with default handoff errors, 100 Hz IMU and truth.
    pub fn hg1700(name: &str, profile: FlightProfile, seed: u64) -> Self {
        Self {
            name: name.into(),
            profile,
            imu_errors: Some(ImuErrorModel::hg1700()),
            imu_mount: RigidTransform::identity(),
            imu_rate_hz: 100.0,
            t0_ns: 1_000_000_000,
            handoff: HandoffSigmas::default(),
            exact_handoff: false,
            lost_by_m: None,
            truth_rate_hz: 100.0,
            seed,
            landmarks: None,
            baro: None,
        }
    }
}

/// The true pose of the body at `t_s` after the start.
pub fn truth_at(profile: &FlightProfile, t0_ns: i64, t_s: f64) -> TruthSample {
    let k = profile.kinematics(t_s);
    let pos = Geodetic::from_ecef(&k.p_b_in_e);
    let rot_e_to_n = rot_ecef_to_ned(pos.lat_rad, pos.lon_rad);
    let q_b_to_n = nalgebra::UnitQuaternion::from_matrix(&rot_e_to_n) * k.q_b_to_e;
    TruthSample {
        t_ns: t0_ns + (t_s * 1e9).round() as i64,
        lat_deg: pos.lat_deg(),
        lon_deg: pos.lon_deg(),
        h_m: pos.h_m,
        v_ned_mps: rot_e_to_n * k.v_b_in_e,
        rpy_deg: rpy_deg_from_quat(&q_b_to_n),
    }
}

fn sensor_yaml(model: Option<&ImuErrorModel>, rate_hz: f64, mount: RigidTransform) -> ImuSensor {
    let m = model.copied().unwrap_or(ImuErrorModel {
        gyro_noise_density: 0.0,
        accel_noise_density: 0.0,
        gyro_bias_sigma_radps: 0.0,
        accel_bias_sigma_mps2: 0.0,
        gyro_scale_factor_sigma: 0.0,
        accel_scale_factor_sigma: 0.0,
        ..ImuErrorModel::hg1700()
    });
    ImuSensor {
        rate_hz,
        t_bs: mount,
        gyroscope_noise_density: m.gyro_noise_density,
        gyroscope_random_walk: 0.0,
        accelerometer_noise_density: m.accel_noise_density,
        accelerometer_random_walk: 0.0,
        gyroscope_bias_sigma: Some(m.gyro_bias_sigma_radps),
        gyroscope_bias_tau: Some(m.gyro_bias_tau_s),
        accelerometer_bias_sigma: Some(m.accel_bias_sigma_mps2),
        accelerometer_bias_tau: Some(m.accel_bias_tau_s),
        gyroscope_scale_factor_ppm: Some(m.gyro_scale_factor_sigma * 1e6),
        accelerometer_scale_factor_ppm: Some(m.accel_scale_factor_sigma * 1e6),
        gyroscope_range: None,
        accelerometer_range: None,
    }
}

/// A simulated run: the log, and the truths its files have no column for.
#[derive(Clone, Debug)]
pub struct SimulatedRun {
    /// The run log (IMU, handoff, truth).
    pub log: RunLog,
    /// The gyro scale-factor errors drawn (ratios, sensor axes); zero for a perfect IMU.
    pub gyro_scale_factor: Vector3<f64>,
    /// The accelerometer scale-factor errors drawn.
    pub accel_scale_factor: Vector3<f64>,
    /// The landmark stream and its truths, when simulated.
    pub landmarks: Option<LandmarkRun>,
}

/// The handoff drawn about the truth at its start with its stated sigmas, or the truth itself
/// (with those sigmas) for an exact handoff.
fn handoff(spec: &RunSpec, start: &TruthSample) -> vanspr_runlog::Handoff {
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed ^ 0x4A4E_D0FF);
    let mut init = draw_handoff(start, &spec.handoff, &mut rng);
    if let Some(metres) = spec.lost_by_m {
        // Its own stream, so that the run's other draws are those of the same seed unlost.
        let mut direction = ChaCha8Rng::seed_from_u64(spec.seed ^ 0x105E_D1A7);
        let bearing = rand_chacha::rand_core::Rng::next_u64(&mut direction) as f64
            / u64::MAX as f64
            * std::f64::consts::TAU;
        let frame = vanspr_geodesy::LocalTangentFrame::new(vanspr_geodesy::Geodetic::from_degrees(
            start.lat_deg,
            start.lon_deg,
            start.h_m,
        ));
        let drawn = frame.ned_of(&vanspr_geodesy::Geodetic::from_degrees(
            init.lat_deg,
            init.lon_deg,
            init.h_m,
        ));
        let moved = frame.geodetic_of(&nalgebra::Vector3::new(
            metres * bearing.cos(),
            metres * bearing.sin(),
            drawn.z,
        ));
        init.lat_deg = moved.lat_deg();
        init.lon_deg = moved.lon_deg();
        init.h_m = moved.h_m;
    }
    if !spec.exact_handoff {
        return init;
    }
    vanspr_runlog::Handoff {
        lat_deg: start.lat_deg,
        lon_deg: start.lon_deg,
        h_m: start.h_m,
        vel_ned_mps: start.v_ned_mps.into(),
        rpy_deg: start.rpy_deg.into(),
        ..init
    }
}

/// Simulate the run: exact IMU, seeded errors, truth, handoff. Deterministic per seed.
pub fn simulate_run(spec: &RunSpec) -> SimulatedRun {
    let true_rows = synthesize_imu(&spec.profile, &spec.imu_mount, spec.t0_ns, spec.imu_rate_hz);
    let (rows, imu_errors, (gyro_scale_factor, accel_scale_factor)) = match spec.imu_errors {
        Some(model) => {
            let mut realization = ImuErrorRealization::new(model, spec.seed);
            let (rows, biases) = realization.corrupt(&true_rows);
            (rows, Some(biases), realization.scale_factors())
        }
        None => (true_rows, None, (Vector3::zeros(), Vector3::zeros())),
    };
    let truth_period_s = 1.0 / spec.truth_rate_hz;
    let truth_count = (spec.profile.duration_s / truth_period_s).floor() as usize;
    let tspi: Vec<TruthSample> = (0..=truth_count)
        .map(|k| truth_at(&spec.profile, spec.t0_ns, k as f64 * truth_period_s))
        .collect();
    let init = handoff(spec, &tspi[0]);
    let baro = spec
        .baro
        .as_ref()
        .map(|b| simulate_baro(&spec.profile, spec.t0_ns, b, init.h_m, spec.seed));
    let landmarks = spec.landmarks.as_ref().map(|l| {
        let mut rng = ChaCha8Rng::seed_from_u64(spec.seed ^ 0x1A4D_3A4C);
        (
            l,
            simulate_landmarks(&spec.profile, spec.t0_ns, l, &mut rng),
        )
    });
    let camera = landmarks.as_ref().map(|(l, run)| CameraStream {
        sensor: l
            .rig
            .sensor(-l.latency.ground_mean_s, l.latency.jitter_sd_s),
        frames: run.frames.clone(),
        landmarks: Some(run.observations.clone()),
        landmark_accuracy: Some(l.accuracy),
    });
    let calibration = TruthCalibration {
        timeshift_cam_imu_s: landmarks.as_ref().map(|(_, run)| -run.flight_latency_s),
        camera_mount_rotation_deg: landmarks
            .as_ref()
            .map(|(l, _)| l.rig.misalignment_rad.map(f64::to_degrees).into()),
        map_shift_ne_m: landmarks.as_ref().map(|(_, run)| run.map_shift_ne_m),
        dem_bias_m: None,
        gyro_scale_factor: Some(gyro_scale_factor.into()),
        accel_scale_factor: Some(accel_scale_factor.into()),
        baro_scale: baro.as_ref().map(|(_, _, scale)| *scale),
    };
    let log = RunLog {
        dir: std::path::PathBuf::new(),
        run: RunToml {
            format: RUN_FORMAT.into(),
            name: spec.name.clone(),
            epoch: Epoch::Relative,
            init,
        },
        imu: ImuStream {
            sensor: sensor_yaml(spec.imu_errors.as_ref(), spec.imu_rate_hz, spec.imu_mount),
            samples: rows,
            gaps: vec![],
        },
        camera,
        baro: baro.as_ref().map(|(stream, _, _)| stream.clone()),
        truth: Some(Truth {
            tspi,
            imu_errors,
            calibration: Some(calibration),
            map_vertical: landmarks.as_ref().map(|(_, run)| run.map_vertical.clone()),
            baro_bias: baro.map(|(_, truth, _)| truth),
        }),
        problems: vec![],
    };
    SimulatedRun {
        log,
        gyro_scale_factor,
        accel_scale_factor,
        landmarks: landmarks.map(|(_, run)| run),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A lost handoff is exactly its distance off horizontally and otherwise the same run:
    /// its height, velocity and attitude errors are the unlost run's draws.
    #[test]
    fn a_lost_handoff_is_off_by_its_distance_and_its_other_errors_are_the_runs_own() {
        let profile = FlightProfile::cruise(0.3, 6.7, 600.0, 120.0, 30.0, 10.0);
        let start = truth_at(&profile, 1_000_000_000, 0.0);
        let mut spec = RunSpec::hg1700("lost", profile, 42);
        let unlost = handoff(&spec, &start);
        spec.lost_by_m = Some(1500.0);
        let lost = handoff(&spec, &start);
        let frame = vanspr_geodesy::LocalTangentFrame::new(vanspr_geodesy::Geodetic::from_degrees(
            start.lat_deg,
            start.lon_deg,
            start.h_m,
        ));
        let at = |h: &vanspr_runlog::Handoff| {
            frame.ned_of(&vanspr_geodesy::Geodetic::from_degrees(
                h.lat_deg, h.lon_deg, h.h_m,
            ))
        };
        let (off, unlost_off) = (at(&lost), at(&unlost));
        assert!((off.xy().norm() - 1500.0).abs() < 1e-6, "{off:?}");
        assert!(
            (off.z - unlost_off.z).abs() < 1e-6,
            "{off:?} against {unlost_off:?}"
        );
        assert_eq!(lost.vel_ned_mps, unlost.vel_ned_mps);
        assert_eq!(lost.rpy_deg, unlost.rpy_deg);
    }

    #[test]
    fn truth_velocity_is_ned_and_matches_the_track() {
        let p = FlightProfile::cruise(35.0, -117.0, 700.0, 500.0, 90.0, 10.0);
        let t = truth_at(&p, 0, 5.0);
        // A straight line in the start's tangent plane turns against the local NED by meridian
        // convergence and Earth curvature: 320 m east at 35 N is 3.5e-5 rad, 2 mm/s here.
        assert!(
            t.v_ned_mps.x.abs() < 5e-3 && t.v_ned_mps.y > 60.0,
            "{}",
            t.v_ned_mps
        );
        assert!((t.rpy_deg.z - 90.0).abs() < 0.01, "{}", t.rpy_deg);
        assert!(Vector3::new(t.rpy_deg.x, 0.0, 0.0).norm() < 1e-9);
    }
}
