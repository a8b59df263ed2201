//! The tight update from known 3D points (`docs/tight-update.md`).
//!
//! ## Model
//! z_i = π(C_e^c (p_i + Δ_map − c_e)) + v_i: the undistorted (ideal) pixel of point i, with
//! C_e^c and c_e the camera attitude and position at the capture time t_stamp + τ (τ the
//! time-offset state), the body pose moved from the filter time by the velocity and the body
//! rate over that interval, and Δ_map the map-offset consider states (site-wide north/east
//! shift and vertical bias; true = map + Δ_map).
//!
//! ## Noise
//! Per point, R_i = σ_px² I + J_i Σ_i J_i^T: pixel noise plus the point's own position error
//! (horizontal σ_pt, vertical σ_pt and the elevation source's σ_v) projected through the
//! Jacobian J_i at the mean. Shared by all points of the frame: the stamp's jitter, the rank-1
//! term σ_j² (dz/dt)(dz/dt)^T. The update uses the block-plus-low-rank form (Woodbury).
//!
//! ## Units
//! Pixels, metres, seconds, radians.

use nalgebra::{DMatrix, Matrix2, Matrix3, Rotation3, Vector2, Vector3};
use vanspr_camera::Camera;
use vanspr_geodesy::{rot_ecef_to_ned, Geodetic, LocalTangentFrame};
use vanspr_inertial::RigidTransform;
use vanspr_ukf::{
    chi_square_quantile, FilterState, Noise, SigmaSet, StateLayout, Ukf, UpdateOutcome,
};

use crate::{LandmarkAccuracy, LandmarkObservation, MapStates, UpdaterError};

/// Options of the tight update (`summary.json` carries them).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct LandmarkUpdateOptions {
    /// Per-point gate: chi-square(2) probability.
    pub point_gate_probability: f64,
    /// Joint gate: chi-square(2 k) probability over the k points kept.
    pub frame_gate_probability: f64,
    /// Fewest points an update may use.
    pub min_points: usize,
    /// Points nearer than this to the camera (or behind it) for any sigma point are dropped.
    pub near_limit_m: f64,
    /// Consecutive failed frames that flag a divergence.
    pub divergence_after: usize,
    /// Variance factor applied to position, velocity and attitude at each failed frame while
    /// diverged, so that the gates reopen.
    pub recovery_inflation: f64,
    /// Ceilings of the recovery inflation, as 1-sigma: position (m), velocity (m/s), attitude
    /// (rad). Past them the gates are open to anything the world could show, and the sigma
    /// points must still keep the scene in front of the camera.
    pub recovery_ceiling: [f64; 3],
}

impl Default for LandmarkUpdateOptions {
    fn default() -> Self {
        Self {
            point_gate_probability: 0.999,
            frame_gate_probability: 0.9999,
            min_points: 6,
            near_limit_m: 5.0,
            divergence_after: 5,
            recovery_inflation: 4.0,
            recovery_ceiling: [50.0, 2.0, 0.3f64.to_radians()],
        }
    }
}

/// What one frame's update did, for `updates.csv`.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameReport {
    /// The frame's stamp.
    pub t_ns: i64,
    /// Observations in the frame.
    pub observations: usize,
    /// Those usable (undistorted, in front of the camera for every sigma point).
    pub usable: usize,
    /// Those that passed the per-point gate.
    pub inliers: usize,
    /// Joint NIS (NaN when no joint test was made).
    pub nis: f64,
    /// Measurement size of the joint test.
    pub dof: usize,
    /// Whether the state was updated.
    pub accepted: bool,
    /// Why not.
    pub reason: Option<String>,
    /// RMS of the inliers' innovations, pixels.
    pub residual_rms_px: f64,
    /// Size of the position correction, metres.
    pub correction_m: f64,
    /// Whether the filter is flagged as diverged after this frame.
    pub diverged: bool,
}

/// A frame's map points: ECEF, site-frame NED, and north/east from their centroid.
struct MapPoints {
    e: Vec<Vector3<f64>>,
    local: Vec<Vector3<f64>>,
    ne_from_centroid: Vec<[f64; 2]>,
}

impl MapPoints {
    fn subset(&self, indices: &[usize]) -> Vec<Vector3<f64>> {
        indices.iter().map(|i| self.e[*i]).collect()
    }
}

/// The camera as the log states it: lens, mounting `T_BS`, and the standard deviation of each
/// frame's stamp about the time offset.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraRig {
    /// Lens and sensor, distortion included.
    pub camera: Camera,
    /// Nominal mounting (the mount-rotation state corrects its rotation).
    pub mount: RigidTransform,
    /// Stamp jitter, seconds, as the log states it; None: learned from the frames
    /// ([`JitterLearner`]).
    pub jitter_s: Option<f64>,
}

/// The stamp jitter of a log that does not state it, learned from the frames.
///
/// Taken as zero, an unstated jitter made the offset confidently wrong at high body rates
/// (a four-cycle wing rock with 44 ms of jitter ended 16.8 sigma off, ±0.5 ms). Each
/// frame's points move together along their image velocity u (pixels per second of stamp
/// error); with P the innovation covariance without jitter, a = uᵀP⁻¹u and b = uᵀP⁻¹ν, the
/// frame's likeliest stamp error is s = b/a, of variance σ² + 1/a, so e = s² − 1/a estimates
/// the jitter variance σ² without bias when the model holds.
///
/// Each frame counts as w = (σ₀² / (σ₀² + 1/a))² frames, σ₀ the thesis's 44 ms: one that sees
/// its stamp error far better than σ₀ counts once however sharply it sees it, and one whose
/// stamp error hides in the state's uncertainty (early, or straight and calm) counts for
/// little. The thesis's measurement stands in as `PRIOR_FRAMES` such frames:
/// σ² = (n₀ σ₀² + Σ w e) / (n₀ + Σ w). Weighted by a² instead, the few sharpest frames set σ
/// alone, and the thesis's latency is heavy-tailed (the sample variance of ten of its frames
/// has a relative sigma over 2): twelve frames into a light-turbulence cruise σ fell to 0, that
/// frame's stamp error became the offset's with an 11 ms sigma, and over 12 such runs the
/// offset's NEES was 4.68 (1.12 with the jitter stated). The price of the prior is paid by a
/// camera without jitter: it learns σ₀ √(n₀ / (n₀ + Σ w)), 11.5 ms after 40 s (120 frames).
#[derive(Clone, Debug, Default)]
pub struct JitterLearner {
    /// Σ w e over the frames, s².
    weighted_excess: f64,
    /// Σ w: how many perfectly seen frames they are worth.
    frames_worth: f64,
    /// Σ w², Σ w² e and Σ w² e²: the spread of the frames' estimates about the learned one.
    squared_weights: f64,
    squared_weighted_excess: f64,
    squared_weighted_square: f64,
}

impl JitterLearner {
    /// The thesis's ground measurement of the stamp jitter (table 4.5), the start.
    pub const PRIOR_S: f64 = 0.044;
    const MAX_S: f64 = 0.2;
    /// How many perfectly seen frames the prior counts as.
    const PRIOR_FRAMES: f64 = 10.0;
    /// Fewest degrees of freedom the learned variance is given (Student's t variance 3).
    const MIN_DEGREES: f64 = 3.0;

    /// Add one frame's quadratic forms.
    fn observe(&mut self, a: f64, b: f64) {
        let spread = 1.0 / a;
        let prior = Self::PRIOR_S * Self::PRIOR_S;
        let w = (prior / (prior + spread)).powi(2);
        let e = (b / a).powi(2) - spread;
        // Its sums would turn NaN (and an infinite a would count as a perfect frame).
        if !(a > 0.0 && a.is_finite() && (w * w * e * e).is_finite()) {
            return;
        }
        self.weighted_excess += w * e;
        self.frames_worth += w;
        self.squared_weights += w * w;
        self.squared_weighted_excess += w * w * e;
        self.squared_weighted_square += w * w * e * e;
    }

    /// The learned jitter variance, s²: the frames' weighted estimates beside the prior's.
    fn learned_variance_s2(&self) -> f64 {
        let n0 = Self::PRIOR_FRAMES;
        ((n0 * Self::PRIOR_S * Self::PRIOR_S + self.weighted_excess) / (n0 + self.frames_worth))
            .max(0.0)
    }

    /// The degrees of freedom of the learned variance, 2 / r² with r its relative sigma, from
    /// the spread of the frames' own estimates about it (the prior's ten frames counted as
    /// exact): a heavy tail shows as a wide spread, and so as few degrees.
    fn degrees_of_freedom(&self) -> f64 {
        let m = self.learned_variance_s2();
        let spread = self.squared_weighted_square - 2.0 * m * self.squared_weighted_excess
            + m * m * self.squared_weights;
        let relative = spread.max(0.0)
            / (Self::PRIOR_FRAMES + self.frames_worth).powi(2)
            / (m * m).max(f64::MIN_POSITIVE);
        if relative > 0.0 {
            2.0 / relative
        } else {
            f64::INFINITY
        }
    }

    /// The jitter standard deviation each frame is updated with, seconds: the learned
    /// variance times ν / (ν − 2), the variance of Student's t with the learned variance's ν
    /// degrees of freedom (at least `MIN_DEGREES`).
    ///
    /// The thesis's latency is heavy-tailed, so a variance learned from its frames is itself
    /// uncertain well after the frames have pinned the offset: ν is 5-37 ten seconds into seven
    /// light-turbulence cruises like `vanspr-bench straight-points`'s, 16-59 after 60 s. Taken as
    /// exact, it left the offset's sigma too small: over 60 of those cruises its NEES was 1.40
    /// (band 0.68-1.39), and 1.14 with the jitter stated; with the factor, 1.30.
    pub fn sigma_s(&self) -> f64 {
        let nu = self.degrees_of_freedom().max(Self::MIN_DEGREES);
        let t_factor = if nu.is_finite() { nu / (nu - 2.0) } else { 1.0 };
        (self.learned_variance_s2() * t_factor)
            .sqrt()
            .min(Self::MAX_S)
    }
}

/// The median over a frame's points of each one's likeliest stamp error, seconds: the shift
/// along its image velocity `u` (pixels per second) that best explains its residual `r` under
/// its covariance S, uᵀS⁻¹r / uᵀS⁻¹u. Zero where no point moves with the stamp.
fn median_stamp_error_s(
    residuals: &[(Vector2<f64>, Option<Matrix2<f64>>)],
    velocity: &[Vector2<f64>],
) -> f64 {
    let mut errors: Vec<f64> = residuals
        .iter()
        .zip(velocity)
        .filter_map(|((r, inverse), u)| {
            let inv = (*inverse)?;
            let information = (u.transpose() * inv * u)[(0, 0)];
            (information > 0.0 && information.is_finite())
                .then(|| (u.transpose() * inv * r)[(0, 0)] / information)
        })
        .filter(|e| e.is_finite())
        .collect();
    if errors.is_empty() {
        return 0.0;
    }
    errors.sort_by(f64::total_cmp);
    let mid = errors.len() / 2;
    if errors.len() % 2 == 1 {
        errors[mid]
    } else {
        0.5 * (errors[mid - 1] + errors[mid])
    }
}

/// When a frame was captured: its stamp, and the body rate that carries each sigma point from
/// the filter time to its own capture time.
struct Capture<'a> {
    stamp_ns: i64,
    body_rate_radps: &'a Vector3<f64>,
}

/// A frame's observations whose pixels undistort: ideal pixels, map points (ECEF) and the
/// front end's pixel sigmas.
#[derive(Default)]
struct Observed {
    measured: Vec<Vector2<f64>>,
    map_e: Vec<Vector3<f64>>,
    sigmas: Vec<Option<f64>>,
}

/// The observations every sigma point sees: indices into the measured pixels, each sigma
/// point's projections of them, their map points and pixel sigmas.
struct Visible {
    measured: Vec<Vector2<f64>>,
    kept: Vec<usize>,
    projections: Vec<Vec<Vector2<f64>>>,
    points: MapPoints,
    sigmas: Vec<Option<f64>>,
}

/// Each kept point's own 2x2 noise, its image velocity (pixels per second of stamp error),
/// and the image motion the stamp's jitter gives it.
struct FrameNoise {
    points: Vec<Matrix2<f64>>,
    velocity: Vec<Vector2<f64>>,
    jitter: Vec<Vector2<f64>>,
}

/// The predicted pixels (means over the sigma points) and the kept points that passed the
/// per-point gate.
struct Gated {
    z_mean: Vec<Vector2<f64>>,
    inliers: Vec<usize>,
}

/// The tight update from known points, with its gating and divergence state.
#[derive(Clone, Debug)]
pub struct LandmarkUpdater {
    camera: Camera,
    ideal: Camera,
    mount: RigidTransform,
    accuracy: LandmarkAccuracy,
    jitter_s: Option<f64>,
    learned_jitter: JitterLearner,
    layout: StateLayout,
    map: Option<MapStates>,
    site: LocalTangentFrame,
    options: LandmarkUpdateOptions,
    failures: usize,
    diverged: bool,
    divergences: usize,
    tracks: TrackLengths,
}

/// How long landmarks stay tracked, learned from the tracks that have ended.
///
/// A point's map error is the same in every frame that sees it, so over a track of T frames
/// it carries the information of one observation, not T. Each frame's map-error variance is
/// therefore inflated by the expected track length (the mean of the completed tracks so far,
/// 10 frames before any has ended), which makes T correlated observations worth one.
#[derive(Clone, Debug, Default)]
struct TrackLengths {
    live: std::collections::HashMap<u64, usize>,
    completed: usize,
    completed_frames: usize,
}

impl TrackLengths {
    const PRIOR_FRAMES: f64 = 10.0;

    fn observe(&mut self, ids: &[u64]) {
        let seen: std::collections::HashSet<u64> = ids.iter().copied().collect();
        let ended: Vec<u64> = self
            .live
            .keys()
            .filter(|id| !seen.contains(id))
            .copied()
            .collect();
        for id in ended {
            if let Some(frames) = self.live.remove(&id) {
                self.completed += 1;
                self.completed_frames += frames;
            }
        }
        for id in ids {
            *self.live.entry(*id).or_insert(0) += 1;
        }
    }

    fn expected_frames(&self) -> f64 {
        if self.completed == 0 {
            Self::PRIOR_FRAMES
        } else {
            (self.completed_frames as f64 / self.completed as f64).max(1.0)
        }
    }
}

impl LandmarkUpdater {
    /// An updater for the camera `rig`, with the map's stated `accuracy`, the filter's
    /// `layout` (which must carry the time offset and mount rotation) and `map` states when the
    /// layout has them. `site` anchors the map offsets.
    pub fn new(
        rig: CameraRig,
        accuracy: LandmarkAccuracy,
        layout: &StateLayout,
        map: Option<MapStates>,
        site: Geodetic,
        options: LandmarkUpdateOptions,
    ) -> Result<Self, UpdaterError> {
        if layout.time_offset_index().is_none() || layout.mount_index().is_none() {
            return Err(UpdaterError::MissingCameraStates);
        }
        let CameraRig {
            camera,
            mount,
            jitter_s,
        } = rig;
        Ok(Self {
            camera,
            ideal: camera.ideal(),
            mount,
            accuracy,
            jitter_s,
            learned_jitter: JitterLearner::default(),
            layout: layout.clone(),
            map,
            site: LocalTangentFrame::new(site),
            options,
            failures: 0,
            diverged: false,
            divergences: 0,
            tracks: TrackLengths::default(),
        })
    }

    /// How often a divergence was flagged.
    pub fn divergences(&self) -> usize {
        self.divergences
    }

    /// The options it gates and recovers with.
    pub fn options(&self) -> &LandmarkUpdateOptions {
        &self.options
    }

    /// The map points of a frame, with their north/east offsets from the frame's centroid in
    /// the site frame, computed once per frame rather than once per sigma point.
    fn map_points(&self, map_e: Vec<Vector3<f64>>) -> MapPoints {
        let site_e = self.site.origin().to_ecef();
        let local: Vec<Vector3<f64>> = map_e
            .iter()
            .map(|p| self.site.rot_ecef_to_ned() * (p - site_e))
            .collect();
        let centroid = local.iter().sum::<Vector3<f64>>() / local.len().max(1) as f64;
        let ne_from_centroid = local
            .iter()
            .map(|l| [l.x - centroid.x, l.y - centroid.y])
            .collect();
        MapPoints {
            e: map_e,
            local,
            ne_from_centroid,
        }
    }

    /// True positions (ECEF) of the points for a state: map positions plus its map offsets
    /// (the shift, and the vertical bias and slopes about the points' centroid).
    fn points_for(&self, state: &FilterState, points: &MapPoints) -> Vec<Vector3<f64>> {
        let Some(m) = self.map else {
            return points.e.clone();
        };
        let first_extra = self.layout.dim() - self.layout.extra_len();
        let x = |i: usize| state.extra[i - first_extra];
        let rot_n_to_e = self.site.rot_ecef_to_ned().transpose();
        points
            .e
            .iter()
            .zip(&points.ne_from_centroid)
            .map(|(p, [dn, de])| {
                let down = x(m.vertical_index)
                    + x(m.vertical_index + 1) * dn
                    + x(m.vertical_index + 2) * de;
                p + rot_n_to_e * Vector3::new(x(m.shift_index), x(m.shift_index + 1), down)
            })
            .collect()
    }

    /// Camera attitude C_e^c and position at the capture time for a state.
    fn camera_pose(
        &self,
        state: &FilterState,
        stamp_ns: i64,
        body_rate_radps: &Vector3<f64>,
        extra_dt_s: f64,
    ) -> (Matrix3<f64>, Vector3<f64>) {
        let first_extra = self.layout.dim() - self.layout.extra_len();
        let time_offset_s = state.extra[self.layout.time_offset_index().unwrap_or(0) - first_extra];
        let mount_index = self.layout.mount_index().unwrap_or(0) - first_extra;
        let mount_correction = Vector3::new(
            state.extra[mount_index],
            state.extra[mount_index + 1],
            state.extra[mount_index + 2],
        );
        let dt = (stamp_ns - state.nav.t_ns) as f64 * 1e-9 + time_offset_s + extra_dt_s;
        let nav = &state.nav;
        let rot_n_to_e = rot_ecef_to_ned(nav.pos.lat_rad, nav.pos.lon_rad).transpose();
        let body_e = nav.pos.to_ecef() + rot_n_to_e * (nav.v_ned_mps * dt);
        let rot_b_to_n = nav.q_b_to_n.to_rotation_matrix() * Rotation3::new(body_rate_radps * dt);
        let rot_b_to_e = rot_n_to_e * rot_b_to_n.matrix();
        let rot_c_to_b = Rotation3::new(mount_correction).matrix() * self.mount.rot_s_to_b;
        (
            (rot_b_to_e * rot_c_to_b).transpose(),
            body_e + rot_b_to_e * self.mount.translation_m,
        )
    }

    /// The ideal pixel of each point for a state; None for a point behind or too near the
    /// camera.
    fn project(
        &self,
        state: &FilterState,
        points_e: &[Vector3<f64>],
        stamp_ns: i64,
        body_rate: &Vector3<f64>,
        extra_dt_s: f64,
    ) -> Vec<Option<Vector2<f64>>> {
        let (rot_e_to_c, camera_e) = self.camera_pose(state, stamp_ns, body_rate, extra_dt_s);
        points_e
            .iter()
            .map(|p| {
                let p_c = rot_e_to_c * (p - camera_e);
                (p_c.z >= self.options.near_limit_m)
                    .then(|| self.ideal.project_ideal(&p_c))
                    .flatten()
            })
            .collect()
    }

    /// The ideal pixels `state` predicts for the observations of a frame stamped `stamp_ns`
    /// (None for a point behind or too near the camera): the measurement model alone, for
    /// diagnostics and for checking it against a simulator.
    pub fn predict(
        &self,
        state: &FilterState,
        stamp_ns: i64,
        observations: &[LandmarkObservation],
        body_rate_radps: &Vector3<f64>,
    ) -> Vec<Option<Vector2<f64>>> {
        let map_e: Vec<Vector3<f64>> = observations
            .iter()
            .map(|o| Geodetic::from_degrees(o.lat_deg, o.lon_deg, o.h_m).to_ecef())
            .collect();
        self.project(
            state,
            &self.points_for(state, &self.map_points(map_e)),
            stamp_ns,
            body_rate_radps,
            0.0,
        )
    }

    /// Undistort a measured pixel with the log's lens.
    pub fn undistort(&self, px: &Vector2<f64>) -> Option<Vector2<f64>> {
        self.camera.undistort(px)
    }

    /// The share of the vertical field's variance at these points that the bias-and-slope
    /// states do not carry: (1/m) trace((I − P_A) C), with C the field's correlation between
    /// the points (squared-exponential over horizontal distance) and P_A the projection onto
    /// the plane 1, north, east. Near 1 for points spread over many correlation lengths, near 0
    /// for points within one. Without map states the whole variance stays with each point.
    fn vertical_residual_fraction(&self, points: &MapPoints) -> f64 {
        let m = points.local.len();
        if self.map.is_none() || m < 4 {
            return 1.0;
        }
        let local = &points.local;
        let centroid = local.iter().sum::<Vector3<f64>>() / m as f64;
        let scale = self.accuracy.vertical_bias_correlation_m.max(1.0);
        let a = DMatrix::from_fn(m, 3, |i, j| match j {
            0 => 1.0,
            1 => (local[i].x - centroid.x) / scale,
            _ => (local[i].y - centroid.y) / scale,
        });
        let c = DMatrix::from_fn(m, m, |i, j| {
            (-(local[i].xy() - local[j].xy()).norm_squared() / (2.0 * scale * scale)).exp()
        });
        let ata = a.transpose() * &a;
        let atca = a.transpose() * &c * &a;
        let explained = ata.try_inverse().map_or(0.0, |inv| (inv * atca).trace());
        ((m as f64 - explained) / m as f64).clamp(0.0, 1.0)
    }

    /// Per-point noise R_i at the mean state: pixel noise (the point's own sigma where the
    /// front end gave one, else the map accuracy's), plus the point's map error inflated by the
    /// expected track length (see [`TrackLengths`]); of the vertical field, only the share the
    /// map states do not carry.
    fn point_noise(
        &self,
        mean: &FilterState,
        points_e: &[Vector3<f64>],
        pixel_sigmas_px: &[Option<f64>],
        points: &MapPoints,
        stamp_ns: i64,
        body_rate: &Vector3<f64>,
    ) -> Vec<Matrix2<f64>> {
        let (rot_e_to_c, camera_e) = self.camera_pose(mean, stamp_ns, body_rate, 0.0);
        let a = &self.accuracy;
        let persistence = self.tracks.expected_frames();
        let horizontal = a.point_sigma_m.powi(2) * persistence;
        let vertical = horizontal
            + a.vertical_bias_sigma_m.powi(2)
                * self.vertical_residual_fraction(points)
                * persistence;
        let rot_n_to_e = self.site.rot_ecef_to_ned().transpose();
        let cov_e = rot_n_to_e
            * Matrix3::from_diagonal(&Vector3::new(horizontal, horizontal, vertical))
            * rot_n_to_e.transpose();
        let cov_c = rot_e_to_c * cov_e * rot_e_to_c.transpose();
        points_e
            .iter()
            .zip(pixel_sigmas_px)
            .map(|(p, sigma)| {
                let j = self.ideal.ideal_jacobian(&(rot_e_to_c * (p - camera_e)));
                Matrix2::identity() * sigma.unwrap_or(a.pixel_sigma_px).powi(2)
                    + j * cov_c * j.transpose()
            })
            .collect()
    }

    /// Update `ukf` with one frame's observations, stamped `stamp_ns`. `body_rate_radps` is
    /// the body's angular rate (body axes), which moves the attitude from the filter time to
    /// each sigma point's capture time. `pixel_sigmas_px`, one per observation where the front
    /// end knows them (vision: from each keypoint's scale), replace the map accuracy's pixel
    /// sigma. The steps are those of `docs/tight-update.md`: undistort, keep the points every
    /// sigma point sees, each point's noise and the stamp's shared jitter, the per-point gate,
    /// and the joint update behind the frame's gate.
    pub fn update(
        &mut self,
        ukf: &mut Ukf,
        stamp_ns: i64,
        observations: &[LandmarkObservation],
        pixel_sigmas_px: Option<&[f64]>,
        body_rate_radps: &Vector3<f64>,
    ) -> FrameReport {
        self.tracks
            .observe(&observations.iter().map(|o| o.id).collect::<Vec<_>>());
        let mut report = FrameReport {
            t_ns: stamp_ns,
            observations: observations.len(),
            usable: 0,
            inliers: 0,
            nis: f64::NAN,
            dof: 0,
            accepted: false,
            reason: None,
            residual_rms_px: f64::NAN,
            correction_m: 0.0,
            diverged: self.diverged,
        };
        let observed = self.undistorted(observations, pixel_sigmas_px);
        let sigma = ukf.draw_sigma_points();
        let capture = Capture {
            stamp_ns,
            body_rate_radps,
        };
        let visible = self.visible_to_every_sigma_point(&sigma, observed, &capture);
        report.usable = visible.kept.len();
        if visible.kept.len() < self.options.min_points {
            let why = format!(
                "{} usable points, fewer than {}",
                visible.kept.len(),
                self.options.min_points
            );
            return self.fail(ukf, report, why);
        }
        let noise = self.frame_noise(&sigma, &visible, &capture);
        let gated = self.per_point_gate(&sigma, &visible, &noise);
        report.inliers = gated.inliers.len();
        if gated.inliers.len() < self.options.min_points {
            let why = format!(
                "{} points passed the per-point gate, fewer than {}",
                gated.inliers.len(),
                self.options.min_points
            );
            return self.fail(ukf, report, why);
        }
        let (outcome, rms, m) = self.joint_update(ukf, &sigma, &visible, &noise, &gated);
        report.residual_rms_px = rms;
        report.dof = m;
        report.nis = outcome.nis;
        if !outcome.accepted {
            let why = outcome.rejection.unwrap_or_default();
            return self.fail(ukf, report, why);
        }
        report.accepted = true;
        report.correction_m = outcome.correction.fixed_rows::<3>(StateLayout::POS).norm();
        self.failures = 0;
        self.diverged = false;
        report.diverged = false;
        report
    }

    /// The observations whose pixels undistort, with their map points (ECEF) and their own
    /// pixel sigmas where the front end gave usable ones.
    fn undistorted(
        &self,
        observations: &[LandmarkObservation],
        pixel_sigmas_px: Option<&[f64]>,
    ) -> Observed {
        let mut observed = Observed::default();
        for (k, o) in observations.iter().enumerate() {
            if let Some(ideal) = self.camera.undistort(&Vector2::new(o.u_px, o.v_px)) {
                observed.measured.push(ideal);
                observed
                    .map_e
                    .push(Geodetic::from_degrees(o.lat_deg, o.lon_deg, o.h_m).to_ecef());
                observed.sigmas.push(
                    pixel_sigmas_px
                        .and_then(|s| s.get(k).copied())
                        .filter(|s| s.is_finite() && *s > 0.0),
                );
            }
        }
        observed
    }

    /// Keep only the points in front of the camera for every sigma point: the sigma points
    /// spread wide, and one bad projection would poison the whole prediction.
    fn visible_to_every_sigma_point(
        &self,
        sigma: &SigmaSet,
        observed: Observed,
        capture: &Capture,
    ) -> Visible {
        let all_points = self.map_points(observed.map_e);
        let all: Vec<Vec<Option<Vector2<f64>>>> = sigma
            .points
            .iter()
            .map(|p| {
                self.project(
                    p,
                    &self.points_for(p, &all_points),
                    capture.stamp_ns,
                    capture.body_rate_radps,
                    0.0,
                )
            })
            .collect();
        let kept: Vec<usize> = (0..observed.measured.len())
            .filter(|i| all.iter().all(|p| p[*i].is_some()))
            .collect();
        let projections: Vec<Vec<Vector2<f64>>> = all
            .iter()
            .map(|p| kept.iter().map(|i| p[*i].unwrap_or_default()).collect())
            .collect();
        let kept_points = self.map_points(all_points.subset(&kept));
        let sigmas: Vec<Option<f64>> = kept.iter().map(|i| observed.sigmas[*i]).collect();
        Visible {
            measured: observed.measured,
            kept,
            projections,
            points: kept_points,
            sigmas,
        }
    }

    /// Each kept point's own noise at the mean, and the image motion the stamp's jitter
    /// gives every point together.
    fn frame_noise(&self, sigma: &SigmaSet, visible: &Visible, capture: &Capture) -> FrameNoise {
        let mean_points = self.points_for(&sigma.points[0], &visible.points);
        let points = self.point_noise(
            &sigma.points[0],
            &mean_points,
            &visible.sigmas,
            &visible.points,
            capture.stamp_ns,
            capture.body_rate_radps,
        );
        // The stamp jitter moves every point along its image velocity, together.
        let eps = 1e-3;
        let later = self.project(
            &sigma.points[0],
            &mean_points,
            capture.stamp_ns,
            capture.body_rate_radps,
            eps,
        );
        let earlier = self.project(
            &sigma.points[0],
            &mean_points,
            capture.stamp_ns,
            capture.body_rate_radps,
            -eps,
        );
        let velocity: Vec<Vector2<f64>> = later
            .iter()
            .zip(&earlier)
            .map(|(a, b)| match (a, b) {
                (Some(a), Some(b)) => (a - b) / (2.0 * eps),
                _ => Vector2::zeros(),
            })
            .collect();
        let jitter_s = self.jitter_s();
        let jitter = velocity.iter().map(|v| v * jitter_s).collect();
        FrameNoise {
            points,
            velocity,
            jitter,
        }
    }

    /// The stamp jitter this frame is updated with: the log's, or the one learned from the
    /// frames before it.
    pub fn jitter_s(&self) -> f64 {
        self.jitter_s
            .unwrap_or_else(|| self.learned_jitter.sigma_s())
    }

    /// Per-point gate on each point's own predicted covariance, after the frame's shared stamp
    /// error.
    ///
    /// The gate is there for points that disagree with the rest of their frame. A late frame's
    /// points all move together along their image velocities, by the frame's own stamp error,
    /// and the thesis's latency is skewed: one frame in 25 comes more than 2 jitter sigmas
    /// late. Gated on their raw residuals, those frames lost their points, so the offset
    /// became a trimmed mean (5 ms short of the mean latency, 2.1 sigma, on a wing rock with
    /// 44 ms of jitter) and
    /// the learned jitter the spread of the frames that were left (26 ms). Each point is
    /// therefore gated on its residual less the frame's median stamp error times its image
    /// velocity (the median, so that outliers do not set it); the joint update still models
    /// the shared error.
    fn per_point_gate(&self, sigma: &SigmaSet, visible: &Visible, noise: &FrameNoise) -> Gated {
        let point_gate = chi_square_quantile(self.options.point_gate_probability, 2.0);
        let projections = &visible.projections;
        let z_mean: Vec<Vector2<f64>> = (0..visible.kept.len())
            .map(|i| {
                projections
                    .iter()
                    .zip(&sigma.wm)
                    .map(|(p, w)| p[i] * *w)
                    .sum()
            })
            .collect();
        let gated: Vec<(Vector2<f64>, Option<Matrix2<f64>>)> = (0..visible.kept.len())
            .map(|i| {
                let mut s = noise.points[i] + noise.jitter[i] * noise.jitter[i].transpose();
                for (p, w) in projections.iter().zip(&sigma.wc) {
                    let d = p[i] - z_mean[i];
                    s += d * d.transpose() * *w;
                }
                (
                    visible.measured[visible.kept[i]] - z_mean[i],
                    s.try_inverse(),
                )
            })
            .collect();
        let shared_s = median_stamp_error_s(&gated, &noise.velocity);
        let inliers: Vec<usize> = (0..visible.kept.len())
            .filter(|&i| {
                let (r, inverse) = &gated[i];
                let r = r - noise.velocity[i] * shared_s;
                inverse.is_some_and(|inv| (r.transpose() * inv * r)[(0, 0)] <= point_gate)
            })
            .collect();
        Gated { z_mean, inliers }
    }

    /// The update with the inliers, behind the frame's joint NIS gate; with the inliers'
    /// residual RMS (pixels) and the measurement's size.
    fn joint_update(
        &mut self,
        ukf: &mut Ukf,
        sigma: &SigmaSet,
        visible: &Visible,
        noise: &FrameNoise,
        gated: &Gated,
    ) -> (UpdateOutcome, f64, usize) {
        let (inliers, kept, measured) = (&gated.inliers, &visible.kept, &visible.measured);
        let m = 2 * inliers.len();
        let predicted = DMatrix::from_fn(m, sigma.points.len(), |r, c| {
            visible.projections[c][inliers[r / 2]][r % 2]
        });
        let z = nalgebra::DVector::from_fn(m, |r, _| measured[kept[inliers[r / 2]]][r % 2]);
        let blocks: Vec<DMatrix<f64>> = inliers
            .iter()
            .map(|i| DMatrix::from_column_slice(2, 2, noise.points[*i].as_slice()))
            .collect();
        let jitter_column =
            nalgebra::DVector::from_fn(m, |r, _| noise.jitter[inliers[r / 2]][r % 2]);
        if self.jitter_s.is_none() {
            let velocity =
                nalgebra::DVector::from_fn(m, |r, _| noise.velocity[inliers[r / 2]][r % 2]);
            if let Some((a, b)) = ukf.shared_column_forms(sigma, &predicted, &z, &blocks, &velocity)
            {
                self.learned_jitter.observe(a, b);
            }
        }
        // No frame is given more jitter than the rest, however late its points say it came: the
        // update is linear in the frames, so with the jitter's true variance the offset is the
        // mean latency, skew or no skew. Down-weighting the late tail made it a trimmed mean,
        // early by 1.3 ms (4 standard errors over 60 light-turbulence cruises).
        let low_rank = DMatrix::from_column_slice(m, 1, jitter_column.as_slice());
        let rms = (inliers
            .iter()
            .map(|i| (measured[kept[*i]] - gated.z_mean[*i]).norm_squared())
            .sum::<f64>()
            / inliers.len() as f64)
            .sqrt();
        let gate = chi_square_quantile(self.options.frame_gate_probability, m as f64);
        let outcome = ukf.update_with_sigma(
            sigma,
            &predicted,
            &z,
            &Noise::Structured { blocks, low_rank },
            Some(gate),
        );
        (outcome, rms, m)
    }

    /// Record a failed frame: after `divergence_after` in a row the filter is flagged as
    /// diverged, and each further failure inflates the navigation covariance.
    fn fail(&mut self, ukf: &mut Ukf, mut report: FrameReport, reason: String) -> FrameReport {
        self.failures += 1;
        if self.failures >= self.options.divergence_after {
            if !self.diverged {
                self.divergences += 1;
            }
            self.diverged = true;
            for (block, ceiling) in [StateLayout::POS, StateLayout::VEL, StateLayout::ATT]
                .iter()
                .zip(self.options.recovery_ceiling)
            {
                for i in *block..*block + 3 {
                    let factor = self
                        .options
                        .recovery_inflation
                        .min(ceiling * ceiling / ukf.covariance()[(i, i)].max(f64::MIN_POSITIVE));
                    if factor > 1.0 {
                        ukf.inflate(&[i], factor);
                    }
                }
            }
        }
        report.reason = Some(reason);
        report.diverged = self.diverged;
        report
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The quadratic forms of a frame whose likeliest stamp error is `s` seconds, seen with a
    /// sigma of `sigma_s`: a = 1/sigma², b = s a.
    fn frame(s: f64, sigma_s: f64) -> (f64, f64) {
        let a = 1.0 / (sigma_s * sigma_s);
        (a, s * a)
    }

    /// Known answers: frames that see their stamp errors perfectly count once each beside the
    /// prior's ten, and a frame whose stamp error hides in a sigma of ten times the prior's
    /// jitter counts for 1/101² of one.
    #[test]
    fn the_jitter_is_the_frames_mean_square_beside_the_prior() {
        let mut learner = JitterLearner::default();
        assert_eq!(learner.sigma_s(), JitterLearner::PRIOR_S);
        for k in 0..90 {
            let (a, b) = frame(if k % 2 == 0 { 0.02 } else { -0.02 }, 1e-6);
            learner.observe(a, b);
        }
        let expected = (10.0 * 0.044f64.powi(2) + 90.0 * 0.02f64.powi(2)) / 100.0;
        assert!((learner.learned_variance_s2() - expected).abs() < 1e-12);
        let (a, b) = frame(1.0, 0.44);
        learner.observe(a, b);
        let w = (1.0f64 / 101.0).powi(2);
        let shifted = (100.0 * expected + w * (1.0 - 0.44f64.powi(2))) / (100.0 + w);
        assert!((learner.learned_variance_s2() - shifted).abs() < 1e-12);
    }

    /// Known answer of the t-factor: n perfectly seen frames whose estimates are the prior's
    /// variance v times 1 ± d, so the learned variance is v and its relative variance
    /// n d² / (10 + n)², ν = 2 / that. A wider spread of the same mean (one frame in ten
    /// carrying the excess) gives fewer degrees and a larger jitter.
    #[test]
    fn the_jitter_used_carries_the_learned_variances_own_uncertainty() {
        let v = JitterLearner::PRIOR_S.powi(2);
        let (n, d) = (90.0, 0.6);
        let mut even = JitterLearner::default();
        for k in 0..90 {
            let e = v * if k % 2 == 0 { 1.0 + d } else { 1.0 - d };
            let (a, b) = frame(e.sqrt(), 1e-6);
            even.observe(a, b);
        }
        assert!((even.learned_variance_s2() - v).abs() < 1e-9);
        let nu = 2.0 * (10.0f64 + n).powi(2) / (n * d * d);
        assert!((even.degrees_of_freedom() - nu).abs() < 1e-6 * nu);
        assert!((even.sigma_s().powi(2) / v - nu / (nu - 2.0)).abs() < 1e-6);
        let mut tailed = JitterLearner::default();
        for k in 0..90 {
            let e = v * if k % 10 == 0 { 5.5 } else { 0.5 };
            let (a, b) = frame(e.sqrt(), 1e-6);
            tailed.observe(a, b);
        }
        assert!((tailed.learned_variance_s2() - v).abs() < 1e-9);
        assert!(tailed.degrees_of_freedom() < even.degrees_of_freedom());
        assert!(tailed.sigma_s() > even.sigma_s());
    }

    /// Weighted by the square of their sharpness, one sharp frame with no stamp
    /// error among eleven blurred ones (each saying 40 ms) set the jitter to zero. Counted
    /// once, it cannot: 41 ms.
    #[test]
    fn one_sharp_frame_does_not_set_the_jitter() {
        let mut learner = JitterLearner::default();
        for _ in 0..11 {
            let (a, b) = frame(0.05, 0.03);
            learner.observe(a, b);
        }
        let (a, b) = frame(0.0, 0.003);
        learner.observe(a, b);
        assert!(learner.sigma_s() > 0.035, "{}", learner.sigma_s());
    }

    /// Forty points of a frame stamped 0.2 s off, each residual its image velocity times that,
    /// with a tenth of the points outliers far off: the median stamp error is the frame's.
    #[test]
    fn the_frames_stamp_error_is_found_among_outliers() {
        let inverse = Some(Matrix2::identity());
        let velocity: Vec<Vector2<f64>> = (0..40)
            .map(|k| Vector2::new(300.0 + 10.0 * k as f64, -50.0 + 3.0 * k as f64))
            .collect();
        let residuals: Vec<(Vector2<f64>, Option<Matrix2<f64>>)> = velocity
            .iter()
            .enumerate()
            .map(|(k, u)| match k % 10 {
                0 => (Vector2::new(400.0, -900.0), inverse),
                _ => (u * 0.2, inverse),
            })
            .collect();
        let error = median_stamp_error_s(&residuals, &velocity);
        assert!((error - 0.2).abs() < 1e-12, "{error}");
        let still = vec![Vector2::zeros(); 40];
        assert_eq!(median_stamp_error_s(&residuals, &still), 0.0);
    }
}
