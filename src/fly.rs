//! `vanspr fly`: the handoff, the IMU stream and the UKF, to a written solution.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use serde_json::json;
use vanspr_inertial::ImuErrorModel;
use vanspr_runlog::{ImuSample, RunLog};
use vanspr_ukf::{initial_estimate, AugmentedPriors, StateLayout, Ukf, UkfOptions};

use crate::flags::{FlyArgs, Mode};
use crate::solution::SolutionRecorder;

/// Consecutive rows grouped into filter steps of at least `period_ns` each.
fn filter_steps(rows: &[ImuSample], period_ns: i64) -> Vec<&[ImuSample]> {
    let mut steps = Vec::new();
    let mut start = 0;
    for (i, row) in rows.iter().enumerate() {
        if row.t_ns - rows[start].interval_start_ns >= period_ns {
            steps.push(&rows[start..=i]);
            start = i + 1;
        }
    }
    if start < rows.len() {
        steps.push(&rows[start..]);
    }
    steps
}

pub fn run(args: &FlyArgs) -> Result<()> {
    let started = Instant::now();
    if !(args.filter_hz.is_finite() && args.filter_hz > 0.0) {
        bail!("--filter-hz must be a positive number, got {}", args.filter_hz);
    }
    let log = RunLog::read(&args.log).with_context(|| format!("the run log {} is not usable", args.log.display()))?;
    if !args.quiet {
        for problem in &log.problems {
            eprintln!("vanspr: warning: {problem}");
        }
    }
    let model = ImuErrorModel::from_sensor(&log.imu.sensor);
    // Scale factors are carried when the sensor file states them: at HG1700 grade, 300 ppm
    // of 1 g is a third of the accelerometer bias.
    let layout = StateLayout { scale_factors: model.gyro_scale_factor_sigma > 0.0 || model.accel_scale_factor_sigma > 0.0, ..StateLayout::core() };
    let (mean, cov) = initial_estimate(&log.run.init, &model, &layout, &AugmentedPriors::default())
        .map_err(anyhow::Error::msg)
        .with_context(|| format!("cannot start the filter from {}", args.log.join("run.toml").display()))?;
    let options = UkfOptions { weights: Default::default(), layout: layout.clone() };
    let start = mean.nav.pos;
    let mut ukf = Ukf::new(mean, cov, options.clone(), model, log.imu.sensor.t_bs).map_err(anyhow::Error::msg)?;

    let mut recorder = SolutionRecorder::new(&layout, start);
    recorder.record(&ukf);
    let period_ns = (1e9 / args.filter_hz).round() as i64;
    for step in filter_steps(&log.imu.samples, period_ns) {
        ukf.propagate(step);
        recorder.record(&ukf);
    }

    let duration_s = (log.imu.samples.last().map_or(log.run.init.timestamp_ns, |s| s.t_ns) - log.run.init.timestamp_ns) as f64 * 1e-9;
    let wall_s = started.elapsed().as_secs_f64();
    let mode = match args.mode {
        Mode::Ins => "ins",
    };
    let summary = json!({
        "program": "vanspr",
        "version": env!("CARGO_PKG_VERSION"),
        "git_hash": env!("VANSPR_GIT_HASH"),
        "run": log.run.name,
        "log": args.log.display().to_string(),
        "options": {
            "mode": mode,
            "filter_hz": args.filter_hz,
            "sigma_alpha": options.weights.alpha,
            "sigma_beta": options.weights.beta,
            "sigma_kappa": options.weights.kappa,
            "states": layout.describe().iter().map(|d| d.name.clone()).collect::<Vec<_>>(),
        },
        "duration_s": duration_s,
        "frames_used": 0,
        "updates_accepted": 0,
        "cholesky_fallbacks": ukf.cholesky_fallbacks(),
        "wall_time_s": wall_s,
        "real_time_factor": duration_s / wall_s,
    });
    let out = args.out.clone().unwrap_or_else(|| PathBuf::from("out").join(&log.run.name));
    let endgame = recorder.write(&out, log.truth.as_ref(), summary)?;
    if !args.quiet {
        println!("flew {:?} ({mode}): {duration_s:.1} s of log in {wall_s:.2} s ({:.0}x real time)", log.run.name, duration_s / wall_s);
        if let Some(e) = endgame {
            println!("endgame error against truth: horizontal {:.1} m, vertical {:.1} m, spherical {:.1} m ({:.0} ft)", e.horizontal_m, e.vertical_m, e.spherical_m, e.spherical_m / 0.3048);
        }
        println!("solution written to {}", out.display());
    }
    Ok(())
}
