//! `vanspr fly`: the handoff, the IMU stream, the updates, to a written solution.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use serde_json::json;
use vanspr_runlog::RunLog;
use vanspr_ukf::StateLayout;
use vanspr_updater::grid::GridNoise;

use vanspr_flight::solution::{endgame_error, Endgame};
use vanspr_flight::{
    fly_free, fly_grid, fly_landmarks, fly_vision, Progress, RunOptions, RunOutput,
};
use vanspr_stages::StageClock;

use crate::flags::{FlyArgs, GridR, Mode, Update};
use vanspr_files::StagedOutput;

/// The thesis's constant grid measurement sigma per axis, metres (eq 3.83).
const THESIS_GRID_SIGMA_M: f64 = 20.0;

/// Estimates of the augmented states against `truth/calibration.toml`, where it has them.
fn calibration_summary(log: &RunLog, output: &RunOutput) -> serde_json::Value {
    let filter = &output.filter;
    let layout: &StateLayout = filter.layout();
    let first_extra = layout.dim() - layout.extra_len();
    let sigma = |i: usize| filter.covariance()[(i, i)].max(0.0).sqrt();
    let truth = log.truth.as_ref().and_then(|t| t.calibration.clone());
    let mut out = serde_json::Map::new();
    if let Some(i) = layout.time_offset_index() {
        let estimate = filter.mean().extra[i - first_extra];
        let mut entry = json!({ "estimate_s": estimate, "sigma_s": sigma(i) });
        if let Some(t) = truth.as_ref().and_then(|c| c.timeshift_cam_imu_s) {
            entry["truth_s"] = json!(t);
            entry["error_ms"] = json!((estimate - t) * 1e3);
        }
        out.insert("time_offset".into(), entry);
    }
    if let Some(i) = layout.mount_index() {
        let estimate: Vec<f64> = (0..3)
            .map(|k| filter.mean().extra[i - first_extra + k].to_degrees())
            .collect();
        let sigmas: Vec<f64> = (0..3).map(|k| sigma(i + k).to_degrees()).collect();
        let mut entry = json!({ "estimate_deg": estimate, "sigma_deg": sigmas });
        if let Some(t) = truth.as_ref().and_then(|c| c.camera_mount_rotation_deg) {
            let error: Vec<f64> = (0..3).map(|k| estimate[k] - t[k]).collect();
            entry["truth_deg"] = json!(t);
            entry["error_deg"] = json!(error);
            entry["error_norm_deg"] = json!(error.iter().map(|e| e * e).sum::<f64>().sqrt());
        }
        out.insert("mount_rotation".into(), entry);
    }
    serde_json::Value::Object(out)
}

/// What the endgame error cannot go below on this run, by component, from the truth's
/// calibration: along track the speed times the time offset's final sigma (a stamp error of
/// σ_τ moves every matched view by v σ_τ) and the map's true shift along track, their RSS;
/// across track the shift's other part; vertically the terrain's true bias, or for a landmark
/// map the true vertical offset of the last frame's points (`truth/map_vertical.csv`): a map
/// standing too high looks, to a camera, exactly like an aircraft flying too low.
fn endgame_floor(log: &RunLog, output: &RunOutput) -> Option<serde_json::Value> {
    let truth = log.truth.as_ref()?;
    let calibration = truth.calibration.as_ref()?;
    let last = output.solution.last()?;
    let v = truth.at(last.pose.t_ns)?.v_ned_mps.xy();
    let speed = v.norm();
    if speed < 0.5 {
        return None;
    }
    let along = v / speed;
    let filter = &output.filter;
    let sigma_tau_s = filter
        .layout()
        .time_offset_index()
        .map_or(0.0, |i| filter.covariance()[(i, i)].max(0.0).sqrt());
    let [shift_n, shift_e] = calibration.map_shift_ne_m.unwrap_or([0.0, 0.0]);
    let shift_along = shift_n * along.x + shift_e * along.y;
    let shift_cross = along.x * shift_e - along.y * shift_n;
    Some(json!({
        "along_track_m": (speed * sigma_tau_s).hypot(shift_along),
        "map_shift_along_track_m": shift_along.abs(),
        "cross_track_m": shift_cross.abs(),
        "vertical_m": calibration
            .dem_bias_m
            .or_else(|| truth.map_vertical_at(last.pose.t_ns).map(|s| s.down_m))
            .unwrap_or(0.0)
            .abs(),
        "speed_mps": speed,
        "sigma_time_offset_s": sigma_tau_s,
    }))
}

/// The filter's own final 1-sigma position uncertainty along the estimated track, across it
/// and down, from its full covariance (the north-east correlation included): what each
/// endgame component is judged against.
fn endgame_sigma(output: &RunOutput) -> Option<serde_json::Value> {
    let last = output.solution.last()?;
    let v = last.pose.v_ned_mps.xy();
    let speed = v.norm();
    if speed < 0.5 {
        return None;
    }
    let along = v / speed;
    let across = nalgebra::Vector2::new(-along.y, along.x);
    let p = output.filter.covariance();
    let ne = nalgebra::Matrix2::new(p[(0, 0)], p[(0, 1)], p[(1, 0)], p[(1, 1)]);
    let sigma = |u: nalgebra::Vector2<f64>| (u.dot(&(ne * u))).max(0.0).sqrt();
    Some(json!({
        "along_track_m": sigma(along),
        "cross_track_m": sigma(across),
        "vertical_m": p[(2, 2)].max(0.0).sqrt(),
    }))
}

/// Frames done and the real-time factor on the terminal, as the run flies.
struct ProgressBar(indicatif::ProgressBar);

impl ProgressBar {
    /// Hidden with `--quiet` or off a terminal.
    fn new(quiet: bool) -> Self {
        Self(if quiet || !std::io::stderr().is_terminal() {
            indicatif::ProgressBar::hidden()
        } else {
            indicatif::ProgressBar::new(0).with_style(
                indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} frames, {msg}")
                    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
            )
        })
    }
}

impl Progress for ProgressBar {
    fn frame_done(&self, frames: usize, log_s: f64) {
        let bar = &self.0;
        bar.set_length(frames as u64);
        bar.inc(1);
        let wall_s = bar.elapsed().as_secs_f64();
        if wall_s > 0.0 {
            bar.set_message(format!("{:.1}x real time", log_s / wall_s));
        }
    }
}

/// The process's peak resident memory, MiB (Linux's VmHWM); None where /proc has none.
fn peak_memory_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

/// The run's options whole, with what the command line chose around them (mode, world, grid
/// noise) and the filter's states, for `summary.json`.
fn run_options_summary(
    options: &RunOptions,
    mode: &str,
    args: &FlyArgs,
    output: &RunOutput,
) -> serde_json::Value {
    let mut summary = serde_json::to_value(options).unwrap_or_else(|_| json!({}));
    let layout = output.filter.layout();
    let around = json!({
        "mode": mode,
        "grid_r": (mode == "grid").then(|| format!("{:?}", args.grid_r)),
        "world": args.world.as_ref().map(|w| w.display().to_string()),
        "thesis_flat": args.thesis_flat,
        "sigma_points": output.filter.weights(),
        "update": output.update_options,
        "states": layout.describe().iter().map(|d| d.name.clone()).collect::<Vec<_>>(),
        "consider_states": layout.consider.clone(),
    });
    if let (Some(whole), Some(around)) = (summary.as_object_mut(), around.as_object()) {
        whole.extend(around.clone());
    }
    summary
}

/// What a run was flown with, as `summary.json` and `updates.csv` name it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Flown {
    Ins,
    Tight,
    Grid,
    Landmarks,
}

impl Flown {
    fn name(self) -> &'static str {
        match self {
            Flown::Ins => "ins",
            Flown::Tight => "tight",
            Flown::Grid => "grid",
            Flown::Landmarks => "landmarks",
        }
    }
}

/// The command line's options for the run, each checked.
fn run_options(args: &FlyArgs) -> Result<RunOptions> {
    if !(args.filter_hz.is_finite() && args.filter_hz > 0.0) {
        bail!(
            "--filter-hz must be a positive number, got {}",
            args.filter_hz
        );
    }
    if let Some(rate) = args.rate {
        if !(rate.is_finite() && rate > 0.0) {
            bail!("--rate must be a positive number of updates per second, got {rate}");
        }
    }
    if !(args.ratio > 0.0 && args.ratio < 1.0) {
        bail!("--ratio must lie between 0 and 1, got {}", args.ratio);
    }
    Ok(RunOptions {
        filter_hz: args.filter_hz,
        consider_map: !args.no_consider,
        ratio: args.ratio,
        render_every: args
            .render_every
            .unwrap_or(args.front_end.default_render_every())
            .max(1),
        sift_octave: args.sift_octave,
        thesis_window: args.thesis_window,
        schedule: args.schedule,
        rate_hz: args.rate,
        object_points: !args.terrain_points_only,
        front_end: args.front_end,
    })
}

/// Fly the aided run the command line asks for (None for `--mode ins`), writing partial
/// solutions and diagnostics into `out` as it goes.
fn fly_aided(
    args: &FlyArgs,
    log: &RunLog,
    options: &RunOptions,
    out: &Path,
    progress: &ProgressBar,
    clock: &StageClock,
) -> Result<(Flown, Option<RunOutput>)> {
    let checkpoint_dir = Some(out);
    let update = args.update.unwrap_or(if args.world.is_some() {
        Update::Tight
    } else {
        Update::Landmarks
    });
    let world = |needs: &str| match &args.world {
        Some(path) => {
            let world = clock.time("open world", || vanspr_world::World::open(path))?;
            Ok((
                path,
                if args.thesis_flat {
                    world.flattened()
                } else {
                    world
                },
            ))
        }
        None => bail!("{needs}"),
    };
    Ok(match (args.mode, update) {
        (Mode::Ins, _) => (Flown::Ins, None),
        (Mode::Aided, Update::Tight) => {
            let (path, world) = world("--update tight needs --world PKG (a package from vworld build), or use --update landmarks with a log that has cam0/landmarks.csv")?;
            let diagnostics = out.join("diagnostics");
            let output = fly_vision(
                log,
                &world,
                options,
                Some(&diagnostics),
                progress,
                checkpoint_dir,
            )
            .with_context(|| {
                format!(
                    "cannot fly {} against {}",
                    args.log.display(),
                    path.display()
                )
            })?;
            (Flown::Tight, Some(output))
        }
        (Mode::Aided, Update::Grid) => {
            let (path, world) =
                world("--update grid needs --world PKG (a package from vworld build)")?;
            let noise = match args.grid_r {
                GridR::Constant => GridNoise::Constant(THESIS_GRID_SIGMA_M),
                GridR::Empirical => GridNoise::Empirical,
            };
            let output = fly_grid(log, &world, options, noise, progress, checkpoint_dir)
                .with_context(|| {
                    format!(
                        "cannot fly {} against {} with the grid update",
                        args.log.display(),
                        path.display()
                    )
                })?;
            (Flown::Grid, Some(output))
        }
        (Mode::Aided, Update::Landmarks) => {
            let output = fly_landmarks(log, options, progress, checkpoint_dir)
                .with_context(|| format!("cannot fly {} with landmarks", args.log.display()))?;
            (Flown::Landmarks, Some(output))
        }
    })
}

/// Seconds of log from the handoff to the last IMU row.
fn log_duration_s(log: &RunLog) -> f64 {
    (log.imu
        .samples
        .last()
        .map_or(log.run.init.timestamp_ns, |s| s.t_ns)
        - log.run.init.timestamp_ns) as f64
        * 1e-9
}

/// `summary.json` of the run: what was flown with which options, how it went and how fast.
fn run_summary(
    args: &FlyArgs,
    log: &RunLog,
    options: &RunOptions,
    flown: Flown,
    output: &RunOutput,
    free_endgame: Option<&Endgame>,
    started: Instant,
) -> serde_json::Value {
    let duration_s = log_duration_s(log);
    let wall_s = started.elapsed().as_secs_f64();
    let accepted = output.updates.iter().filter(|u| u.accepted).count();
    let mut summary = json!({
        "program": "vanspr",
        "version": env!("CARGO_PKG_VERSION"),
        "git_hash": env!("VANSPR_GIT_HASH"),
        "run": log.run.name,
        "log": args.log.display().to_string(),
        "options": run_options_summary(options, flown.name(), args, output),
        "duration_s": duration_s,
        "frames_offered": output.updates.len(),
        "frames_used": accepted,
        "updates_accepted": accepted,
        "divergences": output.divergences,
        "cholesky_fallbacks": output.filter.cholesky_fallbacks(),
        "calibration": calibration_summary(log, output),
        "wall_time_s": wall_s,
        "peak_memory_mib": peak_memory_mib(),
        "real_time_factor": duration_s / wall_s,
        "stages": output.stages,
    });
    if let Some(e) = free_endgame {
        summary["free_inertial_endgame"] = e.json();
    }
    summary
}

/// The run's one-paragraph result: how fast, how many frames, the endgame against free
/// inertial's.
fn print_result(
    summary: &serde_json::Value,
    flown: Flown,
    endgame: Option<Endgame>,
    free_endgame: Option<Endgame>,
) {
    let number = |key: &str| summary[key].as_f64().unwrap_or(f64::NAN);
    let (duration_s, wall_s) = (number("duration_s"), number("wall_time_s"));
    println!(
        "flew {} ({}): {duration_s:.1} s of log in {wall_s:.2} s ({:.0}x real time), {}/{} frames used",
        summary["run"],
        flown.name(),
        duration_s / wall_s,
        summary["frames_used"],
        summary["frames_offered"]
    );
    if let Some(e) = endgame {
        println!("endgame error against truth: horizontal {:.1} m, vertical {:.1} m, spherical {:.1} m ({:.0} ft)", e.horizontal_m, e.vertical_m, e.spherical_m, e.spherical_m / 0.3048);
    }
    if let (Some(e), Some(f), true) = (endgame, free_endgame, flown != Flown::Ins) {
        println!("free inertial on the same run:  horizontal {:.1} m, vertical {:.1} m, spherical {:.1} m ({:.0} ft); {}", f.horizontal_m, f.vertical_m, f.spherical_m, f.spherical_m / 0.3048, compared_with_free(e.spherical_m, f.spherical_m));
    }
}

/// "60 % better" or, where aiding made it worse, "5.4 times free inertial's error" (a run that
/// read "-543 % better" helped no one).
fn compared_with_free(aided_m: f64, free_m: f64) -> String {
    if aided_m <= free_m {
        format!("{:.0} % better", 100.0 * (free_m - aided_m) / free_m)
    } else {
        format!("worse: {:.1} times free inertial's error", aided_m / free_m)
    }
}

pub fn run(args: &FlyArgs) -> Result<()> {
    let started = Instant::now();
    let options = run_options(args)?;
    // The stages outside the flight itself, which join the flight's own in summary.json.
    let clock = StageClock::default();
    let log = clock
        .time("read log", || RunLog::read(&args.log))
        .with_context(|| format!("the run log {} is not usable", args.log.display()))?;
    if !args.quiet {
        for problem in &log.problems {
            eprintln!("vanspr: warning: {problem}");
        }
    }
    let final_out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out").join(&log.run.name));
    let staged = StagedOutput::begin(&final_out)?;
    let out = staged.dir().to_path_buf();
    let progress = ProgressBar::new(args.quiet);
    // Free inertial flies on a second thread beside the aided run's set-up (the world read,
    // the renderer's shaders compiled), which leaves a core idle: 60 ms of a 2.8 s run of
    // the seed-replica suite's conex-00. Each flight's numbers are its own either way.
    let (free, aided) = std::thread::scope(|scope| {
        let free = scope.spawn(|| clock.time("free inertial", || fly_free(&log, &options)));
        let aided = fly_aided(args, &log, &options, &out, &progress, &clock);
        let free = free
            .join()
            .unwrap_or_else(|panic| std::panic::resume_unwind(panic));
        (free, aided)
    });
    let free = free.with_context(|| format!("cannot fly {}", args.log.display()))?;
    let (flown, mut output) = aided?;
    if let Some(output) = output.as_mut() {
        output.stages.extend(clock.totals());
    }
    progress.0.finish_and_clear();
    let output = output.as_ref().unwrap_or(&free);
    let free_endgame = log
        .truth
        .as_ref()
        .zip(free.solution.last())
        .and_then(|(t, row)| endgame_error(row, t));
    let mut summary = run_summary(
        args,
        &log,
        &options,
        flown,
        output,
        free_endgame.as_ref(),
        started,
    );
    if let Some(floor) = endgame_floor(&log, output) {
        summary["endgame_floor"] = floor;
    }
    if let Some(sigma) = endgame_sigma(output) {
        summary["endgame_sigma"] = sigma;
    }
    let endgame =
        output
            .solution
            .write(&out, log.truth.as_ref(), summary.clone(), &output.updates)?;
    if flown != Flown::Ins {
        let free_summary = json!({ "program": "vanspr", "run": log.run.name, "options": { "mode": "ins" }, "note": "free inertial flown alongside the aided solution in the folder above" });
        free.solution
            .write(&out.join("free"), log.truth.as_ref(), free_summary, &[])?;
    }
    let mut written = summary;
    if let Some(e) = &endgame {
        written["endgame"] = e.json();
    }

    let report = vanspr_report::html::write_report(&log, &out, &written)?;
    let out = staged.commit()?;
    if !args.quiet {
        print_result(&written, flown, endgame, free_endgame);
        let report = out.join(report.file_name().unwrap_or_default());
        println!(
            "solution written to {}; report: {}",
            out.display(),
            report.display()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::{compared_with_free, run_options};
    use clap::Parser;

    /// `vanspr fly`'s flag defaults are the library's defaults (`vanspr calibrate` flies with
    /// the latter).
    #[test]
    fn the_flags_default_to_the_librarys_run_options() {
        let cli = crate::flags::Cli::parse_from(["vanspr", "fly", "--log", "run7"]);
        let crate::flags::Command::Fly(args) = cli.command else {
            panic!("fly");
        };
        assert_eq!(
            run_options(&args).expect("options"),
            vanspr_flight::RunOptions::default()
        );
    }

    /// Without `--render-every`, each front end keyframes at its own interval (tracking 5,
    /// classic 3, the comparison it is kept for); given, it stands for either.
    #[test]
    fn the_keyframe_interval_defaults_by_front_end() {
        let interval = |extra: &[&str]| {
            let mut argv = vec!["vanspr", "fly", "--log", "run7"];
            argv.extend_from_slice(extra);
            let crate::flags::Command::Fly(args) = crate::flags::Cli::parse_from(argv).command
            else {
                panic!("fly");
            };
            run_options(&args).expect("options").render_every
        };
        assert_eq!(interval(&[]), 5);
        assert_eq!(interval(&["--front-end", "classic"]), 3);
        assert_eq!(
            interval(&["--front-end", "classic", "--render-every", "4"]),
            4
        );
        assert_eq!(interval(&["--render-every", "2"]), 2);
    }

    #[test]
    fn a_worse_run_says_worse_not_a_negative_improvement() {
        assert_eq!(compared_with_free(50.0, 125.0), "60 % better");
        assert_eq!(
            compared_with_free(554.0, 86.0),
            "worse: 6.4 times free inertial's error"
        );
    }
}
