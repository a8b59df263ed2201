//! The thesis's grid measurement (3.2.8.2-3.2.8.6), for reproduction and comparison: nine
//! renders at the mean position and at plus and minus one sigma in north and east (with the
//! four corners, figure 3.2), scored by the mean pixel shift of their SIFT matches against the
//! frame, refined by the shift ratio into a horizontal position measurement. No altitude.
//!
//! Conventions: grid cell (ε_n, ε_e) is a render at the prior mean displaced by
//! (ε_n σ_n, ε_e σ_e) metres north and east; a pixel shift is synthetic minus real (3.61),
//! image x to the right and y down. The thesis's "x, y" of the n' frame are north and east.

use nalgebra::{Matrix2, Vector2};

use crate::UpdaterError;

/// The grid's cells, the centre first (the thesis's image 1), then the four sigma points,
/// then the four pseudo-sigma corners.
pub const GRID_CELLS: [[i8; 2]; 9] = [
    [0, 0],
    [1, 0],
    [-1, 0],
    [0, 1],
    [0, -1],
    [1, 1],
    [1, -1],
    [-1, 1],
    [-1, -1],
];

/// What one render of the grid gave: its mean pixel shift against the frame and from how
/// many matches; None where it had too few (the thesis ignored those).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CellShift {
    /// (ΔX, ΔY): the mean of synthetic minus real pixel positions, pixels.
    pub mean_shift_px: Vector2<f64>,
    /// Matches averaged.
    pub matches: usize,
}

/// The measurement noise of the grid update.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum GridNoise {
    /// A constant sigma per axis, metres (the thesis's final choice: 20 m, eq 3.83).
    Constant(f64),
    /// The thesis's empirical formula, eqs 3.74-3.82.
    Empirical,
}

/// The grid update's measurement.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridMeasurement {
    /// Where the frame says the aircraft is, relative to the prior mean: north, east metres
    /// (δp of 3.70, so that z = r + δp).
    pub offset_ne_m: Vector2<f64>,
    /// Its noise covariance, m².
    pub r_m2: Matrix2<f64>,
    /// The best-scoring cell (index into [`GRID_CELLS`]).
    pub best: usize,
    /// The distance ratio ζ of 3.69 (0 when the centre scored best).
    pub ratio: f64,
}

/// Mean pixel shift of matched pairs, synthetic minus real (3.61, 3.62).
pub fn mean_pixel_shift(synthetic_px: &[Vector2<f64>], real_px: &[Vector2<f64>]) -> Vector2<f64> {
    let n = synthetic_px.len().min(real_px.len()).max(1) as f64;
    synthetic_px
        .iter()
        .zip(real_px)
        .map(|(s, r)| s - r)
        .sum::<Vector2<f64>>()
        / n
}

/// SIFT weight score of table 3.2 from the number of (windowed) matches; 0 means no update.
pub fn sift_weight(matches: usize) -> u8 {
    match matches {
        m if m > 149 => 3,
        m if m > 49 => 2,
        m if m > 9 => 1,
        _ => 0,
    }
}

/// The largest distance ratio taken: a best cell whose shift barely differs from the
/// centre's would otherwise extrapolate without bound (the thesis does not say; three sigma
/// is the edge of what the grid's prior allows).
pub const MAX_RATIO: f64 = 3.0;

/// The thesis's measurement from the nine cells (None where a render had too few matches),
/// the prior's one-sigma north and east, and the noise model.
pub fn grid_measurement(
    cells: &[Option<CellShift>; 9],
    sigma_ne_m: Vector2<f64>,
    noise: GridNoise,
) -> Result<GridMeasurement, UpdaterError> {
    let Some(centre) = cells[0] else {
        return Err(UpdaterError::CentreStarved);
    };
    // 3.63-3.64: the lowest score (shift magnitude) is the closest match.
    let (best, best_shift) = cells
        .iter()
        .enumerate()
        .filter_map(|(j, c)| c.map(|c| (j, c)))
        .min_by(|a, b| {
            a.1.mean_shift_px
                .norm()
                .total_cmp(&b.1.mean_shift_px.norm())
        })
        .unwrap_or((0, centre));
    // 3.66-3.70: along the best cell's dominant shift direction, how far from the centre the
    // zero shift lies, in units of the distance from the centre to the best cell.
    let ratio = if best == 0 {
        0.0
    } else {
        let axis = if best_shift.mean_shift_px.x.abs() > best_shift.mean_shift_px.y.abs() {
            0
        } else {
            1
        };
        let d0 = centre.mean_shift_px[axis];
        let d_sigma = centre.mean_shift_px[axis] - best_shift.mean_shift_px[axis];
        if d_sigma.abs() < 1e-9 {
            MAX_RATIO
        } else {
            (d0 / d_sigma).abs().min(MAX_RATIO)
        }
    };
    let [e_n, e_e] = GRID_CELLS[best];
    let offset_ne_m = Vector2::new(
        e_n as f64 * sigma_ne_m.x * ratio,
        e_e as f64 * sigma_ne_m.y * ratio,
    );
    let sigma = match noise {
        GridNoise::Constant(s) => Vector2::new(s, s),
        GridNoise::Empirical => empirical_sigma(cells, best_shift.matches)?,
    };
    Ok(GridMeasurement {
        offset_ne_m,
        r_m2: Matrix2::from_diagonal(&sigma.component_mul(&sigma)),
        best,
        ratio,
    })
}

/// The empirical sigmas of 3.74-3.81, metres: pixel spread μ between the grid's rows (x) or
/// columns (y), the average shift η over the nine images, and the SIFT weight. The thesis
/// takes minima and means of signed shifts; magnitudes are used here, since a signed mean
/// can make a sigma negative. A spread under one pixel is taken as one pixel.
fn empirical_sigma(
    cells: &[Option<CellShift>; 9],
    best_matches: usize,
) -> Result<Vector2<f64>, UpdaterError> {
    let weight = sift_weight(best_matches);
    if weight == 0 {
        return Err(UpdaterError::TooFewForTable32 {
            matches: best_matches,
        });
    }
    let valid: Vec<([i8; 2], Vector2<f64>)> = GRID_CELLS
        .iter()
        .zip(cells)
        .filter_map(|(e, c)| c.map(|c| (*e, c.mean_shift_px.abs())))
        .collect();
    let spread = |axis: usize| {
        let minima: Vec<f64> = [-1i8, 0, 1]
            .iter()
            .filter_map(|line| {
                valid
                    .iter()
                    .filter(|(e, _)| e[axis] == *line)
                    .map(|(_, s)| s[axis])
                    .reduce(f64::min)
            })
            .collect();
        let hi = minima.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let lo = minima.iter().copied().fold(f64::INFINITY, f64::min);
        (hi - lo).max(1.0)
    };
    let eta = |axis: usize| valid.iter().map(|(_, s)| s[axis]).sum::<f64>() / valid.len() as f64;
    let sigma = |axis: usize| {
        0.15 * (100.0 / spread(axis)) + 0.7 * (eta(axis) / 2.0) + 0.15 * (20.0 / weight as f64)
    };
    Ok(Vector2::new(sigma(0), sigma(1)))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A linear image model: a displacement (n, e) of the render moves every feature by
    /// J (n, e) pixels, and the real frame sits at the true displacement.
    fn cells_for(
        truth_ne_m: Vector2<f64>,
        sigma: Vector2<f64>,
        j: Matrix2<f64>,
    ) -> [Option<CellShift>; 9] {
        GRID_CELLS.map(|[n, e]| {
            let at = Vector2::new(n as f64 * sigma.x, e as f64 * sigma.y);
            Some(CellShift {
                mean_shift_px: j * (at - truth_ne_m),
                matches: 120,
            })
        })
    }

    #[test]
    fn the_shift_ratio_finds_the_zero_shift_along_the_best_sigma_point() {
        // Figure 3.5's example: centre shift 15 px, best (north) sigma point 5 px, so the zero
        // lies 1.5 sigma north. North moves features along image x only here.
        let sigma = Vector2::new(10.0, 10.0);
        let j = Matrix2::new(-1.0, 0.0, 0.0, -0.2);
        let cells = cells_for(Vector2::new(15.0, 0.0), sigma, j);
        let m = grid_measurement(&cells, sigma, GridNoise::Constant(20.0)).expect("measurement");
        assert_eq!(GRID_CELLS[m.best], [1, 0]);
        assert!((m.ratio - 1.5).abs() < 1e-12, "{}", m.ratio);
        assert!((m.offset_ne_m - Vector2::new(15.0, 0.0)).norm() < 1e-9);
        assert_eq!(m.r_m2, Matrix2::new(400.0, 0.0, 0.0, 400.0));
    }

    #[test]
    fn the_centre_scoring_best_measures_the_prior_mean_and_a_missing_centre_gives_no_update() {
        let sigma = Vector2::new(8.0, 12.0);
        let j = Matrix2::new(-0.8, 0.3, 0.2, -0.9);
        let cells = cells_for(Vector2::new(1.0, -2.0), sigma, j);
        let m = grid_measurement(&cells, sigma, GridNoise::Constant(20.0)).expect("measurement");
        assert_eq!(m.best, 0);
        assert_eq!(m.offset_ne_m, Vector2::zeros());
        let mut no_centre = cells;
        no_centre[0] = None;
        assert!(grid_measurement(&no_centre, sigma, GridNoise::Constant(20.0)).is_err());
    }

    #[test]
    fn a_diagonal_error_picks_a_corner_and_the_ratio_is_capped() {
        let sigma = Vector2::new(10.0, 10.0);
        let j = Matrix2::new(-1.0, 0.0, 0.0, -1.0);
        let cells = cells_for(Vector2::new(-9.0, 11.0), sigma, j);
        let m = grid_measurement(&cells, sigma, GridNoise::Constant(20.0)).expect("measurement");
        assert_eq!(GRID_CELLS[m.best], [-1, 1]);
        assert!(m.offset_ne_m.x < 0.0 && m.offset_ne_m.y > 0.0);
        // A best cell whose shift barely differs from the centre's would extrapolate far.
        let mut near = [None; 9];
        near[0] = Some(CellShift {
            mean_shift_px: Vector2::new(0.5, 0.2),
            matches: 120,
        });
        near[1] = Some(CellShift {
            mean_shift_px: Vector2::new(0.45, 0.1),
            matches: 120,
        });
        let m = grid_measurement(&near, sigma, GridNoise::Constant(20.0)).expect("measurement");
        assert_eq!((m.best, m.ratio), (1, MAX_RATIO));
        assert!((m.offset_ne_m - Vector2::new(30.0, 0.0)).norm() < 1e-9);
    }

    #[test]
    fn the_empirical_noise_follows_eqs_3_80_and_3_81() {
        let sigma = Vector2::new(10.0, 10.0);
        let j = Matrix2::new(-2.0, 0.0, 0.0, -1.0);
        let cells = cells_for(Vector2::new(3.0, 4.0), sigma, j);
        let m = grid_measurement(&cells, sigma, GridNoise::Empirical).expect("measurement");
        // Row minima of |ΔX| = 2|10 n - 3| over n = -1, 0, 1 (the column minimum does not
        // depend on e): 26, 6, 14, so μ_x = 20; η_x = (26 + 6 + 14) / 3; W = 2 (120 matches).
        let eta_x = (26.0 + 6.0 + 14.0) / 3.0;
        let expected_x = 0.15 * 100.0 / 20.0 + 0.7 * eta_x / 2.0 + 0.15 * 20.0 / 2.0;
        assert!((m.r_m2[(0, 0)].sqrt() - expected_x).abs() < 1e-9);
        assert_eq!(sift_weight(150), 3);
        assert_eq!(sift_weight(50), 2);
        assert_eq!(sift_weight(10), 1);
        assert_eq!(sift_weight(9), 0);
    }
}
