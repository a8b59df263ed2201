//! The tight landmark update (issue 6): its measurement model against the simulator, and
//! the suite of simulated runs.

use nalgebra::{DVector, Vector2};
use vanspr_camera::Camera;
use vanspr_geodesy::Geodetic;
use vanspr_inertial::attitude::quat_from_rpy;
use vanspr_inertial::{ImuCorrections, NavState};
use vanspr_sim::{simulate_run, FlightProfile, LandmarkSimSpec, Oscillation, RunSpec, SyntheticTerrain};
use vanspr_ukf::{FilterState, StateLayout};
use vanspr_updater::{LandmarkUpdateOptions, LandmarkUpdater};

// At the true state, true time offset and true mount, with no map errors and no outliers, the
// model must put every observed point within pixel noise of where the simulator saw it.
#[test]
fn the_measurement_model_reproduces_the_simulated_observations_at_the_true_state() {
    let mut profile = FlightProfile::approach(35.68, -120.75, 250.0, 30.0, 8.0, 10.0);
    profile.duration_s = 30.0;
    profile.wing_rock = Some(Oscillation { amplitude_deg: 10.0, period_s: 4.0, cycles: 2.0 });
    profile.rebuild();
    let mut landmarks = LandmarkSimSpec::issue6(SyntheticTerrain::rolling(35.68, -120.75, 250.0, 9));
    landmarks.accuracy.horizontal_shift_sigma_m = 0.0;
    landmarks.accuracy.vertical_bias_sigma_m = 0.0;
    landmarks.accuracy.point_sigma_m = 0.0;
    landmarks.accuracy.pixel_sigma_px = 1e-6;
    landmarks.outlier_fraction = 0.0;
    let rig = landmarks.rig;
    let mut spec = RunSpec::hg1700("model", profile.clone(), 4);
    spec.landmarks = Some(landmarks);
    let run = simulate_run(&spec);
    let sim = run.landmarks.as_ref().expect("landmarks");
    let camera = run.log.camera.as_ref().expect("camera");
    let layout = StateLayout { time_offset: true, mount_rotation: true, ..StateLayout::core() };
    let updater = LandmarkUpdater::new(Camera::from_sensor(&camera.sensor), camera.sensor.t_bs, Default::default(), 0.0, &layout, None, Geodetic::from_degrees(35.68, -120.75, 250.0), LandmarkUpdateOptions::default()).expect("updater");
    let observations = camera.landmarks.as_ref().expect("observations");
    let mut worst: f64 = 0.0;
    for (frame, capture_s) in camera.frames.iter().zip(&sim.capture_s) {
        // The true state at the IMU row just before the true capture time.
        let row_s = (capture_s * 100.0).floor() / 100.0;
        let truth = vanspr_sim::truth_at(&profile, spec.t0_ns, row_s);
        let r = truth.rpy_deg.map(f64::to_radians);
        let body_rate = profile.kinematics(row_s).w_eb_in_b;
        let state = FilterState {
            nav: NavState { t_ns: truth.t_ns, pos: Geodetic::from_degrees(truth.lat_deg, truth.lon_deg, truth.h_m), v_ned_mps: truth.v_ned_mps, q_b_to_n: quat_from_rpy(r.x, r.y, r.z) },
            imu: ImuCorrections::default(),
            // This frame's own latency, so that the model is asked about the true capture time.
            extra: DVector::from_vec(vec![capture_s - (frame.t_ns - spec.t0_ns) as f64 * 1e-9, rig.misalignment_rad.x, rig.misalignment_rad.y, rig.misalignment_rad.z]),
        };
        let frame_obs: Vec<_> = observations.iter().filter(|o| o.t_ns == frame.t_ns).copied().collect();
        let predicted = updater.predict(&state, frame.t_ns, &frame_obs, &body_rate);
        for (o, p) in frame_obs.iter().zip(&predicted) {
            let measured = updater.undistort(&Vector2::new(o.u_px, o.v_px)).expect("undistorts");
            worst = worst.max((measured - p.expect("in front")).norm());
        }
    }
    eprintln!("measurement model at the true state: worst discrepancy {worst:.4} px");
    assert!(worst < 0.05, "worst model-vs-simulator discrepancy {worst} px");
}
