//! `vanspr calibrate --log RUN [--world W] --out cam0.yaml`: the camera's time offset and mount
//! rotation estimated from a run, written as a Kalibr-style `sensor.yaml` that `vanspr fly`
//! takes with its stated sigmas.
//!
//! The run is flown with the tight update (landmarks, or vision with `--world`), which carries
//! the offset and mount as states. Both are constants, so the filter's estimate at the run's
//! end, which has seen every frame, is also the smoothed estimate for every time of the run,
//! with the same covariance: no backward pass adds to it.

use anyhow::{bail, Context, Result};
use nalgebra::{Rotation3, Vector3};
use vanspr_flight::{fly_landmarks, fly_vision, NoProgress, RunOptions, RunOutput};
use vanspr_runlog::{CameraSensor, RunLog};

use crate::flags::CalibrateArgs;

/// The estimates of the offset and mount, each with its sigma, at the end of the run.
struct Calibration {
    timeshift_s: f64,
    timeshift_sigma_s: f64,
    mount_rad: Vector3<f64>,
    mount_sigma_rad: Vector3<f64>,
}

fn calibration_of(output: &RunOutput) -> Result<Calibration> {
    let filter = &output.filter;
    let layout = filter.layout();
    let first_extra = layout.dim() - layout.extra_len();
    let sigma = |i: usize| filter.covariance()[(i, i)].max(0.0).sqrt();
    let (Some(tau), Some(mount)) = (layout.time_offset_index(), layout.mount_index()) else {
        bail!("the flight carried no time-offset or mount state");
    };
    let extra = &filter.mean().extra;
    Ok(Calibration {
        timeshift_s: extra[tau - first_extra],
        timeshift_sigma_s: sigma(tau),
        mount_rad: Vector3::from_fn(|k, _| extra[mount - first_extra + k]),
        mount_sigma_rad: Vector3::from_fn(|k, _| sigma(mount + k)),
    })
}

/// The log's camera file with the calibration applied: the offset, the rotation of `T_BS`
/// corrected (R_true = Exp(r) R_nominal), and both sigmas as extension keys.
fn calibrated_sensor(sensor: &CameraSensor, c: &Calibration) -> CameraSensor {
    let mut out = sensor.clone();
    out.timeshift_cam_imu_s = Some(c.timeshift_s);
    out.timeshift_cam_imu_sigma_s = Some(c.timeshift_sigma_s);
    out.t_bs.rot_s_to_b = Rotation3::new(c.mount_rad).matrix() * sensor.t_bs.rot_s_to_b;
    out.t_bs_rotation_sigma_deg = Some(c.mount_sigma_rad.map(f64::to_degrees).into());
    out
}

pub fn run(args: &CalibrateArgs) -> Result<()> {
    let log = RunLog::read(&args.log)
        .with_context(|| format!("the run log {} is not usable", args.log.display()))?;
    let camera = log
        .camera
        .as_ref()
        .with_context(|| format!("{}: the log has no cam0/ to calibrate", args.log.display()))?;
    let options = RunOptions::default();
    let output = match &args.world {
        Some(path) => {
            let world = vanspr_world::World::open(path)?;
            fly_vision(&log, &world, &options, None, &NoProgress, None)
        }
        None => fly_landmarks(&log, &options, &NoProgress, None),
    }
    .with_context(|| format!("cannot fly {} to calibrate it", args.log.display()))?;
    let spread = args.between_flights_sigma_s;
    if !(spread.is_finite() && spread >= 0.0) {
        bail!("--between-flights-sigma-s must be a non-negative number of seconds, got {spread}");
    }
    let mut c = calibration_of(&output)?;
    c.timeshift_sigma_s = c.timeshift_sigma_s.hypot(spread);
    let sensor = calibrated_sensor(&camera.sensor, &c);
    sensor
        .write(&args.out)
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    if !args.quiet {
        print_calibration(&log, &c, output.priors.time_offset_s.1);
        println!("written to {}", args.out.display());
    }
    Ok(())
}

/// The estimates with their sigmas (the offset's beside its prior's: a run without rotations
/// leaves it near the prior), and their errors where the log has truth.
fn print_calibration(log: &RunLog, c: &Calibration, prior_sigma_s: f64) {
    let truth = log.truth.as_ref().and_then(|t| t.calibration.as_ref());
    print!(
        "timeshift_cam_imu {:+.4} s ± {:.4} s (prior ± {prior_sigma_s:.3} s)",
        c.timeshift_s, c.timeshift_sigma_s
    );
    match truth.and_then(|t| t.timeshift_cam_imu_s) {
        Some(t) => println!(
            " (truth {t:+.4} s: {:+.1} sigma)",
            (c.timeshift_s - t) / c.timeshift_sigma_s
        ),
        None => println!(),
    }
    let deg = c.mount_rad.map(f64::to_degrees);
    let sigma = c.mount_sigma_rad.map(f64::to_degrees);
    print!(
        "mount rotation [{:+.3}, {:+.3}, {:+.3}] deg ± [{:.3}, {:.3}, {:.3}]",
        deg.x, deg.y, deg.z, sigma.x, sigma.y, sigma.z
    );
    match truth.and_then(|t| t.camera_mount_rotation_deg) {
        Some(t) => println!(" (truth [{:+.3}, {:+.3}, {:+.3}])", t[0], t[1], t[2]),
        None => println!(),
    }
}
