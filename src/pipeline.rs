//! The run: a log, the filter, and the updates that aid it, to a solution.

use nalgebra::Vector3;
use vanspr_camera::Camera;
use vanspr_inertial::ImuErrorModel;
use vanspr_runlog::solution::UpdateRow;
use vanspr_runlog::{ImuSample, LandmarkObservation, RunLog};
use vanspr_ukf::{initial_estimate, AugmentedPriors, StateLayout, Ukf, UkfOptions};
use vanspr_updater::{CameraRig, LandmarkUpdateOptions, LandmarkUpdater, MapStates};

use crate::schedule::{select_frames, Schedule};
use crate::solution::SolutionRecorder;

/// Prior sigma of the time offset when `timeshift_cam_imu` gives its mean, and when it does
/// not (then the mean is 0), seconds.
const TIME_OFFSET_SIGMA_GIVEN_S: f64 = 0.03;
const TIME_OFFSET_SIGMA_UNKNOWN_S: f64 = 0.1;
/// Prior sigma of each mount-rotation axis: a bracket measured to about a degree.
const MOUNT_SIGMA_DEG: f64 = 1.0;
/// Half-width of the window of IMU rows averaged for the body rate that moves each sigma
/// point to its capture time.
const RATE_WINDOW_HALF_S: f64 = 0.15;

/// Options of a run, as the command line sets them.
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// Filter steps per second.
    pub filter_hz: f64,
    /// Carry the map offsets as consider states.
    pub consider_map: bool,
    /// Lowe's ratio for vision matching.
    pub ratio: f64,
    /// Render (and describe the render) every this many frames; frames between match the
    /// last render's features.
    pub render_every: usize,
    /// Where SIFT's pyramid starts.
    pub sift_octave: crate::flags::SiftOctave,
    /// Use only the middle half of each frame's rows (the thesis's windowing).
    pub thesis_window: bool,
    /// Which frames update the filter.
    pub schedule: Schedule,
    /// At most this many updates per second (None: as the schedule gives).
    pub rate_hz: Option<f64>,
    /// Update with points on the world's objects too, not only on its terrain.
    pub object_points: bool,
    /// Terminal progress over the scheduled frames (hidden with `--quiet` or off a terminal).
    pub progress: indicatif::ProgressBar,
    /// Where the aided run writes its partial solution as it goes (the output folder).
    pub checkpoint_dir: Option<std::path::PathBuf>,
}

/// Log time between partial solutions, seconds.
const CHECKPOINT_EVERY_S: f64 = 10.0;

/// Writes the solution so far, marked partial, every `CHECKPOINT_EVERY_S` of log, so that an
/// interrupted run leaves valid outputs (each file replaced atomically; `summary.json` says
/// `"partial": true` and how far the run got). The finished run overwrites them.
pub(crate) struct Checkpointer<'a> {
    log: &'a RunLog,
    dir: Option<&'a std::path::Path>,
    next_ns: i64,
}

impl<'a> Checkpointer<'a> {
    pub(crate) fn new(log: &'a RunLog, options: &'a RunOptions) -> Self {
        Self {
            log,
            dir: options.checkpoint_dir.as_deref(),
            next_ns: log.run.init.timestamp_ns + (CHECKPOINT_EVERY_S * 1e9) as i64,
        }
    }

    /// After the frame at `t_ns`: write when a checkpoint is due. Best effort: a checkpoint
    /// that cannot be written is skipped (the final write reports errors).
    pub(crate) fn after_frame(
        &mut self,
        t_ns: i64,
        solution: &SolutionRecorder,
        updates: &[UpdateRow],
    ) {
        let Some(dir) = self.dir.filter(|_| t_ns >= self.next_ns) else {
            return;
        };
        self.next_ns = t_ns + (CHECKPOINT_EVERY_S * 1e9) as i64;
        let summary = serde_json::json!({
            "program": "vanspr",
            "run": self.log.run.name,
            "partial": true,
            "through_s": (t_ns - self.log.run.init.timestamp_ns) as f64 * 1e-9,
            "note": "an interrupted run: the solution up to through_s; the finished run replaces it",
        });
        let _ = solution.write(dir, self.log.truth.as_ref(), summary, updates);
    }
}

/// Show one more scheduled frame done, with the real-time factor so far.
pub(crate) fn show_progress(options: &RunOptions, frames: usize, log_s: f64) {
    let bar = &options.progress;
    bar.set_length(frames as u64);
    bar.inc(1);
    let wall_s = bar.elapsed().as_secs_f64();
    if wall_s > 0.0 {
        bar.set_message(format!("{:.1}x real time", log_s / wall_s));
    }
}

/// What a run produced.
pub struct RunOutput {
    /// The solution.
    pub solution: SolutionRecorder,
    /// One row per frame offered to the updater.
    pub updates: Vec<UpdateRow>,
    /// The filter at the end.
    pub filter: Ukf,
    /// Divergences flagged.
    pub divergences: usize,
}

pub(crate) fn imu_layout(model: &ImuErrorModel) -> StateLayout {
    // Scale factors are carried when the sensor file states them: at HG1700 grade, 300 ppm
    // of 1 g is a third of the accelerometer bias.
    StateLayout {
        scale_factors: model.gyro_scale_factor_sigma > 0.0 || model.accel_scale_factor_sigma > 0.0,
        ..StateLayout::core()
    }
}

pub(crate) fn start_filter(
    log: &RunLog,
    layout: &StateLayout,
    priors: &AugmentedPriors,
) -> anyhow::Result<Ukf> {
    let model = ImuErrorModel::from_sensor(&log.imu.sensor);
    let (mean, cov) =
        initial_estimate(&log.run.init, &model, layout, priors).map_err(anyhow::Error::msg)?;
    Ukf::new(
        mean,
        cov,
        UkfOptions {
            weights: Default::default(),
            layout: layout.clone(),
        },
        model,
        log.imu.sensor.t_bs,
    )
    .map_err(anyhow::Error::msg)
}

/// Propagates the filter over the IMU rows in steps of at least one filter period, stopping
/// at requested times, and records the solution after each step.
pub(crate) struct Propagator<'a> {
    rows: &'a [ImuSample],
    next: usize,
    period_ns: i64,
}

impl<'a> Propagator<'a> {
    pub(crate) fn new(rows: &'a [ImuSample], filter_hz: f64) -> Self {
        Self {
            rows,
            next: 0,
            period_ns: (1e9 / filter_hz).round() as i64,
        }
    }

    /// Propagate through every row ending at or before `until_ns`.
    pub(crate) fn run_until(
        &mut self,
        until_ns: i64,
        ukf: &mut Ukf,
        solution: &mut SolutionRecorder,
    ) {
        self.run_until_with(until_ns, ukf, solution, |_, _| {});
    }

    /// As `run_until`, calling `after_step(filter, step seconds)` after each step.
    fn run_until_with(
        &mut self,
        until_ns: i64,
        ukf: &mut Ukf,
        solution: &mut SolutionRecorder,
        mut after_step: impl FnMut(&mut Ukf, f64),
    ) {
        while self.next < self.rows.len() && self.rows[self.next].t_ns <= until_ns {
            let start = self.next;
            let step_start_ns = self.rows[start].interval_start_ns;
            while self.next < self.rows.len() && self.rows[self.next].t_ns <= until_ns {
                self.next += 1;
                if self.rows[self.next - 1].t_ns - step_start_ns >= self.period_ns {
                    break;
                }
            }
            let step = &self.rows[start..self.next];
            ukf.propagate(step);
            after_step(
                ukf,
                (step[step.len() - 1].t_ns - step[0].interval_start_ns) as f64 * 1e-9,
            );
            solution.record(ukf);
        }
    }
}

/// The rows whose intervals end within `half_width_ns` of `t_ns` (at least the nearest row).
fn rows_around(rows: &[ImuSample], t_ns: i64, half_width_ns: i64) -> &[ImuSample] {
    let lo = rows.partition_point(|r| r.t_ns < t_ns - half_width_ns);
    let hi = rows.partition_point(|r| r.t_ns <= t_ns + half_width_ns);
    if hi > lo {
        &rows[lo..hi]
    } else {
        &rows[lo.min(rows.len().saturating_sub(1))..(lo + 1).min(rows.len())]
    }
}

/// Free inertial: the handoff and its covariance propagated with no aiding.
pub fn fly_free(log: &RunLog, options: &RunOptions) -> anyhow::Result<RunOutput> {
    let layout = imu_layout(&ImuErrorModel::from_sensor(&log.imu.sensor));
    let mut filter = start_filter(log, &layout, &AugmentedPriors::default())?;
    let mut solution = SolutionRecorder::new(&layout, filter.mean().nav.pos);
    solution.record(&filter);
    Propagator::new(&log.imu.samples, options.filter_hz).run_until(
        i64::MAX,
        &mut filter,
        &mut solution,
    );
    Ok(RunOutput {
        solution,
        updates: vec![],
        filter,
        divergences: 0,
    })
}

/// The body's angular rate at `t_ns` (body axes, bias removed): the mean of the rows within
/// ±0.15 s, centred on the capture time.
///
/// The time-offset state learns mostly from image rotation, so the rate that carries each
/// sigma point to its capture time must be the body's true rate, not its noise. One row's rate
/// carries 8.7e-4 rad/s of HG1700 noise; with 150 points that coherent "rotation" becomes
/// false information about the time offset, and the row's noise is correlated with the
/// attitude error it already caused (the last row's rate biased the offset by about one row
/// interval) or will cause (rows only ahead biased it the other way). A centred window of 30
/// rows cuts the noise by 5.5 and balances the two correlations; its lag on a 4 s wing rock is
/// under 1 % of the rate. The update therefore waits 0.15 s for the rows ahead. Measured in
/// `tests/tight_update.rs`.
fn smoothed_body_rate(log: &RunLog, t_ns: i64, filter: &Ukf) -> Vector3<f64> {
    let window = rows_around(&log.imu.samples, t_ns, (RATE_WINDOW_HALF_S * 1e9) as i64);
    let mean_rate =
        window.iter().map(|r| r.w_radps).sum::<Vector3<f64>>() / window.len().max(1) as f64;
    log.imu.sensor.t_bs.rot_s_to_b * (mean_rate - filter.mean().imu.gyro_bias_radps)
}

/// The `updates.csv` row of a scheduled frame that gave no update, and why.
pub(crate) fn no_update_row(t_ns: i64, mode: &str, reason: String) -> UpdateRow {
    UpdateRow {
        t_ns,
        mode: mode.into(),
        matches: 0,
        inliers: 0,
        nis: f64::NAN,
        dof: 0,
        accepted: false,
        reason,
        residual_rms_px: f64::NAN,
        correction_m: 0.0,
        diverged: false,
    }
}

/// Observations grouped by frame stamp.
fn frames_of(observations: &[LandmarkObservation]) -> Vec<(i64, &[LandmarkObservation])> {
    observations
        .chunk_by(|a, b| a.t_ns == b.t_ns)
        .map(|chunk| (chunk[0].t_ns, chunk))
        .collect()
}

/// What a frame gave the tight update.
pub enum FrameObservations {
    /// Points with their measured pixels; `matches` is how many candidates there were.
    Points {
        /// The observations.
        observations: Vec<LandmarkObservation>,
        /// Each observation's pixel sigma, where the front end knows it.
        pixel_sigmas_px: Option<Vec<f64>>,
        /// Candidate matches before geometric rejection.
        matches: usize,
        /// How the points were found, when not the usual way (for `updates.csv`).
        note: Option<String>,
    },
    /// The frame gives no update, for this reason.
    NoUpdate(String),
}

/// The tight update from known landmarks (`cam0/landmarks.csv`).
pub fn fly_landmarks(log: &RunLog, options: &RunOptions) -> anyhow::Result<RunOutput> {
    let camera = log
        .camera
        .as_ref()
        .ok_or_else(|| anyhow::anyhow!("{}: the log has no cam0/", log.dir.display()))?;
    let observations = camera.landmarks.as_ref().ok_or_else(|| {
        anyhow::anyhow!(
            "{}: no cam0/landmarks.csv to update with",
            log.dir.display()
        )
    })?;
    let accuracy = camera.landmark_accuracy.unwrap_or_default();
    let all_frames = frames_of(observations);
    let all_stamps: Vec<i64> = all_frames.iter().map(|(t, _)| *t).collect();
    let frames: Vec<(i64, &[LandmarkObservation])> =
        select_frames(&all_stamps, options.schedule, options.rate_hz)
            .into_iter()
            .map(|i| all_frames[i])
            .collect();
    let stamps: Vec<i64> = frames.iter().map(|(t, _)| *t).collect();
    let site = start_filter(log, &StateLayout::core(), &AugmentedPriors::default())?
        .mean()
        .nav
        .pos;
    let mut next = 0;
    fly_tight(
        log,
        options,
        accuracy,
        site,
        &stamps,
        "landmarks",
        &mut |stamp_ns, _| {
            while next < frames.len() && frames[next].0 < stamp_ns {
                next += 1;
            }
            let chunk = frames[next].1;
            FrameObservations::Points {
                observations: chunk.to_vec(),
                pixel_sigmas_px: None,
                matches: chunk.len(),
                note: None,
            }
        },
    )
}

/// The tight update at each of `stamps`: propagate to the frame's capture time (its stamp
/// plus the time-offset estimate), ask `observe` for the frame's observations, update.
/// `accuracy` is the map's, `site` anchors the map offsets.
pub fn fly_tight(
    log: &RunLog,
    options: &RunOptions,
    accuracy: vanspr_runlog::LandmarkAccuracy,
    site: vanspr_geodesy::Geodetic,
    stamps: &[i64],
    mode: &str,
    observe: &mut dyn FnMut(i64, &Ukf) -> FrameObservations,
) -> anyhow::Result<RunOutput> {
    let camera = log
        .camera
        .as_ref()
        .ok_or_else(|| anyhow::anyhow!("{}: the log has no cam0/", log.dir.display()))?;
    let model = ImuErrorModel::from_sensor(&log.imu.sensor);
    let mut layout = StateLayout {
        time_offset: true,
        mount_rotation: true,
        ..imu_layout(&model)
    };
    let mut priors = AugmentedPriors {
        time_offset_s: match camera.sensor.timeshift_cam_imu_s {
            Some(shift) => (shift, TIME_OFFSET_SIGMA_GIVEN_S),
            None => (0.0, TIME_OFFSET_SIGMA_UNKNOWN_S),
        },
        mount_sigma_rad: MOUNT_SIGMA_DEG.to_radians(),
        consider: vec![],
    };
    if options.consider_map {
        layout.consider = vec![
            "map_shift_n [m]".into(),
            "map_shift_e [m]".into(),
            "map_vertical [m]".into(),
            "map_slope_n [m m^-1]".into(),
            "map_slope_e [m m^-1]".into(),
        ];
        let (h, v) = (
            accuracy.horizontal_shift_sigma_m.max(1e-3),
            accuracy.vertical_bias_sigma_m.max(1e-3),
        );
        let slope = v / accuracy.vertical_bias_correlation_m.max(1.0);
        priors.consider = vec![(0.0, h), (0.0, h), (0.0, v), (0.0, slope), (0.0, slope)];
    }
    let map_states = options.consider_map.then(|| MapStates {
        shift_index: layout.consider_index(),
        vertical_index: layout.consider_index() + 2,
    });
    let mut filter = start_filter(log, &layout, &priors)?;
    let rig = CameraRig {
        camera: Camera::from_sensor(&camera.sensor),
        mount: camera.sensor.t_bs,
        jitter_s: camera.sensor.timestamp_jitter_s.unwrap_or(0.0),
    };
    let mut updater = LandmarkUpdater::new(
        rig,
        accuracy,
        &layout,
        map_states,
        site,
        LandmarkUpdateOptions::default(),
    )
    .map_err(anyhow::Error::msg)?;
    let mut solution = SolutionRecorder::new(&layout, site);
    solution.record(&filter);
    let time_offset_index =
        layout.time_offset_index().unwrap_or(0) - (layout.dim() - layout.extra_len());
    let mut propagator = Propagator::new(&log.imu.samples, options.filter_hz);
    let mut updates = Vec::new();
    // The elevation source's vertical error is correlated over `vertical_bias_correlation_m`
    // on the ground, so the bias the camera sees changes as its view moves: the vertical map
    // state decorrelates over the time the aircraft takes to cross one correlation length.
    let vertical_decay = |f: &mut Ukf, dt_s: f64| {
        if let Some(m) = map_states {
            let ground_speed = f.mean().nav.v_ned_mps.xy().norm().max(1.0);
            let tau_s = accuracy.vertical_bias_correlation_m / ground_speed;
            let slope_sigma =
                accuracy.vertical_bias_sigma_m / accuracy.vertical_bias_correlation_m.max(1.0);
            f.decorrelate(
                m.vertical_index,
                accuracy.vertical_bias_sigma_m,
                tau_s,
                dt_s,
            );
            f.decorrelate(m.vertical_index + 1, slope_sigma, tau_s, dt_s);
            f.decorrelate(m.vertical_index + 2, slope_sigma, tau_s, dt_s);
        }
    };
    let start_ns = log.run.init.timestamp_ns;
    let mut checkpoints = Checkpointer::new(log, options);
    for &stamp_ns in stamps {
        show_progress(options, stamps.len(), (stamp_ns - start_ns) as f64 * 1e-9);
        let capture_ns = stamp_ns + (filter.mean().extra[time_offset_index] * 1e9).round() as i64;
        propagator.run_until_with(capture_ns, &mut filter, &mut solution, vertical_decay);
        let (frame, pixel_sigmas_px, matches, note) = match observe(stamp_ns, &filter) {
            FrameObservations::Points {
                observations,
                pixel_sigmas_px,
                matches,
                note,
            } => (observations, pixel_sigmas_px, matches, note),
            FrameObservations::NoUpdate(reason) => {
                updates.push(no_update_row(stamp_ns, mode, reason));
                continue;
            }
        };
        let body_rate = smoothed_body_rate(log, capture_ns, &filter);
        let report = updater.update(
            &mut filter,
            stamp_ns,
            &frame,
            pixel_sigmas_px.as_deref(),
            &body_rate,
        );
        updates.push(UpdateRow {
            t_ns: report.t_ns,
            mode: mode.into(),
            matches,
            inliers: report.inliers,
            nis: report.nis,
            dof: report.dof,
            accepted: report.accepted,
            reason: match (report.reason, note) {
                (Some(reason), Some(note)) => format!("{reason}; {note}"),
                (reason, note) => reason.or(note).unwrap_or_default(),
            },
            residual_rms_px: report.residual_rms_px,
            correction_m: report.correction_m,
            diverged: report.diverged,
        });
        checkpoints.after_frame(stamp_ns, &solution, &updates);
    }
    propagator.run_until_with(i64::MAX, &mut filter, &mut solution, vertical_decay);
    let divergences = updater.divergences();
    Ok(RunOutput {
        solution,
        updates,
        filter,
        divergences,
    })
}
