//! `vanspr calibrate --log RUN [--world W] --out cam0.yaml`: the camera's time offset and mount
//! rotation estimated from a run, written as a Kalibr-style `sensor.yaml` that `vanspr fly`
//! takes with its stated sigmas.
//!
//! The run is flown with the tight update (landmarks, or vision with `--world`), which carries
//! the offset and mount as states (`vanspr_flight::calibration`).

use anyhow::{bail, Context, Result};
use vanspr_flight::calibration::{calibrated_sensor, calibration_of};
use vanspr_flight::{fly_landmarks, fly_vision, NoProgress, RunOptions};
use vanspr_runlog::RunLog;

use crate::flags::CalibrateArgs;

pub fn run(args: &CalibrateArgs) -> Result<()> {
    // Refused before the flight: the calibrated file never replaces what the flight reads.
    vanspr_files::refuse_writing_inside(&args.out, &args.log)?;
    let mut inputs = vec![args.log.as_path()];
    inputs.extend(args.world.as_deref());
    vanspr_files::refuse_replacing_inputs(&args.out, &inputs)?;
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
    let mut c =
        calibration_of(&output).context("the flight carried no time-offset or mount state")?;
    c.timeshift_sigma_s = c.timeshift_sigma_s.hypot(spread);
    let sensor = calibrated_sensor(&camera.sensor, &c);
    sensor
        .write(&args.out)
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    if !args.quiet {
        print!("{}", c.describe(&log, output.priors.time_offset_s.1));
        println!("written to {}", args.out.display());
    }
    Ok(())
}
