//! The fault suite: the seed-replica suite's first runs flown tight with their logs damaged
//! as real recordings are (frames dropped, frozen, blank, over-exposed or corrupt; an IMU gap;
//! a clock jump), each beside the clean run's error at the same time. The damage is applied
//! to a copy of each log (frames hard-linked, changed ones written anew) under `build/faults`.

use std::path::{Path, PathBuf};

use anyhow::Context;
use serde_json::{json, Value};
use vanspr_flight::solution::endgame_error;
use vanspr_runlog::solution::read_nav;
use vanspr_runlog::RunLog;
use vanspr_vision::image_io::{read_gray, write_gray_png, GrayImage};

use crate::suite::{fly_mode, simulate_suite, SuiteOptions};

/// A faulted run may end at most this many times the clean run's error.
const ALLOWED_RATIO: f64 = 1.5;

/// The damages, in table order.
const FAULTS: [&str; 7] = [
    "dropped",
    "frozen",
    "blank",
    "overexposed",
    "corrupt",
    "imu-gap",
    "clock-jump",
];

/// The frames of a log, in order: their files.
fn frame_files(log: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let run = RunLog::read(log)?;
    let camera = run.camera.context("the suite's runs have frames")?;
    Ok(camera
        .frames
        .iter()
        .map(|f| log.join("cam0/data").join(&f.filename))
        .collect())
}

/// A copy of a run log (frames hard-linked), replacing whatever `to` held.
pub(crate) fn copy_log(from: &Path, to: &Path) -> anyhow::Result<()> {
    if to.exists() {
        std::fs::remove_dir_all(to)?;
    }
    std::fs::create_dir_all(to)?;
    for entry in std::fs::read_dir(from)? {
        let entry = entry?;
        let target = to.join(entry.file_name());
        if entry.file_type()?.is_dir() {
            copy_log(&entry.path(), &target)?;
        } else if entry.path().extension().is_some_and(|e| e == "png") {
            std::fs::hard_link(entry.path(), &target)?;
        } else {
            std::fs::copy(entry.path(), &target)?;
        }
    }
    Ok(())
}

/// Replace a (hard-linked) frame by new pixels.
fn rewrite(path: &Path, image: &GrayImage) -> anyhow::Result<()> {
    std::fs::remove_file(path)?;
    Ok(write_gray_png(path, image)?)
}

/// The IMU rows of `log` (header first) changed by `edit`.
fn edit_imu(log: &Path, edit: impl FnOnce(Vec<String>) -> Vec<String>) -> anyhow::Result<()> {
    let path = log.join("imu0/data.csv");
    let lines: Vec<String> = std::fs::read_to_string(&path)?
        .lines()
        .map(String::from)
        .collect();
    std::fs::write(&path, edit(lines).join("\n") + "\n")?;
    Ok(())
}

/// Damage the copied log in `log` with `fault`; what was done, for the table's notes.
fn damage(log: &Path, fault: &str) -> anyhow::Result<String> {
    let frames = frame_files(log)?;
    let n = frames.len();
    let middle = n / 2;
    Ok(match fault {
        "dropped" => {
            for f in frames.iter().step_by(5) {
                std::fs::remove_file(f)?;
            }
            format!("every 5th frame deleted ({} of {n})", n.div_ceil(5))
        }
        "frozen" => {
            for f in &frames[middle + 1..(middle + 21).min(n)] {
                std::fs::remove_file(f)?;
                std::fs::copy(&frames[middle], f)?;
            }
            format!(
                "frames {} to {} repeat frame {middle}",
                middle + 1,
                (middle + 20).min(n - 1)
            )
        }
        "blank" => {
            for f in &frames[middle..(middle + 10).min(n)] {
                let image = read_gray(f, 1)?;
                rewrite(
                    f,
                    &GrayImage {
                        pixels: vec![0; image.pixels.len()],
                        ..image
                    },
                )?;
            }
            "10 frames black from the middle".into()
        }
        "overexposed" => {
            for f in &frames[middle..(middle + 10).min(n)] {
                let mut image = read_gray(f, 1)?;
                image
                    .pixels
                    .iter_mut()
                    .for_each(|p| *p = p.saturating_mul(3));
                rewrite(f, &image)?;
            }
            "10 frames from the middle at three times the exposure, clipped".into()
        }
        "corrupt" => {
            for f in frames[middle..(middle + 10).min(n)].iter() {
                let bytes = std::fs::read(f)?;
                std::fs::remove_file(f)?;
                std::fs::write(f, &bytes[..bytes.len() / 2])?;
            }
            "10 frames from the middle cut to half their bytes".into()
        }
        "imu-gap" => {
            edit_imu(log, |mut lines| {
                let at = lines.len() / 2;
                lines.drain(at..at + 50);
                lines
            })?;
            "0.5 s of IMU rows removed mid-run (bridged as a gap)".into()
        }
        _ => {
            edit_imu(log, |mut lines| {
                let at = lines.len() * 4 / 5;
                for line in &mut lines[at..] {
                    if let Some((t, rest)) = line.split_once(',') {
                        let t: i64 = t.parse().unwrap_or(0);
                        *line = format!("{},{rest}", t + 2_000_000_000);
                    }
                }
                lines
            })?;
            "IMU clock jumps 2 s forward at 80 % of the run: the stream ends there".into()
        }
    })
}

/// The clean run's error at the faulted run's last row (for a run the clock jump cut short,
/// earlier than the clean run's own end), spherical metres.
fn clean_error_at(log: &RunLog, clean_out: &Path, t_ns: i64) -> anyhow::Result<f64> {
    let truth = log.truth.as_ref().context("the suite's runs have truth")?;
    let rows = read_nav(&clean_out.join("nav.csv"))?;
    let row = rows
        .iter()
        .rev()
        .find(|r| r.pose.t_ns <= t_ns)
        .context("the clean run has rows before the faulted one's end")?;
    Ok(endgame_error(row, truth)
        .context("truth covers the run")?
        .spherical_m)
}

/// One faulted run flown: its error against the clean one's at the same time, or why none.
fn fly_faulted(
    options: &SuiteOptions,
    world: &Path,
    clean_log: &Path,
    clean_out: &Path,
    root: &Path,
    fault: &str,
) -> anyhow::Result<Value> {
    let log = root.join(fault).join("log");
    copy_log(clean_log, &log)?;
    let what = damage(&log, fault)?;
    let out = root.join(fault).join("tight");
    let summary = match fly_mode(options, world, &log, &out, "tight") {
        Ok(summary) => summary,
        Err(e) => return Ok(json!({ "fault": fault, "damage": what, "failed": format!("{e:#}") })),
    };
    let faulted_log = RunLog::read(&log)?;
    let truth = faulted_log.truth.as_ref().context("truth")?;
    let last = read_nav(&out.join("nav.csv"))?.pop().context("rows")?;
    let error = endgame_error(&last, truth).context("truth")?.spherical_m;
    let clean = clean_error_at(&faulted_log, clean_out, last.pose.t_ns)?;
    Ok(json!({
        "fault": fault,
        "damage": what,
        "spherical_m": error,
        "clean_spherical_m": clean,
        "ratio": error / clean,
        "within": error <= ALLOWED_RATIO * clean,
        "frames_used": summary["frames_used"],
        "frames_offered": summary["frames_offered"],
        "ends_s": (last.pose.t_ns - faulted_log.run.init.timestamp_ns) as f64 * 1e-9,
    }))
}

/// Fly the first `first` runs of the suite clean and with every fault; print the table.
pub fn run(options: &SuiteOptions) -> anyhow::Result<Value> {
    let logs = simulate_suite(options)?;
    let world = logs.world_path.clone();
    println!(
        "\nfault suite: {} runs of {} flown tight, clean and damaged; each cell the endgame spherical error (m) and its ratio to the clean run's at the same time (allowed {ALLOWED_RATIO}x)",
        logs.runs.len(),
        logs.suite.name
    );
    print!("  {:<13} {:>7}", "run", "clean");
    FAULTS.iter().for_each(|f| print!(" {f:>14}"));
    println!();
    let mut runs = Vec::new();
    let mut all_within = true;
    for run in &logs.runs {
        let clean_log = logs.root.join(&run.name);
        let root = Path::new("build/faults").join(&logs.key).join(&run.name);
        let clean_out = root.join("clean");
        let clean = fly_mode(options, &world, &clean_log, &clean_out, "tight")?;
        let clean_s = clean["endgame"]["spherical_m"].as_f64().unwrap_or(f64::NAN);
        print!("  {:<13} {clean_s:>7.2}", run.name);
        let mut cells = Vec::new();
        for fault in FAULTS {
            let cell = fly_faulted(options, &world, &clean_log, &clean_out, &root, fault)?;
            match (cell["spherical_m"].as_f64(), cell["ratio"].as_f64()) {
                (Some(s), Some(r)) => {
                    let mark = if cell["within"] == json!(true) {
                        " "
                    } else {
                        "!"
                    };
                    print!(" {:>14}", format!("{s:.2} {r:.2}x{mark}"));
                }
                _ => print!(" {:>14}", "FAILED"),
            }
            all_within &= cell["within"] == json!(true);
            cells.push(cell);
        }
        println!();
        runs.push(json!({ "run": run.name, "clean_spherical_m": clean_s, "faults": cells }));
    }
    for fault in FAULTS {
        let what = runs
            .iter()
            .flat_map(|r| r["faults"].as_array().cloned().unwrap_or_default())
            .find(|c| c["fault"] == json!(fault))
            .and_then(|c| c["damage"].as_str().map(String::from))
            .unwrap_or_default();
        println!("  {fault:<12} {what}");
    }
    println!(
        "  {} (! marks a run beyond {ALLOWED_RATIO}x its clean error)",
        if all_within {
            "every faulted run within"
        } else {
            "NOT every faulted run within"
        }
    );
    Ok(json!({ "allowed_ratio": ALLOWED_RATIO, "all_within": all_within, "runs": runs }))
}
