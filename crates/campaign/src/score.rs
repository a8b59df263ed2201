//! A flown job's score (`jobs/<index>/result.json`): its endgame errors, floors and sigmas
//! from `summary.json`, its consistency against the log's truth (NEES at each 1 Hz epoch and
//! each state's summed squared normalized error) and, apart from them, its timing. Everything
//! but `timing` depends only on the run and the mode, so two engines give the same scores.

use std::path::Path;

use anyhow::{Context, Result};
use serde_json::{json, Value};

use crate::spec::Job;

/// The score of `job`, flown from `log` into `flown`.
pub fn score(job: &Job, log: &Path, flown: &Path) -> Result<Value> {
    let path = flown.join("summary.json");
    let summary: Value = serde_json::from_str(
        &std::fs::read_to_string(&path).with_context(|| path.display().to_string())?,
    )
    .with_context(|| format!("{} is not JSON", path.display()))?;
    let run_log = vanspr_runlog::RunLog::read(log)?;
    let evaluation = vanspr_report::evaluate(&run_log, flown)?;
    let nees: Vec<Value> = evaluation
        .nees_series()
        .into_iter()
        .map(|(nees, dim)| json!([nees, dim]))
        .collect();
    let per_state = evaluation.normalized_error_sums();
    let offset_z = offset_over_sigma(&summary);
    let along_z = along_track_over_sigma(&summary);
    Ok(json!({
        "index": job.index,
        "entry": job.entry,
        "run": job.run,
        "mode": job.mode,
        "endgame": summary["endgame"],
        "endgame_floor": summary["endgame_floor"],
        "endgame_sigma": summary["endgame_sigma"],
        "free_inertial_endgame": summary["free_inertial_endgame"],
        "frames_used": summary["frames_used"],
        "frames_offered": summary["frames_offered"],
        "updates_accepted": summary["updates_accepted"],
        "divergences": summary["divergences"],
        "time_offset_error_over_sigma": offset_z,
        "along_track_error_over_sigma": along_z,
        "nees": nees,
        "per_state": per_state,
        "timing": {
            "wall_time_s": summary["wall_time_s"],
            "real_time_factor": summary["real_time_factor"],
            "peak_memory_mib": summary["peak_memory_mib"],
            "stages": summary["stages"],
        },
    }))
}

/// The time offset's final error over its sigma in a `summary.json`, where the log has the truth.
pub fn offset_over_sigma(summary: &Value) -> Option<f64> {
    let offset = &summary["calibration"]["time_offset"];
    offset["error_ms"]
        .as_f64()
        .zip(offset["sigma_s"].as_f64())
        .map(|(e, s)| e * 1e-3 / s)
}

/// The endgame's along-track error over its sigma in a `summary.json`.
pub fn along_track_over_sigma(summary: &Value) -> Option<f64> {
    summary["endgame"]["along_track_m"]
        .as_f64()
        .zip(summary["endgame_sigma"]["along_track_m"].as_f64())
        .map(|(a, s)| a / s)
}
