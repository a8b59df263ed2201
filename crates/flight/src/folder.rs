//! A run flown into its output folder, as `vanspr fly` does: the log read, free inertial
//! flown beside the aided run, the solution, its free-inertial twin (`free/`), `summary.json`
//! and `report.html` written into a staged folder that replaces the output whole when the
//! run is done (`vanspr_files::StagedOutput`).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use serde_json::json;
use vanspr_files::StagedOutput;
use vanspr_runlog::{Problem, RunLog};
use vanspr_stages::StageClock;
use vanspr_ukf::StateLayout;
use vanspr_updater::grid::GridNoise;

use crate::solution::Endgame;
use crate::{
    fly_baro_inertial, fly_free, fly_grid, fly_landmarks, fly_vision, Progress, RunOptions,
    RunOutput,
};

/// How the run is aided.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Aiding {
    /// Free inertial.
    Ins,
    /// The tight update with vision against the world.
    Tight,
    /// The thesis's grid update against the world, with its noise.
    Grid(GridNoise),
    /// The tight update from the log's known landmarks.
    Landmarks,
}

impl Aiding {
    /// Its name in `summary.json` and `updates.csv`.
    pub fn name(self) -> &'static str {
        match self {
            Aiding::Ins => "ins",
            Aiding::Tight => "tight",
            Aiding::Grid(_) => "grid",
            Aiding::Landmarks => "landmarks",
        }
    }
}

/// The program that flies, as `summary.json` names it.
#[derive(Clone, Copy, Debug)]
pub struct Program {
    /// Its version.
    pub version: &'static str,
    /// The commit it was built from.
    pub git_hash: &'static str,
}

/// A run to fly into a folder.
#[derive(Clone, Debug)]
pub struct FlyRequest {
    /// The run-log folder.
    pub log: PathBuf,
    /// The world package, for the vision updates.
    pub world: Option<PathBuf>,
    /// How it is opened (the memory its imagery may take).
    pub world_open: vanspr_world::OpenOptions,
    /// The world flattened as the thesis's (`World::flattened`).
    pub thesis_flat: bool,
    /// How it is aided; a vision aiding needs `world`.
    pub aiding: Aiding,
    /// The grid noise's name, for `summary.json` (with the grid update only).
    pub grid_r: Option<String>,
    /// The run's options.
    pub options: RunOptions,
    /// The output folder; None: `out/<run name>`.
    pub out: Option<PathBuf>,
    /// A camera or video whose frames a live run takes as they come, recorded into the
    /// output's `frames/` (with `options.frame_feed` and `options.realtime`).
    pub frames_device: Option<crate::frame_feed::FrameDevice>,
}

/// What a flown run left: its summary as written, its endgame and free inertial's, the
/// output folder and its report.
pub struct Flown {
    /// `summary.json` with its endgame.
    pub summary: serde_json::Value,
    /// The aided run's endgame error against the truth, where the log has one.
    pub endgame: Option<Endgame>,
    /// Free inertial's on the same run.
    pub free_endgame: Option<Endgame>,
    /// The output folder.
    pub out: PathBuf,
    /// Its report.
    pub report: PathBuf,
}

/// Fly `request` into its folder; the log's problems go to `warn` before the flight.
pub fn fly_to_folder(
    request: &FlyRequest,
    program: Program,
    progress: &dyn Progress,
    warn: &dyn Fn(&Problem),
) -> Result<Flown> {
    let started = Instant::now();
    // The stages outside the flight itself, which join the flight's own in summary.json.
    let clock = StageClock::default();
    let live = vanspr_runlog::LiveParts {
        imu: request.options.imu_feed.is_some(),
        frames: request.options.frame_feed.is_some(),
    };
    let log = clock
        .time("read log", || {
            match live == vanspr_runlog::LiveParts::default() {
                true => RunLog::read(&request.log),
                false => RunLog::read_live(&request.log, live),
            }
        })
        .with_context(|| format!("the run log {} is not usable", request.log.display()))?;
    log.problems.iter().for_each(warn);
    let final_out = match &request.out {
        Some(out) => out.clone(),
        // The run's name comes from its run.toml: a name with folders or '..' in it would put
        // the output elsewhere than out/.
        None if vanspr_runlog::parse::is_plain_file_name(&log.run.name) => {
            PathBuf::from("out").join(&log.run.name)
        }
        None => bail!(
            "{}: the run's name {:?} cannot name a folder under out/; give --out",
            request.log.join("run.toml").display(),
            log.run.name
        ),
    };
    let mut inputs = vec![request.log.as_path()];
    inputs.extend(request.world.as_deref());
    let staged = StagedOutput::begin(&final_out, &inputs)?;
    let out = staged.dir().to_path_buf();
    let options = &request.options;
    // Free inertial flies on a second thread beside the aided run's set-up (the world read,
    // the renderer's shaders compiled), which leaves a core idle otherwise. Each flight's
    // numbers are its own either way.
    // A live camera's frames go into the output, where the run takes them as they come.
    let device_threads = match (
        &request.frames_device,
        &options.frame_feed,
        &options.realtime,
    ) {
        (Some(device), Some(feed), Some(realtime)) => {
            let Some(camera) = log.camera.as_ref() else {
                bail!(
                    "{}: --frames-device needs cam0/sensor.yaml, the camera's model",
                    request.log.display()
                );
            };
            let folder = out.join("frames");
            std::fs::create_dir_all(&folder)
                .with_context(|| format!("cannot create {}", folder.display()))?;
            let handoff_ns = log.run.init.timestamp_ns;
            let watcher = feed.0.watch(folder.clone(), handoff_ns);
            let recorder = crate::frame_feed::record_device(
                device.clone(),
                folder,
                realtime.clone(),
                handoff_ns,
                camera.sensor.resolution,
                std::sync::Arc::clone(&feed.0),
            );
            vec![watcher, recorder]
        }
        _ => Vec::new(),
    };
    let (free, aided) = std::thread::scope(|scope| {
        let free = scope.spawn(|| clock.time("free inertial", || fly_free(&log, options)));
        let aided = fly_aided(request, &log, &out, progress, &clock);
        let free = free
            .join()
            .unwrap_or_else(|panic| std::panic::resume_unwind(panic));
        (free, aided)
    });
    if let Some(feed) = &options.frame_feed {
        // Whatever ended the run, the device and its watcher stop before the output is
        // written.
        feed.0.end();
    }
    for thread in device_threads {
        let _ = thread.join();
    }
    let free = free.with_context(|| format!("cannot fly {}", request.log.display()))?;
    let mut output = aided?;
    if let Some(output) = output.as_mut() {
        output.stages.extend(clock.totals());
    }
    let aided_apart = output.is_some();
    let output = output.as_ref().unwrap_or(&free);
    let free_endgame = log.truth.as_ref().and_then(|t| free.solution.endgame(t));
    let served = progress
        .live_end(&out)
        .map_err(|e| anyhow::anyhow!("the live outputs: {e}"))?;
    let mut summary = run_summary(
        request,
        program,
        &log,
        output,
        free_endgame.as_ref(),
        started,
    );
    if let Some(frames) = &output.live_frames {
        summary["live"] = live_summary(frames, &log, served);
        if let Some(feed) = &request.options.frame_feed {
            summary["live"]["frames_input"] = json!({
                "frames": feed.0.len(),
                "set_aside_out_of_order": feed.0.set_aside(),
                "folder": match request.frames_device {
                    Some(_) => Some("frames/".to_string()),
                    None => feed.0.folder().map(|f| f.display().to_string()),
                },
                "device_failure": feed.0.device_failure(),
            });
        }
        if let Some(feed) = &request.options.imu_feed {
            summary["live"]["imu_input"] =
                json!({ "rows": feed.0.len(), "set_aside": feed.0.notes() });
        }
        crate::realtime::write_frame_latency(&out.join("latency.csv"), frames)?;
    }
    let endgame =
        output
            .solution
            .write(&out, log.truth.as_ref(), summary.clone(), &output.updates)?;
    if aided_apart {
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
    if let Some(why) = &output.imu_stream_failure {
        bail!(
            "the live IMU stream failed: {why}; the solution up to its last row is in {}",
            out.display()
        );
    }
    let report = out.join(report.file_name().unwrap_or_default());
    Ok(Flown {
        summary: written,
        endgame,
        free_endgame,
        out,
        report,
    })
}

/// Fly the aided run (None for free inertial), writing partial solutions and diagnostics
/// into `out` as it goes.
fn fly_aided(
    request: &FlyRequest,
    log: &RunLog,
    out: &Path,
    progress: &dyn Progress,
    clock: &StageClock,
) -> Result<Option<RunOutput>> {
    let checkpoint_dir = Some(out);
    let options = &request.options;
    let world = || -> Result<(PathBuf, vanspr_world::World)> {
        let path = request
            .world
            .clone()
            .context("a vision update needs a world package")?;
        let world = clock.time("open world", || {
            vanspr_world::World::open_with(&path, &request.world_open)
        })?;
        Ok(match request.thesis_flat {
            true => (path, world.flattened()?),
            false => (path, world),
        })
    };
    let log_dir = request.log.display();
    Ok(match request.aiding {
        // Free inertial with the barometer: the vertical channel held, the rest unaided; or
        // flown live, which the reference flown alongside is not.
        Aiding::Ins if crate::baro::uses_baro(log, options) || options.realtime.is_some() => Some(
            fly_baro_inertial(log, options, progress, checkpoint_dir)
                .with_context(|| format!("cannot fly {log_dir}"))?,
        ),
        Aiding::Ins => None,
        Aiding::Tight => {
            let (path, world) = world()?;
            let diagnostics = out.join("diagnostics");
            let flown = fly_vision(
                log,
                &world,
                options,
                Some(&diagnostics),
                progress,
                checkpoint_dir,
            )
            .with_context(|| format!("cannot fly {log_dir} against {}", path.display()))?;
            Some(flown)
        }
        Aiding::Grid(noise) => {
            let (path, world) = world()?;
            let flown = fly_grid(log, &world, options, noise, progress, checkpoint_dir)
                .with_context(|| {
                    format!(
                        "cannot fly {log_dir} against {} with the grid update",
                        path.display()
                    )
                })?;
            Some(flown)
        }
        Aiding::Landmarks => Some(
            fly_landmarks(log, options, progress, checkpoint_dir)
                .with_context(|| format!("cannot fly {log_dir} with landmarks"))?,
        ),
    })
}

/// `summary.json`'s `live`: each frame's latency from delivery to its update applied (p50,
/// p95, p99), the frames dropped and why, with the outputs' own record (`served`).
fn live_summary(
    frames: &[crate::realtime::FrameFate],
    log: &RunLog,
    served: Option<serde_json::Value>,
) -> serde_json::Value {
    use crate::realtime::percentile;
    let latencies: Vec<f64> = frames
        .iter()
        .filter_map(|f| f.latency_s())
        .map(|s| s * 1e3)
        .collect();
    let dropped: Vec<&crate::realtime::FrameFate> =
        frames.iter().filter(|f| f.dropped.is_some()).collect();
    let interval_ms = log
        .camera
        .as_ref()
        .map(|c| 1e3 / c.sensor.rate_hz)
        .filter(|ms| ms.is_finite());
    let mut live = json!({
        "frames_delivered": frames.len(),
        "frames_applied": latencies.len(),
        "frames_dropped": dropped.len(),
        "dropped": dropped.iter().take(20).map(|f| json!({ "stamp_ns": f.stamp_ns, "why": f.dropped })).collect::<Vec<_>>(),
        "frame_interval_ms": interval_ms,
        "frame_latency_ms": {
            "p50": percentile(&latencies, 50.0),
            "p95": percentile(&latencies, 95.0),
            "p99": percentile(&latencies, 99.0),
            "max": percentile(&latencies, 100.0),
        },
    });
    if let (Some(served), Some(whole)) = (served, live.as_object_mut()) {
        if let Some(served) = served.as_object() {
            whole.extend(served.clone());
        }
    }
    live
}

/// `summary.json` of the run: what was flown with which options, how it went and how fast,
/// what its endgame cannot go below and the filter's own endgame sigmas.
fn run_summary(
    request: &FlyRequest,
    program: Program,
    log: &RunLog,
    output: &RunOutput,
    free_endgame: Option<&Endgame>,
    started: Instant,
) -> serde_json::Value {
    let duration_s = log_duration_s(log, output);
    let wall_s = started.elapsed().as_secs_f64();
    let accepted = output.updates.iter().filter(|u| u.accepted).count();
    let mut summary = json!({
        "program": "vanspr",
        "version": program.version,
        "git_hash": program.git_hash,
        "run": log.run.name,
        "log": request.log.display().to_string(),
        "options": run_options_summary(request, output),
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
    if !output.world_memory.is_null() {
        summary["world_memory"] = output.world_memory.clone();
    }
    if let Some(floor) = endgame_floor(log, output) {
        summary["endgame_floor"] = floor;
    }
    if let Some(sigma) = endgame_sigma(output) {
        summary["endgame_sigma"] = sigma;
    }
    if let Some(baro) = &output.baro {
        summary["baro"] = serde_json::to_value(baro).unwrap_or_default();
    }
    summary
}

/// The run's options whole, with what was chosen around them (mode, world, grid noise) and
/// the filter's states.
fn run_options_summary(request: &FlyRequest, output: &RunOutput) -> serde_json::Value {
    let mut summary = serde_json::to_value(&request.options).unwrap_or_else(|_| json!({}));
    let layout = output.filter.layout();
    let around = json!({
        "mode": request.aiding.name(),
        "grid_r": request.grid_r,
        "world": request.world.as_ref().map(|w| w.display().to_string()),
        "thesis_flat": request.thesis_flat,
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

/// Seconds of log from the handoff to the last IMU row (a live stream's, the solution's last).
fn log_duration_s(log: &RunLog, output: &RunOutput) -> f64 {
    let last_ns = log
        .imu
        .samples
        .last()
        .map(|s| s.t_ns)
        .or_else(|| output.solution.last().map(|r| r.pose.t_ns))
        .unwrap_or(log.run.init.timestamp_ns);
    (last_ns - log.run.init.timestamp_ns) as f64 * 1e-9
}

/// The process's peak resident memory, MiB (Linux's VmHWM); None where /proc has none.
fn peak_memory_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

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
