//! `vanspr campaign collect DIR`: the tables of whatever jobs have finished, each entry's
//! runs by mode beside free inertial, with means, p90 and ANEES against its 95 % band, and
//! which jobs are missing or failed. Writes `results.json` (scores only: the same bytes from
//! any engine, any order of completion, any folder), `timings.json` (wall time, real-time
//! factor, memory and stages, which depend on the machine and its load) and a figure per
//! entry, `<entry>.svg` and `.png`, each file whole.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context, Result};
use serde_json::{json, Value};

use crate::job::{CampaignDir, RESULT_FILE};
use crate::spec::Job;

const FEET_M: f64 = 0.3048;
/// The `format` of `results.json`.
pub const RESULTS_FORMAT: &str = "vanspr-campaign-results/1";

/// What `collect` found.
#[derive(Debug)]
pub struct Collected {
    pub done: usize,
    pub failed: Vec<usize>,
    pub missing: Vec<usize>,
}

/// One finished job's score.
struct Scored<'a> {
    job: &'a Job,
    result: Value,
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

/// The mean (0 without values).
pub fn mean(values: &[f64]) -> f64 {
    values.iter().sum::<f64>() / values.len().max(1) as f64
}

/// The 90th percentile by the nearest-rank rule (NaN without values).
pub fn p90(values: &[f64]) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n => v[((0.9 * n as f64).ceil() as usize).clamp(1, n) - 1],
    }
}

/// Collect `campaign`'s finished jobs into its tables and files.
pub fn collect(campaign: &CampaignDir) -> Result<Collected> {
    let mut scored = Vec::new();
    let (mut failed, mut missing) = (Vec::new(), Vec::new());
    for job in &campaign.plan.jobs {
        let path = campaign.job_dir(job.index).join(RESULT_FILE);
        match std::fs::read_to_string(&path) {
            Ok(text) => {
                let result: Value = serde_json::from_str(&text)
                    .with_context(|| format!("{} is not JSON", path.display()))?;
                scored.push(Scored { job, result });
            }
            Err(_) if campaign.failure_file(job.index).is_file() => failed.push(job.index),
            Err(_) => missing.push(job.index),
        }
    }
    println!(
        "Campaign {}: {} of {} jobs done, {} failed, {} not run",
        campaign.plan.name,
        scored.len(),
        campaign.plan.jobs.len(),
        failed.len(),
        missing.len()
    );
    report_unfinished(campaign, &failed, &missing);
    let mut entries = serde_json::Map::new();
    let mut timings = serde_json::Map::new();
    for entry in entry_names(&campaign.plan.jobs) {
        let of_entry: Vec<&Scored> = scored.iter().filter(|s| s.job.entry == entry).collect();
        let (table, timing) = entry_table(&entry, &of_entry);
        write_figure(&campaign.dir, &entry, &of_entry);
        entries.insert(entry.clone(), table);
        timings.insert(entry, timing);
    }
    let results = json!({
        "format": RESULTS_FORMAT,
        "campaign": campaign.plan.name,
        "jobs": campaign.plan.jobs.len(),
        "done": scored.len(),
        "failed": failed.iter().map(|&i| label(&campaign.plan.jobs[i])).collect::<Vec<_>>(),
        "missing": missing.iter().map(|&i| label(&campaign.plan.jobs[i])).collect::<Vec<_>>(),
        "entries": entries,
    });
    let write = |name: &str, value: &Value| -> Result<()> {
        let text = serde_json::to_string_pretty(value)? + "\n";
        vanspr_runlog::write_atomically(&campaign.dir.join(name), text.as_bytes())?;
        Ok(())
    };
    write("results.json", &results)?;
    write("timings.json", &Value::Object(timings))?;
    println!(
        "results: {}, timings: {}",
        campaign.dir.join("results.json").display(),
        campaign.dir.join("timings.json").display()
    );
    Ok(Collected {
        done: scored.len(),
        failed,
        missing,
    })
}

fn label(job: &Job) -> String {
    format!("{} {}/{} {}", job.index, job.entry, job.run, job.mode)
}

fn report_unfinished(campaign: &CampaignDir, failed: &[usize], missing: &[usize]) {
    for &index in failed {
        let why = std::fs::read_to_string(campaign.failure_file(index)).unwrap_or_default();
        let first = why.lines().next().unwrap_or("");
        println!("  failed: {}: {first}", label(&campaign.plan.jobs[index]));
    }
    const SHOWN: usize = 10;
    for &index in missing.iter().take(SHOWN) {
        println!("  not run: {}", label(&campaign.plan.jobs[index]));
    }
    if missing.len() > SHOWN {
        println!("  ... and {} more not run", missing.len() - SHOWN);
    }
}

/// Entry names in plan order.
fn entry_names(jobs: &[Job]) -> Vec<String> {
    let mut names: Vec<String> = Vec::new();
    for job in jobs {
        if !names.contains(&job.entry) {
            names.push(job.entry.clone());
        }
    }
    names
}

/// Mode names in plan order.
fn mode_names(scored: &[&Scored]) -> Vec<String> {
    let mut names: Vec<String> = Vec::new();
    for s in scored {
        if !names.contains(&s.job.mode) {
            names.push(s.job.mode.clone());
        }
    }
    names
}

/// One entry's table, printed: per mode its runs, means and consistency; its JSON, and its
/// timings apart.
fn entry_table(entry: &str, scored: &[&Scored]) -> (Value, Value) {
    println!();
    println!("  {entry}");
    println!(
        "  {:<22} {:<9} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8}",
        "run",
        "mode",
        "horiz m",
        "along m",
        "cross m",
        "vert m",
        "sph m",
        "sph ft",
        "vs INS",
        "frames"
    );
    let ins: BTreeMap<&str, f64> = scored
        .iter()
        .filter(|s| s.job.mode == "ins")
        .map(|s| (s.job.run.as_str(), f(&s.result["endgame"]["spherical_m"])))
        .collect();
    let mut modes = serde_json::Map::new();
    let mut timing = serde_json::Map::new();
    for mode in mode_names(scored) {
        let runs: Vec<&&Scored> = scored.iter().filter(|s| s.job.mode == mode).collect();
        let mut rows = Vec::new();
        for s in &runs {
            rows.push(print_row(s, ins.get(s.job.run.as_str()).copied()));
        }
        let summary = mode_summary(&mode, &runs);
        timing.insert(mode.clone(), mode_timing(&runs));
        modes.insert(mode, json!({ "runs": rows, "summary": summary }));
    }
    (Value::Object(modes), Value::Object(timing))
}

fn print_row(s: &Scored, ins_spherical: Option<f64>) -> Value {
    let e = &s.result["endgame"];
    let (h, along, cross, v, sph) = (
        f(&e["horizontal_m"]),
        f(&e["along_track_m"]),
        f(&e["cross_track_m"]),
        f(&e["vertical_m"]),
        f(&e["spherical_m"]),
    );
    let improvement = ins_spherical
        .filter(|_| s.job.mode != "ins")
        .map(|i| 100.0 * (i - sph) / i);
    let frames = format!(
        "{}/{}",
        s.result["frames_used"].as_u64().unwrap_or(0),
        s.result["frames_offered"].as_u64().unwrap_or(0)
    );
    println!(
        "  {:<22} {:<9} {h:>8.2} {along:>8.2} {cross:>8.2} {v:>8.2} {sph:>8.2} {:>8.1} {:>8} {frames:>8}",
        s.job.run,
        s.job.mode,
        sph / FEET_M,
        improvement.map_or("-".into(), |i| format!("{i:.0} %")),
    );
    json!({
        "run": s.job.run,
        "endgame": s.result["endgame"],
        "endgame_floor": s.result["endgame_floor"],
        "endgame_sigma": s.result["endgame_sigma"],
        "improvement_over_ins_pct": improvement,
        "frames_used": s.result["frames_used"],
        "frames_offered": s.result["frames_offered"],
        "updates_accepted": s.result["updates_accepted"],
        "divergences": s.result["divergences"],
        "time_offset_error_over_sigma": s.result["time_offset_error_over_sigma"],
        "along_track_error_over_sigma": s.result["along_track_error_over_sigma"],
    })
}

/// A mode's means, p90 and ANEES, printed.
fn mode_summary(mode: &str, runs: &[&&Scored]) -> Value {
    let col =
        |key: &str| -> Vec<f64> { runs.iter().map(|s| f(&s.result["endgame"][key])).collect() };
    let (h, v, s) = (col("horizontal_m"), col("vertical_m"), col("spherical_m"));
    let along: Vec<f64> = col("along_track_m").iter().map(|x| x.abs()).collect();
    let cross: Vec<f64> = col("cross_track_m").iter().map(|x| x.abs()).collect();
    let vertical_rms = (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt();
    println!(
        "  {:<22} {mode:<9} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>8.1}   p90 spherical {:.2} m, vertical RMS {:.2} m ({} runs)",
        "mean", mean(&h), mean(&along), mean(&cross), mean(&v), mean(&s), mean(&s) / FEET_M, p90(&s), vertical_rms, runs.len()
    );
    let anees = anees(mode, runs);
    json!({
        "runs": runs.len(),
        "mean_horizontal_m": mean(&h),
        "mean_abs_along_track_m": mean(&along),
        "mean_abs_cross_track_m": mean(&cross),
        "mean_vertical_m": mean(&v),
        "vertical_rms_m": vertical_rms,
        "mean_spherical_m": mean(&s),
        "p90_spherical_m": p90(&s),
        "anees": anees,
    })
}

/// ANEES at each epoch that every run of the mode reaches, against its 95 % band, and each
/// state's mean squared normalized error (1 where consistent), printed; null without epochs.
fn anees(mode: &str, runs: &[&&Scored]) -> Value {
    let series: Vec<Vec<(f64, usize)>> = runs
        .iter()
        .map(|s| {
            s.result["nees"]
                .as_array()
                .map(|epochs| {
                    epochs
                        .iter()
                        .map(|e| (f(&e[0]), e[1].as_u64().unwrap_or(0) as usize))
                        .collect()
                })
                .unwrap_or_default()
        })
        .collect();
    let Some(anees) = vanspr_ukf::anees_over_runs(&series) else {
        return Value::Null;
    };
    let (band, epochs, dim) = (anees.band, anees.values.len(), anees.dim);
    let mut per_state: BTreeMap<String, (f64, u64)> = BTreeMap::new();
    for s in runs {
        if let Some(states) = s.result["per_state"].as_object() {
            for (name, sums) in states {
                let e = per_state.entry(name.clone()).or_default();
                e.0 += f(&sums[0]);
                e.1 += sums[1].as_u64().unwrap_or(0);
            }
        }
    }
    let mut worst: Vec<(String, f64)> = per_state
        .into_iter()
        .map(|(n, (sum, count))| (n, sum / count.max(1) as f64))
        .collect();
    worst.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
    println!(
        "  {:<22} {mode:<9} ANEES {:.2}, {:.0} % of {epochs} epochs inside [{:.2}, {:.2}] ({dim} states); largest (error / sigma)^2: {}",
        "",
        mean(&anees.values),
        100.0 * anees.fraction_in_band,
        band.0,
        band.1,
        worst.iter().take(4).map(|(n, v)| format!("{n} {v:.1}")).collect::<Vec<_>>().join(", ")
    );
    json!({
        "mean": mean(&anees.values),
        "fraction_in_band": anees.fraction_in_band,
        "band": [band.0, band.1],
        "dim": dim,
        "epochs": epochs,
        "series": anees.values,
        "per_state_normalized_squared_error": worst.iter().map(|(n, v)| json!([n, v])).collect::<Vec<_>>(),
    })
}

fn mode_timing(runs: &[&&Scored]) -> Value {
    let col =
        |key: &str| -> Vec<f64> { runs.iter().map(|s| f(&s.result["timing"][key])).collect() };
    let per_run: Vec<Value> = runs
        .iter()
        .map(|s| json!({ "run": s.job.run, "timing": s.result["timing"] }))
        .collect();
    json!({
        "mean_wall_time_s": mean(&col("wall_time_s")),
        "mean_real_time_factor": mean(&col("real_time_factor")),
        "peak_memory_mib": col("peak_memory_mib").into_iter().fold(f64::NAN, f64::max),
        "runs": per_run,
    })
}

/// `<entry>.svg` and `.png`: each run's endgame spherical error by mode.
fn write_figure(dir: &Path, entry: &str, scored: &[&Scored]) {
    use vanspr_report::plot::{svg, write_png, Plot, Series};
    const COLOURS: [&str; 6] = [
        "#7f8c8d", "#c0392b", "#2980b9", "#27ae60", "#8e44ad", "#d35400",
    ];
    let series: Vec<Series> = mode_names(scored)
        .iter()
        .enumerate()
        .map(|(k, mode)| Series {
            label: mode.clone(),
            colour: COLOURS[k % COLOURS.len()],
            points: scored
                .iter()
                .filter(|s| &s.job.mode == mode)
                .enumerate()
                .map(|(n, s)| (n as f64 + 1.0, f(&s.result["endgame"]["spherical_m"])))
                .collect(),
            dashed: mode == "ins",
        })
        .collect();
    let title = format!("{entry}: endgame spherical error per run");
    let plots = [Plot {
        title: &title,
        x_label: "run (plan order)",
        y_label: "m",
        series: &series,
        equal_axes: false,
    }];
    let file_name: String = entry
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect();
    let (svg_path, png_path) = (
        dir.join(format!("{file_name}.svg")),
        dir.join(format!("{file_name}.png")),
    );
    let written = svg(&plots)
        .map_err(anyhow::Error::from)
        .and_then(|text| Ok(vanspr_runlog::write_atomically(&svg_path, text.as_bytes())?))
        .and_then(|_| Ok(write_png(&plots, &png_path)?));
    if let Err(e) = written {
        eprintln!("vanspr: cannot write {}: {e:#}", svg_path.display());
    }
}
