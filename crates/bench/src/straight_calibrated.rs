//! The calibrated pass over the vision straight-approach suite (`vanspr-bench
//! straight`, after the suite's own table): `vanspr calibrate` on one manoeuvring run of the
//! seed-replica suite (tower-00, which opens with a wing rock), with the camera's flight-to-
//! flight spread of its mean latency (0.015 s, the simulator's) stated, then every straight run
//! flown tight with that file as its `cam0/sensor.yaml`.

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::{json, Value};

use crate::suite::{fly_mode, simulate_suite, SuiteOptions};
use vanspr_campaign::job::run_command;
use vanspr_campaign::score::offset_over_sigma;

/// The calibration file from seed-replica's tower-00, simulated under `root/calibration`: the
/// straight suite has a tower-00 of its own, whose copy must not replace it.
fn calibration(options: &SuiteOptions, root: &Path, world: &Path) -> anyhow::Result<PathBuf> {
    let root = root.join("calibration");
    let log = root.join("tower-00");
    if !log.join("run.toml").is_file() {
        run_command(
            Command::new(&options.vanspr)
                .args(["sim", crate::SEED_REPLICA, "--run", "tower-00", "--quiet"])
                .arg("--out")
                .arg(&root),
        )?;
    }
    let file = root.join("cam0-calibrated.yaml");
    run_command(
        Command::new(&options.vanspr)
            .args([
                "calibrate",
                "--quiet",
                "--between-flights-sigma-s",
                "0.015",
                "--log",
            ])
            .arg(&log)
            .arg("--world")
            .arg(world)
            .arg("--out")
            .arg(&file),
    )?;
    Ok(file)
}

/// Fly the straight suite's runs with the calibration; print and return the table.
pub fn run_calibrated(options: &SuiteOptions, uncalibrated: &Value) -> anyhow::Result<Value> {
    let logs = simulate_suite(options)?;
    let root = PathBuf::from("build/bench/straight-calibrated");
    std::fs::create_dir_all(&root)?;
    let file = calibration(options, &root, &logs.world_path)?;
    let text = std::fs::read_to_string(&file)?;
    println!();
    println!(
        "Calibrated once on seed-replica tower-00 (wing rock), the file installed in every straight run, tight:"
    );
    for line in text
        .lines()
        .filter(|l| l.starts_with("timeshift_cam_imu") || l.starts_with("T_BS_rotation_sigma"))
    {
        println!("  {line}");
    }
    println!(
        "  {:<13} {:>9} {:>9} {:>9} {:>9} {:>8} {:>9}",
        "run", "uncal a", "cal a", "floor a", "limit", "within", "τ/σ"
    );
    let mut rows = Vec::new();
    let mut within = 0;
    for r in &logs.runs {
        let log = root.join(&r.name);
        crate::faults::copy_log(&logs.root.join(&r.name), &log)?;
        std::fs::copy(&file, log.join("cam0/sensor.yaml"))?;
        let s = fly_mode(
            options,
            &logs.world_path,
            &log,
            &root.join(format!("{}.out", r.name)),
            "tight",
        )?;
        let num = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
        let along = num(&s["endgame"]["along_track_m"]);
        let floor = num(&s["endgame_floor"]["along_track_m"]);
        let limit = (1.2 * floor).max(1.0);
        let z = offset_over_sigma(&s).unwrap_or(f64::NAN);
        let plain = uncalibrated["rows"]
            .as_array()
            .and_then(|rows| {
                rows.iter()
                    .find(|x| x["run"] == r.name.as_str() && x["mode"] == "tight")
            })
            .map_or(f64::NAN, |x| num(&x["along_track_m"]));
        let ok = along.abs() <= limit;
        within += usize::from(ok);
        println!(
            "  {:<13} {plain:>9.2} {along:>9.2} {floor:>9.2} {limit:>9.2} {:>8} {z:>+9.2}",
            r.name,
            if ok { "yes" } else { "no" }
        );
        rows.push(json!({ "run": r.name, "uncalibrated_along_track_m": plain, "along_track_m": along, "floor_along_track_m": floor, "within": ok, "time_offset_error_over_sigma": z, "spherical_m": s["endgame"]["spherical_m"] }));
    }
    println!(
        "  calibrated: |along| within max(1.2 floor, 1 m) on {within}/{}",
        logs.runs.len()
    );
    Ok(json!({ "calibration_file": text, "rows": rows, "within": within }))
}
