//! The tight update as a strategy of the run: a frame's world points at their pixels update
//! the full state, through `vanspr_updater::LandmarkUpdater`. The points come from an
//! [`ObservationSource`]: the log's known landmarks, or the vision front end.

use vanspr_geodesy::Geodetic;
use vanspr_runlog::solution::UpdateRow;
use vanspr_runlog::{LandmarkAccuracy, LandmarkObservation, RunLog};
use vanspr_ukf::{AugmentedPriors, StateLayout, Ukf};
use vanspr_updater::{CameraRig, LandmarkUpdateOptions, LandmarkUpdater, MapStates};
use vanspr_world::World;

use crate::frames::FrameReader;
use crate::front_end::FrontEnd;
use crate::observation::{prediction_of, FrameObservations, ObservationSource};
use crate::options::RunOptions;
use crate::propagator::{imu_layout, smoothed_body_rate, RATE_WINDOW_HALF_S};
use crate::run::{no_update_row, FilterSetup, UpdateStrategy};
use crate::schedule::select_frames;
use crate::FlightError;
use vanspr_stages::StageClock;

/// Prior sigma of the time offset when `timeshift_cam_imu` gives its mean, and when it does
/// not (then the mean is 0), seconds.
const TIME_OFFSET_SIGMA_GIVEN_S: f64 = 0.03;
const TIME_OFFSET_SIGMA_UNKNOWN_S: f64 = 0.1;
/// Prior sigma of each mount-rotation axis: a bracket measured to about a degree.
const MOUNT_SIGMA_DEG: f64 = 1.0;

/// Known world points observed in the frames (`cam0/landmarks.csv`).
pub struct KnownLandmarks<'a> {
    frames: Vec<(i64, &'a [LandmarkObservation])>,
    stamps: Vec<i64>,
    next: usize,
}

impl<'a> KnownLandmarks<'a> {
    /// The log's landmark frames that `options` schedules.
    pub fn new(log: &'a RunLog, options: &RunOptions) -> Result<Self, FlightError> {
        let observations = log
            .camera
            .as_ref()
            .ok_or_else(|| FlightError::NoCamera {
                log: log.dir.clone(),
            })?
            .landmarks
            .as_ref()
            .ok_or_else(|| FlightError::NoLandmarks {
                log: log.dir.clone(),
            })?;
        let all_frames: Vec<(i64, &[LandmarkObservation])> = observations
            .chunk_by(|a, b| a.t_ns == b.t_ns)
            .map(|chunk| (chunk[0].t_ns, chunk))
            .collect();
        let all_stamps: Vec<i64> = all_frames.iter().map(|(t, _)| *t).collect();
        let frames: Vec<(i64, &[LandmarkObservation])> =
            select_frames(&all_stamps, options.schedule, options.rate_hz)
                .into_iter()
                .map(|i| all_frames[i])
                .collect();
        Ok(Self {
            stamps: frames.iter().map(|(t, _)| *t).collect(),
            frames,
            next: 0,
        })
    }
}

impl ObservationSource for KnownLandmarks<'_> {
    fn stamps(&self) -> &[i64] {
        &self.stamps
    }

    fn observe(&mut self, stamp_ns: i64, _filter: &Ukf) -> FrameObservations {
        while self.next < self.frames.len() && self.frames[self.next].0 < stamp_ns {
            self.next += 1;
        }
        let Some((_, chunk)) = self.frames.get(self.next) else {
            return FrameObservations::NoUpdate(format!("no landmarks at {stamp_ns} ns"));
        };
        FrameObservations::Points {
            observations: chunk.to_vec(),
            pixel_sigmas_px: None,
            matches: chunk.len(),
            note: None,
        }
    }
}

/// The frames of the log, read ahead, seen by the vision front end.
pub struct VisionSource<'a> {
    frames: FrameReader,
    front_end: FrontEnd<'a>,
    stamps: Vec<i64>,
    world: &'a World,
}

impl<'a> VisionSource<'a> {
    /// The scheduled `frames` at `stamps`, matched by `front_end` against `world`.
    pub fn new(
        frames: FrameReader,
        front_end: FrontEnd<'a>,
        stamps: Vec<i64>,
        world: &'a World,
    ) -> Self {
        Self {
            frames,
            front_end,
            stamps,
            world,
        }
    }
}

impl ObservationSource for VisionSource<'_> {
    fn stamps(&self) -> &[i64] {
        &self.stamps
    }

    fn observe(&mut self, stamp_ns: i64, filter: &Ukf) -> FrameObservations {
        let observed = match self.frames.next(stamp_ns) {
            Ok(frame) => self
                .front_end
                .observe(frame, stamp_ns, &prediction_of(filter)),
            Err(reason) => FrameObservations::NoUpdate(reason),
        };
        // With nothing to track from, the next frames need describing: the reader does it
        // ahead.
        self.frames
            .describe_every_frame(!self.front_end.has_track_source());
        observed
    }

    fn skip(&mut self, stamp_ns: i64) {
        // The reader reads every scheduled frame in order: the dropped one is taken off it.
        let _ = self.frames.next(stamp_ns);
    }

    fn world_memory(&self) -> serde_json::Value {
        let paging = self.world.imagery.paging_stats();
        let device = self.front_end.imagery_on_device();
        let terrain = self.front_end.terrain_on_device();
        serde_json::json!({
            "budget_mib": self.world.imagery.budget_bytes().map(|b| b as f64 / 1048576.0),
            "pages_read": paging.reads,
            "pages_dropped": paging.evictions,
            "peak_paged_mib": paging.peak_bytes as f64 / 1048576.0,
            "device_imagery_mib": device.bytes as f64 / 1048576.0,
            "device_window_uploads": device.window_uploads,
            "device_windowed_layers": device.windowed_layers,
            "device_terrain_mib": terrain.bytes as f64 / 1048576.0,
            "device_terrain_peak_mib": terrain.peak_bytes as f64 / 1048576.0,
            "device_terrain_uploads": terrain.uploads,
        })
    }
}

/// The tight update: the full state with the camera's time offset and mount rotation, and
/// the map's errors as consider states.
pub struct TightStrategy<'a> {
    log: &'a RunLog,
    mode: &'static str,
    source: Box<dyn ObservationSource + 'a>,
    updater: LandmarkUpdater,
    map: Option<MapStates>,
    setup: FilterSetup,
    /// Index of the time offset among the augmented states.
    time_offset_extra: usize,
    clock: StageClock,
    /// A live run's clock: the body rate at a capture needs the IMU rows after it.
    realtime: Option<crate::realtime::Realtime>,
    /// A live IMU stream, where the rows arrive from one.
    imu_feed: Option<crate::imu_feed::ImuFeed>,
}

impl<'a> TightStrategy<'a> {
    /// Points from `source` on a map of `accuracy` whose offsets are anchored at `site`;
    /// `mode` names the rows of `updates.csv`; stages timed on `clock`.
    pub fn new(
        log: &'a RunLog,
        options: &RunOptions,
        accuracy: LandmarkAccuracy,
        site: Geodetic,
        source: Box<dyn ObservationSource + 'a>,
        mode: &'static str,
        clock: StageClock,
    ) -> Result<Self, FlightError> {
        let camera = log.camera.as_ref().ok_or_else(|| FlightError::NoCamera {
            log: log.dir.clone(),
        })?;
        let model = log.imu.sensor.error_model();
        let mut layout = StateLayout {
            time_offset: true,
            mount_rotation: true,
            ..imu_layout(&model, crate::baro::uses_baro(log, options))
        };
        let sensor = &camera.sensor;
        let mut priors = AugmentedPriors {
            time_offset_s: match sensor.timeshift_cam_imu_s {
                Some(shift) => (
                    shift,
                    sensor
                        .timeshift_cam_imu_sigma_s
                        .unwrap_or(TIME_OFFSET_SIGMA_GIVEN_S),
                ),
                None => (0.0, TIME_OFFSET_SIGMA_UNKNOWN_S),
            },
            mount_sigma_rad: sensor
                .t_bs_rotation_sigma_deg
                .unwrap_or([MOUNT_SIGMA_DEG; 3])
                .map(f64::to_radians),
            baro_bias: None,
            consider: vec![],
        };
        let map = options.consider_map.then(|| {
            let (states, consider_priors) = MapStates::add_to(&mut layout, accuracy);
            priors.consider = consider_priors;
            states
        });
        let rig = CameraRig {
            camera: camera.sensor.camera(),
            mount: camera.sensor.t_bs,
            jitter_s: camera.sensor.timestamp_jitter_s,
        };
        let updater = LandmarkUpdater::new(
            rig,
            accuracy,
            &layout,
            map,
            site,
            LandmarkUpdateOptions::default(),
        )
        .map_err(FlightError::Updater)?;
        let time_offset_extra =
            layout.time_offset_index().unwrap_or(0) - (layout.dim() - layout.extra_len());
        Ok(Self {
            log,
            mode,
            source,
            updater,
            map,
            setup: FilterSetup {
                layout,
                priors,
                site: Some(site),
            },
            time_offset_extra,
            clock,
            realtime: options.realtime.clone(),
            imu_feed: options.imu_feed.clone(),
        })
    }
}

impl TightStrategy<'_> {
    /// A global capture's fix of the camera position as a measurement of the full state: the
    /// body's position, its attitude carrying the lever, and its velocity carrying the time
    /// offset's error; gated on its NIS.
    fn apply_fix(
        &mut self,
        stamp_ns: i64,
        filter: &mut Ukf,
        fix: &vanspr_capture::Fix,
        matches: usize,
        inliers: usize,
        report: String,
    ) -> UpdateRow {
        let Some(site) = self.setup.site else {
            return no_update_row(stamp_ns, self.mode, "a fix needs the world's frame".into());
        };
        let local = vanspr_geodesy::LocalTangentFrame::new(site);
        let Some(camera) = self.log.camera.as_ref() else {
            return no_update_row(stamp_ns, self.mode, "a fix needs the log's camera".into());
        };
        let lever = camera.sensor.t_bs.translation_m;
        let extra = self.time_offset_extra;
        let mean_offset_s = filter.mean().extra[extra];
        let h = |x: &vanspr_ukf::FilterState| {
            let shift = x.extra[extra] - mean_offset_s;
            Some(nalgebra::DVector::from_column_slice(
                eye_of_state(&local, x, &lever, shift).as_slice(),
            ))
        };
        let before = eye_of_state(&local, filter.mean(), &lever, 0.0);
        let measurement = vanspr_ukf::Measurement {
            z: nalgebra::DVector::from_column_slice(fix.eye_local_m.as_slice()),
            r: nalgebra::DMatrix::from_iterator(3, 3, fix.cov_m2.iter().copied()),
            h: &h,
            nis_gate: Some(vanspr_ukf::chi_square_quantile(0.9999, 3.0)),
        };
        let outcome = self
            .clock
            .time("filter update", || filter.update(&measurement));
        let after = eye_of_state(&local, filter.mean(), &lever, 0.0);
        UpdateRow {
            t_ns: stamp_ns,
            mode: self.mode.into(),
            matches,
            inliers,
            nis: outcome.nis,
            dof: outcome.dof,
            accepted: outcome.accepted,
            reason: match outcome.rejection {
                Some(why) => format!("{report}; the fix was refused by the filter: {why}"),
                None => report,
            },
            residual_rms_px: f64::NAN,
            correction_m: (after - before).norm(),
            diverged: false,
        }
    }
}

impl UpdateStrategy for TightStrategy<'_> {
    fn setup(&self) -> &FilterSetup {
        &self.setup
    }

    fn stamps(&self) -> Vec<i64> {
        self.source.stamps().to_vec()
    }

    fn mode(&self) -> &str {
        self.mode
    }

    /// The stamp plus the time-offset estimate.
    fn capture_ns(&self, stamp_ns: i64, filter: &Ukf) -> i64 {
        stamp_ns + (filter.mean().extra[self.time_offset_extra] * 1e9).round() as i64
    }

    fn after_step(&mut self, filter: &mut Ukf, dt_s: f64) {
        if let Some(map) = &self.map {
            map.decorrelate(filter, dt_s);
        }
    }

    fn update(&mut self, stamp_ns: i64, capture_ns: i64, filter: &mut Ukf) -> UpdateRow {
        let (frame, pixel_sigmas_px, matches, note) = match self.source.observe(stamp_ns, filter) {
            FrameObservations::Points {
                observations,
                pixel_sigmas_px,
                matches,
                note,
            } => (observations, pixel_sigmas_px, matches, note),
            FrameObservations::NoUpdate(reason) => {
                return no_update_row(stamp_ns, self.mode, reason)
            }
            FrameObservations::Fix {
                fix,
                matches,
                inliers,
                report,
            } => {
                let report = report.to_string();
                return self.apply_fix(stamp_ns, filter, &fix, matches, inliers, report);
            }
        };
        if let Some(realtime) = &self.realtime {
            // The rate is averaged over rows either side of the capture: a live run waits
            // for the later ones to arrive, as a replay cannot help reading them.
            realtime.wait_until(capture_ns + (RATE_WINDOW_HALF_S * 1e9) as i64);
        }
        let rows: &dyn crate::imu_feed::ImuRows = match &self.imu_feed {
            Some(feed) => feed.0.as_ref(),
            None => &self.log.imu.samples,
        };
        let body_rate = smoothed_body_rate(self.log, rows, capture_ns, filter);
        let report = self.clock.time("filter update", || {
            self.updater.update(
                filter,
                stamp_ns,
                &frame,
                pixel_sigmas_px.as_deref(),
                &body_rate,
            )
        });
        UpdateRow {
            t_ns: report.t_ns,
            mode: self.mode.into(),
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
        }
    }

    fn skip(&mut self, stamp_ns: i64) {
        self.source.skip(stamp_ns);
    }

    fn divergences(&self) -> usize {
        self.updater.divergences()
    }

    fn clock(&self) -> Option<&StageClock> {
        Some(&self.clock)
    }

    fn world_memory(&self) -> serde_json::Value {
        self.source.world_memory()
    }

    fn update_options(&self) -> serde_json::Value {
        let mut options = serde_json::to_value(self.updater.options()).unwrap_or_default();
        if let Some(map) = options.as_object_mut() {
            map.insert(
                "timestamp_jitter".into(),
                serde_json::json!({
                    "stated": self.log.camera.as_ref().and_then(|c| c.sensor.timestamp_jitter_s),
                    "used_s": self.updater.jitter_s(),
                }),
            );
        }
        options
    }
}

/// The camera centre of a filter state in the world's local frame: its body position, the
/// lever through its attitude, and its velocity over `time_shift_s` (the time offset's
/// deviation from the mean the filter was propagated with), for a fix's measurement.
fn eye_of_state(
    local: &vanspr_geodesy::LocalTangentFrame,
    state: &vanspr_ukf::FilterState,
    lever_body_m: &nalgebra::Vector3<f64>,
    time_shift_s: f64,
) -> nalgebra::Vector3<f64> {
    let rot_ned_to_local = local.rot_ned_at_to_local(&state.nav.pos);
    local.ned_of(&state.nav.pos)
        + rot_ned_to_local
            * (state.nav.q_b_to_n * lever_body_m + state.nav.v_ned_mps * time_shift_s)
}
