//! The seed-replica suite: generate it (cached by the hash of the suite file, the world and
//! the frozen difficulty defaults), fly every run free-inertial, with the thesis's `grid`
//! (on its schedule, `--schedule thesis`) and with `tight`, and print
//! the table of the thesis's 5.2/5.3 (metres and feet) with means, p90, wall time, real-time
//! factor and peak memory.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::Context;
use serde_json::{json, Value};

use crate::front_ends::{compare_front_ends, print_stages, Stages};
use vanspr_campaign::collect::{mean, p90};
use vanspr_campaign::job::run_command;
use vanspr_campaign::score::{along_track_over_sigma, offset_over_sigma};

const FEET_M: f64 = 0.3048;
/// The modes that fly the tight update: on the tracking front end, and on the classic one
/// (SIFT on every frame) that it is compared with.
const TIGHT_MODES: [&str; 2] = ["tight", "classic"];

/// Which runs to fly: all of them, or the first `n` (`make bench-quick`).
pub struct SuiteOptions {
    /// The suite file.
    pub suite: PathBuf,
    /// Runs to keep from the start of the suite (None: all).
    pub first: Option<usize>,
    /// The vanspr binary.
    pub vanspr: PathBuf,
    /// The modes to fly (`ins`, `grid`, `tight`, `classic`); ins first, as the others are
    /// compared with it.
    pub modes: Vec<String>,
    /// Extra `vanspr fly` arguments for `tight` (experiments: `--render-every 1`, ...).
    pub tight_args: Vec<String>,
}

impl SuiteOptions {
    /// The extra `vanspr fly` arguments of `mode`: `tight_args` for the tight modes only.
    fn tight_args_of(&self, mode: &str) -> &[String] {
        match TIGHT_MODES.contains(&mode) {
            true => &self.tight_args,
            false => &[],
        }
    }
}

fn endgame(summary: &Value) -> Option<[f64; 3]> {
    let e = &summary["endgame"];
    Some([
        e["horizontal_m"].as_f64()?,
        e["vertical_m"].as_f64()?,
        e["spherical_m"].as_f64()?,
    ])
}

/// Per state: the sum of (error / sigma)² and how many epochs it has.
type StateSums = std::collections::BTreeMap<String, (f64, usize)>;

/// Each state's mean (error / sigma)², largest first.
fn largest_first(sums: &StateSums) -> Vec<(String, f64)> {
    let mut v: Vec<(String, f64)> = sums
        .iter()
        .map(|(n, (sum, count))| (n.clone(), sum / (*count).max(1) as f64))
        .collect();
    v.sort_by(|a, b| b.1.total_cmp(&a.1));
    v
}

/// One flown run in one mode.
struct Row {
    h: f64,
    along: f64,
    cross: f64,
    v: f64,
    s: f64,
    improvement: f64,
    improvement_h: f64,
    wall: f64,
    rtf: f64,
}

/// The suite's figure, `bench/<suite>.svg` and `.png`: each run's endgame spherical error by
/// mode, and tight's ANEES over the runs against its 95 % band.
fn write_plot(name: &str, per_mode: &BTreeMap<&str, Vec<Row>>, anees: &[f64], band: (f64, f64)) {
    use vanspr_report::plot::{svg, write_png, Plot, Series};
    let colour = |mode: &str| match mode {
        "ins" => "#7f8c8d",
        "grid" => "#2980b9",
        "grid-flat" => "#8e44ad",
        _ => "#c0392b",
    };
    let errors: Vec<Series> = per_mode
        .iter()
        .map(|(mode, rows)| Series {
            label: mode.to_string(),
            colour: colour(mode),
            points: rows
                .iter()
                .enumerate()
                .map(|(k, r)| (k as f64 + 1.0, r.s))
                .collect(),
            dashed: *mode == "ins",
        })
        .collect();
    let epochs = |v: f64| (0..anees.len()).map(|k| (k as f64, v)).collect::<Vec<_>>();
    let consistency = [
        Series {
            label: "tight ANEES".into(),
            colour: "#c0392b",
            points: anees
                .iter()
                .enumerate()
                .map(|(k, a)| (k as f64, *a))
                .collect(),
            dashed: false,
        },
        Series {
            label: "95 % band".into(),
            colour: "#7f8c8d",
            points: epochs(band.0),
            dashed: true,
        },
        Series {
            label: String::new(),
            colour: "#7f8c8d",
            points: epochs(band.1),
            dashed: true,
        },
    ];
    let plots = [
        Plot {
            title: "endgame spherical error per run",
            x_label: "run (suite order)",
            y_label: "m",
            series: &errors,
            equal_axes: false,
        },
        Plot {
            title: "tight: ANEES over the runs",
            x_label: "time from handoff [s]",
            y_label: "ANEES",
            series: &consistency,
            equal_axes: false,
        },
    ];
    let (svg_path, png_path) = (
        PathBuf::from(format!("bench/{name}.svg")),
        PathBuf::from(format!("bench/{name}.png")),
    );
    let written = std::fs::create_dir_all("bench")
        .map_err(anyhow::Error::from)
        .and_then(|_| Ok(svg(&plots)?))
        .and_then(|text| Ok(vanspr_runlog::write_atomically(&svg_path, text.as_bytes())?))
        .and_then(|_| Ok(write_png(&plots, &png_path)?));
    match written {
        Ok(()) => println!("  plot: {} and {}", svg_path.display(), png_path.display()),
        Err(e) => eprintln!("vanspr-bench: cannot write {}: {e:#}", svg_path.display()),
    }
}

/// A suite's logs on disk, simulated now or found cached.
pub(crate) struct SuiteLogs {
    pub(crate) suite: vanspr_sim::Suite,
    pub(crate) world_path: PathBuf,
    pub(crate) runs: Vec<vanspr_sim::SuiteRun>,
    pub(crate) root: PathBuf,
    pub(crate) key: String,
    difficulty_hash: String,
    simulated_s: f64,
    cached: bool,
}

/// The suite's logs, cached under `build/suite/<key>` by the hash of the suite file, the
/// world and the frozen difficulty: only the runs missing there are simulated.
pub(crate) fn simulate_suite(options: &SuiteOptions) -> anyhow::Result<SuiteLogs> {
    let suite_text = std::fs::read_to_string(&options.suite)
        .with_context(|| options.suite.display().to_string())?;
    let suite = vanspr_sim::Suite::from_toml(&suite_text)?;
    let world_path = suite.world_path(&options.suite);
    let world_bytes = std::fs::read(&world_path)
        .with_context(|| format!("{} (make bench builds it)", world_path.display()))?;
    let world = vanspr_world::World::open(&world_path)?;
    let difficulty = suite.frame_spec().describe();
    let difficulty_hash = format!("{:08x}", crc32fast::hash(difficulty.as_bytes()));
    let key = format!(
        "{:08x}",
        crc32fast::hash(
            format!(
                "{suite_text}|{:08x}|{difficulty}",
                crc32fast::hash(&world_bytes)
            )
            .as_bytes()
        )
    );
    let root = Path::new("build/suite").join(&key);
    let runs: Vec<_> = suite
        .runs(&world)?
        .into_iter()
        .take(options.first.unwrap_or(usize::MAX))
        .collect();
    let missing: Vec<&str> = runs
        .iter()
        .filter(|r| !root.join(&r.name).join("run.toml").is_file())
        .map(|r| r.name.as_str())
        .collect();
    let started = std::time::Instant::now();
    if !missing.is_empty() {
        let mut cmd = Command::new(&options.vanspr);
        cmd.arg("sim")
            .arg(&options.suite)
            .arg("--out")
            .arg(&root)
            .arg("--quiet");
        for name in &missing {
            cmd.arg("--run").arg(name);
        }
        run_command(&mut cmd)?;
    }
    Ok(SuiteLogs {
        suite,
        world_path,
        cached: missing.is_empty(),
        runs,
        root,
        key,
        difficulty_hash,
        simulated_s: started.elapsed().as_secs_f64(),
    })
}

/// Fly `log` in `mode` (`ins`, `grid` on the thesis's schedule and window, `tight`, or
/// `classic`: tight on the front end before tracking) into `out`; its `summary.json`.
pub(crate) fn fly_mode(
    options: &SuiteOptions,
    world_path: &Path,
    log: &Path,
    out: &Path,
    mode: &str,
) -> anyhow::Result<Value> {
    let mut cmd = Command::new(&options.vanspr);
    cmd.arg("fly")
        .arg("--log")
        .arg(log)
        .arg("--out")
        .arg(out)
        .arg("--quiet")
        .args(vanspr_campaign::job::fly_arguments(
            mode,
            Some(world_path),
            options.tight_args_of(mode),
        )?);
    run_command(&mut cmd)?;
    Ok(serde_json::from_str(&std::fs::read_to_string(
        out.join("summary.json"),
    )?)?)
}

/// A tight run's NEES at each 1 Hz epoch (with the states' count) and each state's sum of
/// squared normalized errors, against the log's truth.
fn tight_consistency(log: &Path, out: &Path) -> anyhow::Result<(Vec<(f64, usize)>, StateSums)> {
    let run_log = vanspr_runlog::RunLog::read(log)?;
    let evaluation = vanspr_report::evaluate(&run_log, out)?;
    Ok((evaluation.nees_series(), evaluation.normalized_error_sums()))
}

/// One run's row of the table in `mode`, printed: its endgame `[h, v, s]` against free
/// inertial's `[h, s]`, frames, wall time, real-time factor and memory; the row for the means
/// and for results.json.
fn table_row(
    run: &str,
    mode: &str,
    summary: &Value,
    [h, v, s]: [f64; 3],
    [ins_horizontal, ins_spherical]: [f64; 2],
) -> (Row, Value) {
    let improvement = 100.0 * (ins_spherical - s) / ins_spherical;
    let improvement_h = 100.0 * (ins_horizontal - h) / ins_horizontal;
    let wall = summary["wall_time_s"].as_f64().unwrap_or(f64::NAN);
    let rtf = summary["real_time_factor"].as_f64().unwrap_or(f64::NAN);
    let mib = summary["peak_memory_mib"].as_f64().unwrap_or(f64::NAN);
    let (along, cross) = (
        summary["endgame"]["along_track_m"]
            .as_f64()
            .unwrap_or(f64::NAN),
        summary["endgame"]["cross_track_m"]
            .as_f64()
            .unwrap_or(f64::NAN),
    );
    let floor_along = summary["endgame_floor"]["along_track_m"]
        .as_f64()
        .unwrap_or(f64::NAN);
    let frames = format!(
        "{}/{}",
        summary["frames_used"].as_u64().unwrap_or(0),
        summary["frames_offered"].as_u64().unwrap_or(0)
    );
    let (vs, vs_h) = if mode == "ins" {
        ("-".to_string(), "-".to_string())
    } else {
        (
            format!("{improvement:.0} %"),
            format!("{improvement_h:.0} %"),
        )
    };
    println!("  {:<13} {:<6} {h:>8.2} {along:>8.2} {cross:>8.2} {floor_along:>8.2} {v:>8.2} {s:>8.2} {:>8.1} {vs:>10} {vs_h:>10} {frames:>7} {wall:>7.1} {rtf:>8.1} {mib:>7.0}", run, mode, s / FEET_M);
    let row = Row {
        h,
        along,
        cross,
        v,
        s,
        improvement,
        improvement_h,
        wall,
        rtf,
    };
    let json_row = json!({ "run": run, "mode": mode, "horizontal_m": h, "along_track_m": along, "cross_track_m": cross, "endgame_floor": summary["endgame_floor"], "vertical_m": v, "spherical_m": s, "improvement_over_ins_pct": improvement, "horizontal_improvement_over_ins_pct": improvement_h, "wall_s": wall, "real_time_factor": rtf, "peak_memory_mib": mib, "frames_used": summary["frames_used"], "frames_offered": summary["frames_offered"] });
    (row, json_row)
}

/// The first `n` states with their values, `name value, ...`.
fn listed(states: &[(String, f64)], n: usize) -> String {
    states
        .iter()
        .take(n)
        .map(|(name, v)| format!("{name} {v:.1}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Print a tight run's mean NEES per state and its worst states; the mean.
fn print_consistency(
    run: &str,
    mode: &str,
    run_nees: &[(f64, usize)],
    run_states: &StateSums,
) -> f64 {
    let per_dim =
        run_nees.iter().map(|(n, d)| n / *d as f64).sum::<f64>() / run_nees.len().max(1) as f64;
    println!(
        "  {:<13} {:<6} mean NEES / states {per_dim:.2}; largest (error / sigma)^2: {}",
        run,
        mode,
        listed(&largest_first(run_states), 4)
    );
    per_dim
}

/// Print each mode's mean row; their figures for results.json.
fn mode_means(per_mode: &BTreeMap<&str, Vec<Row>>) -> serde_json::Map<String, Value> {
    let mut means = serde_json::Map::new();
    let per_mode_mean_ins_h = mean(
        &per_mode
            .get("ins")
            .map(|v| v.iter().map(|r| r.h).collect::<Vec<_>>())
            .unwrap_or_default(),
    );
    for (mode, v) in per_mode {
        let col = |f: fn(&Row) -> f64| v.iter().map(f).collect::<Vec<f64>>();
        let (along, cross) = (col(|r| r.along.abs()), col(|r| r.cross.abs()));
        let (h, vert, s, imp, imp_h, wall, rtf) = (
            col(|r| r.h),
            col(|r| r.v),
            col(|r| r.s),
            col(|r| r.improvement),
            col(|r| r.improvement_h),
            col(|r| r.wall),
            col(|r| r.rtf),
        );
        let vertical_rms =
            (vert.iter().map(|x| x * x).sum::<f64>() / vert.len().max(1) as f64).sqrt();
        println!(
            "  {:<13} {:<6} {:>8.2} {:>8.2} {:>8.2} {:>8} {:>8.2} {:>8.2} {:>8.1} {:>10} {:>10} {:>7} {:>7.1} {:>8.1}   p90 spherical {:.2} m ({:.0} ft), vertical RMS {:.2} m, worst improvement {:.0} %",
            "mean", mode, mean(&h), mean(&along), mean(&cross), "", mean(&vert), mean(&s), mean(&s) / FEET_M, if *mode == "ins" { "-".into() } else { format!("{:.0} %", mean(&imp)) }, if *mode == "ins" { "-".into() } else { format!("{:.0} %", mean(&imp_h)) }, "", mean(&wall), mean(&rtf), p90(&s), p90(&s) / FEET_M, vertical_rms, imp.iter().copied().fold(f64::INFINITY, f64::min)
        );
        means.insert(mode.to_string(), json!({ "mean_horizontal_m": mean(&h), "mean_abs_along_track_m": mean(&along), "mean_abs_cross_track_m": mean(&cross), "mean_vertical_m": mean(&vert), "mean_spherical_m": mean(&s), "p90_spherical_m": p90(&s), "vertical_rms_m": vertical_rms, "mean_improvement_pct": mean(&imp), "mean_horizontal_improvement_pct": mean(&imp_h), "horizontal_improvement_of_mean_pct": 100.0 * (1.0 - mean(&h) / per_mode_mean_ins_h), "worst_improvement_pct": imp.iter().copied().fold(f64::INFINITY, f64::min), "mean_wall_s": mean(&wall), "mean_real_time_factor": mean(&rtf) }));
    }
    means
}

/// ANEES over a tight mode's runs at each 1 Hz epoch, against its 95 % band, printed (and
/// plotted into `plot`'s figure, if given); its figures for results.json (null without runs).
fn anees_summary(
    mode: &str,
    plot: Option<&str>,
    per_mode: &BTreeMap<&str, Vec<Row>>,
    nees: &[Vec<(f64, usize)>],
    per_state: &StateSums,
) -> Value {
    let Some(anees) = vanspr_ukf::anees_over_runs(nees) else {
        return Value::Null;
    };
    let (band, epochs, dim, inside) = (
        anees.band,
        anees.values.len(),
        anees.dim,
        anees.fraction_in_band,
    );
    let values = anees.values;
    println!("  {mode} ANEES: {:.0} % of {epochs} epochs inside the 95 % band [{:.2}, {:.2}] ({dim} states, {} runs); mean ANEES {:.2}", 100.0 * inside, band.0, band.1, nees.len(), mean(&values));
    let worst = largest_first(per_state);
    println!(
        "  {mode}, mean (error / sigma)^2 per state, largest first: {}",
        listed(&worst, 10)
    );
    if let Some(suite_name) = plot {
        write_plot(suite_name, per_mode, &values, band);
    }
    json!({ "per_state_normalized_squared_error": worst.iter().map(|(n, v)| json!([n, v])).collect::<Vec<_>>(), "fraction_in_band": inside, "band": [band.0, band.1], "mean": mean(&values), "series": values, "dim": dim, "epochs": epochs })
}

/// Per tight mode: each run's NEES series, the mean squared normalized error of each state
/// over all runs and epochs (1 if consistent), and the stages' summed wall time.
#[derive(Default)]
struct TightTally {
    nees: BTreeMap<String, Vec<Vec<(f64, usize)>>>,
    per_state: BTreeMap<String, StateSums>,
    stages: BTreeMap<String, Stages>,
}

impl TightTally {
    /// Add a tight run flown in `mode` from `log` into `out`: its consistency against the
    /// truth and its stages; its time offset and along-track error over their sigmas printed
    /// and written into its `row`.
    fn add(
        &mut self,
        run: &str,
        mode: &str,
        log: &Path,
        out: &Path,
        summary: &Value,
        row: &mut Value,
    ) -> anyhow::Result<()> {
        self.stages.entry(mode.into()).or_default().add(summary);
        let (run_nees, run_states) = tight_consistency(log, out)?;
        let per_dim = print_consistency(run, mode, &run_nees, &run_states);
        let sums = self.per_state.entry(mode.into()).or_default();
        for (name, (sum, count)) in &run_states {
            let e = sums.entry(name.clone()).or_insert((0.0, 0));
            e.0 += sum;
            e.1 += count;
        }
        self.nees.entry(mode.into()).or_default().push(run_nees);
        let offset = &summary["calibration"]["time_offset"];
        let offset_z = offset_over_sigma(summary);
        let along_z = along_track_over_sigma(summary);
        if let Some(z) = offset_z {
            println!(
                "  {run:<13} {mode:<6} time offset {:+.1} ms ± {:.1} ms: {z:+.1} sigma; along track {:+.1} sigma",
                offset["error_ms"].as_f64().unwrap_or(f64::NAN),
                offset["sigma_s"].as_f64().unwrap_or(f64::NAN) * 1e3,
                along_z.unwrap_or(f64::NAN)
            );
        }
        row["mean_nees_per_state"] = json!(per_dim);
        row["time_offset_error_over_sigma"] = json!(offset_z);
        row["along_track_error_over_sigma"] = json!(along_z);
        Ok(())
    }
}

/// The suite's runs in each mode as a local campaign (`build/suite/<key>/campaign`, its logs
/// the suite's cached ones), flown afresh one job at a time so that each flight's real-time
/// factor is its own, not shared with a flight beside it.
fn fly_campaign(
    options: &SuiteOptions,
    logs: &SuiteLogs,
) -> anyhow::Result<vanspr_campaign::CampaignDir> {
    use vanspr_campaign::spec::{Plan, Source};
    let suite_file = options.suite.canonicalize()?;
    let world = logs.world_path.canonicalize()?;
    let mut plan = Plan::new(&logs.suite.name);
    plan.add_input(&suite_file, &std::fs::read(&suite_file)?);
    plan.add_input(&world, &std::fs::read(&world)?);
    let runs: Vec<(String, Source)> = logs
        .runs
        .iter()
        .map(|run| {
            let source = Source::Suite {
                file: suite_file.clone(),
                seed: logs.suite.seed,
                run: run.name.clone(),
                world: world.clone(),
            };
            (run.name.clone(), source)
        })
        .collect();
    plan.push_jobs(&logs.suite.name, &runs, &options.modes, &|mode| {
        options.tight_args_of(mode).to_vec()
    });
    for job in &mut plan.jobs {
        // The suite's cached log, beside the campaign folder.
        job.log = Path::new("..").join(&job.run);
    }
    let dir = logs.root.join("campaign");
    if dir.exists() {
        std::fs::remove_dir_all(&dir).with_context(|| dir.display().to_string())?;
    }
    let campaign = vanspr_campaign::CampaignDir::create(&dir, plan)?;
    let outcome = vanspr_campaign::local::run(&campaign, &options.vanspr, 1)?;
    if let Some((index, error)) = outcome.failed.first() {
        anyhow::bail!("job {index} of {} failed: {error}", dir.display());
    }
    Ok(campaign)
}

/// Generate (or reuse) and fly the suite; print the table; return the JSON for results.json.
pub fn run(options: &SuiteOptions) -> anyhow::Result<Value> {
    let logs = simulate_suite(options)?;
    println!();
    println!(
        "Suite {} ({} runs, difficulty {}; logs in {}, simulated in {:.0} s{})",
        logs.suite.name,
        logs.runs.len(),
        logs.difficulty_hash,
        logs.root.display(),
        logs.simulated_s,
        if logs.cached { ", cached" } else { "" }
    );
    println!(
        "  {:<13} {:<6} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>10} {:>10} {:>7} {:>7} {:>8} {:>7}",
        "run",
        "mode",
        "horiz m",
        "along m",
        "cross m",
        "floor a",
        "vert m",
        "sph m",
        "sph ft",
        "vs INS",
        "h vs INS",
        "frames",
        "wall s",
        "x RT",
        "MiB"
    );
    let campaign = fly_campaign(options, &logs)?;
    let mut rows = Vec::new();
    let mut tally = TightTally::default();
    let mut per_mode: BTreeMap<&str, Vec<Row>> = Default::default();
    for run in &logs.runs {
        let log = logs.root.join(&run.name);
        let (mut ins_spherical, mut ins_horizontal) = (f64::NAN, f64::NAN);
        for mode in &options.modes {
            let mode = mode.as_str();
            let job = campaign
                .plan
                .jobs
                .iter()
                .find(|j| j.run == run.name && j.mode == mode)
                .context("a job of the plan")?;
            let out = campaign.job_dir(job.index).join("fly");
            let summary: Value =
                serde_json::from_str(&std::fs::read_to_string(out.join("summary.json"))?)?;
            let Some([h, v, s]) = endgame(&summary) else {
                anyhow::bail!("{}: no endgame in summary.json", out.display());
            };
            if mode == "ins" {
                ins_spherical = s;
                ins_horizontal = h;
            }
            let (row, mut json_row) = table_row(
                &run.name,
                mode,
                &summary,
                [h, v, s],
                [ins_horizontal, ins_spherical],
            );
            per_mode.entry(mode).or_default().push(row);
            if TIGHT_MODES.contains(&mode) {
                tally.add(&run.name, mode, &log, &out, &summary, &mut json_row)?;
            }
            rows.push(json_row);
        }
    }
    let means = mode_means(&per_mode);
    let mut anees = serde_json::Map::new();
    for mode in TIGHT_MODES {
        if let (Some(nees), Some(per_state)) = (tally.nees.get(mode), tally.per_state.get(mode)) {
            let plot = (mode == "tight").then_some(logs.suite.name.as_str());
            anees.insert(
                mode.into(),
                anees_summary(mode, plot, &per_mode, nees, per_state),
            );
        }
    }
    let stage_table = print_stages(&tally.stages);
    let comparison = compare_front_ends(&means, &anees);
    Ok(
        json!({ "anees": anees.get("tight").cloned().unwrap_or(Value::Null), "anees_by_mode": anees, "stages_ms_per_frame": stage_table, "front_end_comparison": comparison, "suite": logs.suite.name, "runs": logs.runs.len(), "difficulty_hash": logs.difficulty_hash, "cache_key": logs.key, "simulation_s": logs.simulated_s, "rows": rows, "summary": means }),
    )
}
