//! `--update grid`: the thesis's measurement (3.2.8.2-3.2.8.7), for reproduction and
//! comparison with the tight update. At each scheduled frame, nine renders on the north/east
//! sigma grid around the prior mean (attitude and altitude at the mean), SIFT matches of each
//! against the frame, the grid measurement of `vanspr_updater::grid`, and a UKF update of the
//! horizontal position alone: altitude is never updated, as in the thesis.
//!
//! One departure, for robustness and stated: the thesis averaged every ratio-test match,
//! where one false match 300 px off moves a 100-match mean by 3 px; here the matches of each
//! render are first kept to those that fit one RANSAC homography (3 px), which the true
//! matches of a near-planar scene do.

use nalgebra::{DMatrix, DVector, Vector2};
use vanspr_camera::Camera;
use vanspr_geodesy::LocalTangentFrame;
use vanspr_render::{BodyPose, Renderer};
use vanspr_runlog::solution::UpdateRow;
use vanspr_runlog::{RigidTransform, RunLog};
use vanspr_ukf::{chi_square_quantile, Measurement, StateLayout, Ukf};
use vanspr_updater::grid::{grid_measurement, mean_pixel_shift, CellShift, GridNoise, GRID_CELLS};
use vanspr_vision::pnp::homography_inliers;
use vanspr_vision::{match_ratio, Features, FrameMatcher};
use vanspr_world::World;

use crate::frames::{FrameReader, ReadFrame};
use crate::front_end::{poses_on_grid, Viewer, VisionSetup};
use crate::options::RunOptions;
use crate::run::{no_update_row, FilterSetup, UpdateStrategy};
use crate::FlightError;
use vanspr_stages::StageClock;

/// RANSAC homography bound for a render's matches, pixels.
const HOMOGRAPHY_THRESHOLD_PX: f64 = 3.0;
/// Consecutive rejected updates flagged as a divergence.
const DIVERGENCE_RUN: usize = 5;

/// The mean shift of one render's matches against the frame, or None with too few.
fn cell_shift(
    matcher: &FrameMatcher,
    real: &Features,
    camera: &Camera,
    synthetic: &Features,
) -> Option<CellShift> {
    let min = matcher.options.min_inliers;
    for ratio in
        std::iter::once(matcher.options.ratio).chain(matcher.options.starved_ratios.iter().copied())
    {
        let matches = match_ratio(real, synthetic, ratio).ok()?;
        let (real_px, synthetic_px): (Vec<Vector2<f64>>, Vec<Vector2<f64>>) = matches
            .iter()
            .filter_map(|m| {
                let real_ideal = camera.undistort(&real.keypoints[m.query].px)?;
                Some((real_ideal, synthetic.keypoints[m.train].px))
            })
            .unzip();
        if real_px.len() < min {
            continue;
        }
        let inliers = homography_inliers(&synthetic_px, &real_px, HOMOGRAPHY_THRESHOLD_PX).ok()?;
        if inliers.len() < min {
            continue;
        }
        let pick = |v: &[Vector2<f64>]| inliers.iter().map(|&i| v[i]).collect::<Vec<_>>();
        return Some(CellShift {
            mean_shift_px: mean_pixel_shift(&pick(&synthetic_px), &pick(&real_px)),
            matches: inliers.len(),
        });
    }
    None
}

/// The thesis's grid update.
pub struct GridStrategy {
    camera: Camera,
    mount: RigidTransform,
    local: LocalTangentFrame,
    renderer: Renderer,
    matcher: FrameMatcher,
    frames: FrameReader,
    stamps: Vec<i64>,
    noise: GridNoise,
    setup: FilterSetup,
    /// The camera's time shift, where the sensor file states it, applied as a known constant
    /// (the thesis measured its latency but did not apply it).
    shift_ns: i64,
    gate: f64,
    rejected_run: usize,
    divergences: usize,
}

impl GridStrategy {
    /// Flying `log` against `world` with grid noise `noise`.
    pub fn new(
        log: &RunLog,
        world: &World,
        options: &RunOptions,
        noise: GridNoise,
    ) -> Result<Self, FlightError> {
        let VisionSetup {
            camera_stream,
            viewer:
                Viewer {
                    renderer,
                    matcher,
                    camera,
                    mount,
                    local,
                },
            stamps,
            frames,
            ..
        } = VisionSetup::new(log, world, options, false, false, &StageClock::default())?;
        Ok(Self {
            camera,
            mount,
            local,
            renderer,
            matcher,
            frames,
            stamps,
            noise,
            setup: FilterSetup::inertial(log, crate::baro::uses_baro(log, options)),
            shift_ns: (camera_stream.sensor.timeshift_cam_imu_s.unwrap_or(0.0) * 1e9).round()
                as i64,
            gate: chi_square_quantile(0.999, 2.0),
            rejected_run: 0,
            divergences: 0,
        })
    }

    fn no_update(t_ns: i64, reason: String) -> UpdateRow {
        no_update_row(t_ns, "grid", reason)
    }
}

impl UpdateStrategy for GridStrategy {
    fn setup(&self) -> &FilterSetup {
        &self.setup
    }

    fn stamps(&self) -> Vec<i64> {
        self.stamps.clone()
    }

    fn mode(&self) -> &str {
        "grid"
    }

    fn capture_ns(&self, stamp_ns: i64, _filter: &Ukf) -> i64 {
        stamp_ns + self.shift_ns
    }

    fn skip(&mut self, stamp_ns: i64) {
        // The reader reads every scheduled frame in order: the dropped one is taken off it.
        let _ = self.frames.next(stamp_ns);
    }

    fn update(&mut self, stamp_ns: i64, _capture_ns: i64, filter: &mut Ukf) -> UpdateRow {
        let real = match self.frames.next(stamp_ns) {
            Ok(ReadFrame {
                features: Some(features),
                ..
            }) => features,
            Ok(_) => return Self::no_update(stamp_ns, "the frame was not described".into()),
            Err(reason) => return Self::no_update(stamp_ns, reason),
        };
        let nav = filter.mean().nav;
        let p = filter.covariance();
        let sigma_ne_m = Vector2::new(
            p[(StateLayout::POS, StateLayout::POS)].max(0.0).sqrt(),
            p[(StateLayout::POS + 1, StateLayout::POS + 1)]
                .max(0.0)
                .sqrt(),
        );
        let at_mean = LocalTangentFrame::new(nav.pos);
        let body = BodyPose {
            position: nav.pos,
            rpy_rad: vanspr_inertial::attitude::rpy_from_quat(&nav.q_b_to_n),
        };
        let poses = poses_on_grid(
            &self.local,
            &body,
            &self.mount,
            &GRID_CELLS,
            [sigma_ne_m.x, sigma_ne_m.y],
        );
        let views = match self.renderer.render(&poses) {
            Ok(views) => views,
            Err(e) => return Self::no_update(stamp_ns, format!("render failed: {e}")),
        };
        if !views[0].sees_textured_world() {
            return Self::no_update(
                stamp_ns,
                vanspr_vision::NoUpdate::NothingRendered.to_string(),
            );
        }
        let cells: [Option<CellShift>; 9] = std::array::from_fn(|j| {
            let synthetic = self.matcher.render_features(&views[j]).ok()?;
            cell_shift(&self.matcher, &real, &self.camera, &synthetic)
        });
        let measurement = match grid_measurement(&cells, sigma_ne_m, self.noise) {
            Ok(m) => m,
            Err(reason) => return Self::no_update(stamp_ns, format!("starved: {reason}")),
        };
        let h = |s: &vanspr_ukf::FilterState| {
            let d = at_mean.ned_of(&s.nav.pos);
            Some(DVector::from_vec(vec![d.x, d.y]))
        };
        let outcome = filter.update(&Measurement {
            z: DVector::from_vec(vec![measurement.offset_ne_m.x, measurement.offset_ne_m.y]),
            r: DMatrix::from_fn(2, 2, |r, c| measurement.r_m2[(r, c)]),
            h: &h,
            nis_gate: Some(self.gate),
        });
        self.rejected_run = if outcome.accepted {
            0
        } else {
            self.rejected_run + 1
        };
        let diverged = self.rejected_run == DIVERGENCE_RUN;
        self.divergences += diverged as usize;
        let best = cells[measurement.best].map_or(0, |c| c.matches);
        UpdateRow {
            t_ns: stamp_ns,
            mode: "grid".into(),
            matches: best,
            inliers: best,
            nis: outcome.nis,
            dof: outcome.dof,
            accepted: outcome.accepted,
            reason: outcome.rejection.unwrap_or_default(),
            residual_rms_px: cells[0].map_or(f64::NAN, |c| c.mean_shift_px.norm()),
            correction_m: outcome.correction.rows(StateLayout::POS, 3).norm(),
            diverged,
        }
    }

    fn divergences(&self) -> usize {
        self.divergences
    }
}
