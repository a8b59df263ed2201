//! The tight update's inputs as a log or a front end states them: known points observed at
//! pixels, and the accuracy of the map they come from. Plain data: `vanspr-runlog` reads and
//! writes them (`cam0/landmarks.csv`, `cam0/landmarks.yaml`), the front end makes them.

/// A known world point observed at a (distorted) pixel in a frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LandmarkObservation {
    /// The frame's time stamp.
    pub t_ns: i64,
    /// Point identifier, stable across frames.
    pub id: u64,
    /// The point's latitude, degrees (as the world model gives it).
    pub lat_deg: f64,
    /// The point's longitude, degrees.
    pub lon_deg: f64,
    /// The point's WGS-84 ellipsoidal height, metres.
    pub h_m: f64,
    /// Measured pixel column (OpenCV convention).
    pub u_px: f64,
    /// Measured pixel row.
    pub v_px: f64,
}

/// `cam0/landmarks.yaml` (VANSPR extension): the stated accuracy of the landmark positions
/// and pixels in `cam0/landmarks.csv`. Errors shared by many points (a registration shift of
/// the whole site, a smooth vertical bias of the elevation source) are listed apart from each
/// point's own error, because a filter must not average them away.
///
/// # Units
/// metres and pixels, 1-sigma.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LandmarkAccuracy {
    /// Pixel noise of each observation (undistorted image).
    pub pixel_sigma_px: f64,
    /// Horizontal shift of the whole map (orthoimage registration), per axis.
    pub horizontal_shift_sigma_m: f64,
    /// Vertical bias of the elevation source.
    pub vertical_bias_sigma_m: f64,
    /// Distance over which that vertical bias stays correlated.
    pub vertical_bias_correlation_m: f64,
    /// Each point's own position error, per axis.
    pub point_sigma_m: f64,
}

impl Default for LandmarkAccuracy {
    /// Used when a log has no `landmarks.yaml`: a 1 px front end on a map of about 1:10,000
    /// accuracy (2 m shift, 3 m vertical bias over 500 m, 0.5 m per point).
    fn default() -> Self {
        Self {
            pixel_sigma_px: 1.0,
            horizontal_shift_sigma_m: 2.0,
            vertical_bias_sigma_m: 3.0,
            vertical_bias_correlation_m: 500.0,
            point_sigma_m: 0.5,
        }
    }
}
