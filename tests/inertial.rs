//! Acceptance of the inertial core: the mechanization against the independent
//! ECEF synthesis, long stationary runs, the Schuler period.

use nalgebra::{UnitQuaternion, Vector3};
use rustfft::{num_complex::Complex, FftPlanner};
use vanspr_geodesy::{Geodetic, LocalTangentFrame};
use vanspr_inertial::attitude::quat_from_rpy;
use vanspr_inertial::{BaroLoop, ImuCorrections, NavState, Strapdown};
use vanspr_runlog::{RigidTransform, TruthSample};
use vanspr_sim::{imu_mount, synthesize_imu, truth_at, FlightProfile, Oscillation};

fn nav_from_truth(t: &TruthSample) -> NavState {
    let r = t.rpy_deg.map(f64::to_radians);
    NavState {
        t_ns: t.t_ns,
        pos: Geodetic::from_degrees(t.lat_deg, t.lon_deg, t.h_m),
        v_ned_mps: t.v_ned_mps,
        q_b_to_n: quat_from_rpy(r.x, r.y, r.z),
    }
}

/// Position (m) and velocity (m/s) error of a state against truth.
fn errors(state: &NavState, truth: &TruthSample) -> (f64, f64) {
    let frame = LocalTangentFrame::new(Geodetic::from_degrees(
        truth.lat_deg,
        truth.lon_deg,
        truth.h_m,
    ));
    (
        frame.ned_of(&state.pos).norm(),
        (state.v_ned_mps - truth.v_ned_mps).norm(),
    )
}

fn fly_error_free(profile: &FlightProfile, mount: RigidTransform) -> (f64, f64) {
    let t0_ns = 1_000_000_000;
    let rows = synthesize_imu(profile, &mount, t0_ns, 100.0);
    let mut ins = Strapdown::new(
        nav_from_truth(&truth_at(profile, t0_ns, 0.0)),
        mount,
        ImuCorrections::default(),
    );
    for row in &rows {
        ins.step(row);
    }
    let end = ins.state();
    errors(
        end,
        &truth_at(profile, t0_ns, (end.t_ns - t0_ns) as f64 * 1e-9),
    )
}

#[test]
fn error_free_approach_through_a_rotated_offset_imu_ends_on_truth() {
    let mut profile = FlightProfile::approach(35.3, -117.8, 700.0, 30.0, 8.0, 8.0);
    profile.duration_s = 90.0;
    profile.wing_rock = Some(Oscillation {
        amplitude_deg: 15.0,
        period_s: 5.0,
        cycles: 2.0,
    });
    profile.pitch_rap = Some(Oscillation {
        amplitude_deg: 3.0,
        period_s: 3.0,
        cycles: 2.0,
    });
    profile.rebuild();
    let mount = imu_mount(0.02, -0.3, 1.7, Vector3::new(1.2, -0.4, 0.3));
    let (dp, dv) = fly_error_free(&profile, mount);
    eprintln!("approach, 90 s, error-free IMU: {dp:.5} m, {dv:.7} m/s");
    assert!(
        dp < 0.05 && dv < 0.001,
        "after 90 s: {dp:.4} m, {dv:.6} m/s"
    );
}

#[test]
fn error_free_cruise_ends_on_truth() {
    let profile = FlightProfile::cruise(-20.0, 150.0, 0.0, 2000.0, 45.0, 90.0);
    let (dp, dv) = fly_error_free(&profile, RigidTransform::identity());
    assert!(
        dp < 0.05 && dv < 0.001,
        "after 90 s: {dp:.4} m, {dv:.6} m/s"
    );
}

/// Free inertial at rest for `duration_s` with a baro loop held to the true height; returns the
/// NED position error at each whole second.
fn stand_still(tilt_about_north_rad: f64, duration_s: f64) -> Vec<Vector3<f64>> {
    let at = Geodetic::from_degrees(35.0, -117.0, 500.0);
    let profile = FlightProfile::stationary(at, 0.0, 1.0);
    let second = synthesize_imu(&profile, &RigidTransform::identity(), 0, 100.0);
    let truth = truth_at(&profile, 0, 0.0);
    let mut start = nav_from_truth(&truth);
    start.q_b_to_n = UnitQuaternion::from_scaled_axis(Vector3::new(tilt_about_north_rad, 0.0, 0.0))
        * start.q_b_to_n;
    let mut ins = Strapdown::new(start, RigidTransform::identity(), ImuCorrections::default());
    let mut baro = BaroLoop::new(100.0);
    let frame = LocalTangentFrame::new(at);
    let mut errors = Vec::new();
    for s in 0..duration_s as i64 {
        // At rest the exact rows repeat every second; only the stamps move on.
        for row in &second {
            let shifted = vanspr_runlog::ImuSample {
                t_ns: row.t_ns + s * 1_000_000_000,
                interval_start_ns: row.interval_start_ns + s * 1_000_000_000,
                ..*row
            };
            ins.step(&shifted);
            let mut state = *ins.state();
            baro.correct(&mut state, at.h_m, shifted.dt_s());
            ins.set_state(state);
        }
        errors.push(frame.ned_of(&ins.state().pos));
    }
    errors
}

#[test]
fn a_perfect_imu_at_rest_stays_within_a_metre_for_an_hour() {
    let errors = stand_still(0.0, 3600.0);
    let worst = errors.iter().map(|e| e.xy().norm()).fold(0.0, f64::max);
    eprintln!("stationary hour, perfect IMU: worst horizontal error {worst:.4} m");
    assert!(worst < 1.0, "{worst} m");
}

/// Period (s) of the strongest oscillation in `signal` (1 Hz samples): the peak of a
/// 64x zero-padded FFT, refined by a least-squares sinusoid fit around it, because three hours
/// hold only two Schuler cycles and the negative-frequency image pulls a plain DFT peak.
fn dominant_period_s(signal: &[f64]) -> (f64, f64) {
    let mean = signal.iter().sum::<f64>() / signal.len() as f64;
    let n = signal.len() * 64;
    let mut buffer: Vec<Complex<f64>> =
        signal.iter().map(|x| Complex::new(x - mean, 0.0)).collect();
    buffer.resize(n, Complex::new(0.0, 0.0));
    FftPlanner::new().plan_fft_forward(n).process(&mut buffer);
    let peak = (1..n / 2)
        .max_by(|a, b| buffer[*a].norm().total_cmp(&buffer[*b].norm()))
        .expect("non-empty");
    let fft_freq = peak as f64 / n as f64;
    // Residual of the best a cos + b sin + c fit at frequency f.
    let residual = |f: f64| {
        let w = std::f64::consts::TAU * f;
        let basis = |t: f64| nalgebra::Vector3::new((w * t).cos(), (w * t).sin(), 1.0);
        let (mut ata, mut atb) = (nalgebra::Matrix3::zeros(), nalgebra::Vector3::zeros());
        for (t, y) in signal.iter().enumerate() {
            let b = basis(t as f64);
            ata += b * b.transpose();
            atb += b * *y;
        }
        let coef = ata.lu().solve(&atb).expect("well-posed fit");
        signal
            .iter()
            .enumerate()
            .map(|(t, y)| (y - coef.dot(&basis(t as f64))).powi(2))
            .sum::<f64>()
    };
    let (mut lo, mut hi) = (fft_freq * 0.8, fft_freq * 1.2);
    for _ in 0..60 {
        let (a, b) = (lo + (hi - lo) * 0.382, lo + (hi - lo) * 0.618);
        if residual(a) < residual(b) {
            hi = b
        } else {
            lo = a
        }
    }
    (1.0 / fft_freq, 2.0 / (lo + hi))
}

#[test]
fn a_tilted_start_oscillates_at_the_schuler_period() {
    let errors = stand_still(1e-4, 3.0 * 3600.0);
    let east: Vec<f64> = errors.iter().map(|e| e.y).collect();
    let (fft_period, fitted_period) = dominant_period_s(&east);
    let amplitude = east.iter().fold(0.0f64, |m, e| m.max(e.abs()));
    eprintln!(
        "Schuler: FFT peak {:.2} min, refined {:.2} min, peak east error {amplitude:.1} m",
        fft_period / 60.0,
        fitted_period / 60.0
    );
    assert!(
        (fitted_period / 60.0 / 84.4 - 1.0).abs() < 0.01,
        "{} min",
        fitted_period / 60.0
    );
    // A 0.1 mrad tilt is R x 0.1 mrad = 640 m of peak-to-peak position error.
    assert!((600.0..1400.0).contains(&amplitude), "{amplitude}");
}
