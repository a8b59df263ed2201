//! The truth terrain's relief below the model's 30 m grid (the model's elevation is
//! the truth averaged to a 30 m grid, plus a correlated bias).
//!
//! A DEM post is an area average: a 30 m DEM keeps none of the mounds, ditches, berms and
//! gullies smaller than its cell. The truth terrain adds them back as a random field on a 10 m
//! lattice, high-passed by the field less its 30 m box average, so that averaging the truth
//! to 30 m gives back the model (bias aside) as closely as real ground gives back its DEM.
//!
//! Its statistics come from the only real bare-earth lidar the project has, the 2 m DTM of
//! Alexandria, Virginia (`tiles/va-lidar-dtm-2m/dtm.tif`, with its provenance), taken about a
//! bilinear interpolation of its own 30 m cell means (what a 30 m DEM would be): RMS 0.59 m,
//! correlation 0.48 at 10 m and 0.21 at 16 m, heavy tails (median |r| 0.31 RMS, 99th
//! percentile 3.9 RMS: mostly smooth ground with a few sharp features), and 30 m cell means of
//! 0.40 RMS. The field is Gaussian-smoothed noise (σ 12 m) under a log-normal envelope (log
//! sd 0.85, 60 m patches); with the same statistic it gives 0.59 m, 0.57, 0.15, 0.35, 3.8 and
//! 0.32. `tests/truth_frames.rs` measures both and checks that they agree. A 6 m lattice
//! matched as well and made a simulated run 28 % slower than the 10 m lattice.
//!
//! The thesis's sites are cleared ground: the relief is zero under an object and reaches its
//! full size `pad_ramp_m` beyond it (see `truth_world`).

use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::standard_normal;

/// How the truth's relief below the model's grid is drawn (frozen: [`SubGridRelief::measured`]).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct SubGridRelief {
    /// RMS of the relief, metres (0 switches it off). About a bilinear model built from the
    /// truth's own 30 m cell means, 0.66 m of relief leaves the lidar's 0.59 m.
    pub rms_m: f64,
    /// Sigma of the Gaussian that smooths the lattice's white noise, metres.
    pub smoothing_sigma_m: f64,
    /// Standard deviation of the log of the envelope that scales the relief.
    pub envelope_log_sd: f64,
    /// The envelope's lattice spacing, metres (its patches are about this size).
    pub envelope_cell_m: f64,
    /// The relief's lattice spacing, metres: the truth terrain's mesh spacing.
    pub lattice_m: f64,
    /// The model's grid, metres: the relief is high-passed by a box this wide.
    pub model_cell_m: f64,
    /// Distance beyond an object's footprint over which the relief rises from zero to full,
    /// metres.
    pub pad_ramp_m: f64,
}

impl SubGridRelief {
    /// The relief measured from the Virginia lidar DTM (module documentation).
    pub fn measured() -> Self {
        Self {
            rms_m: 0.66,
            smoothing_sigma_m: 12.0,
            envelope_log_sd: 0.85,
            envelope_cell_m: 60.0,
            lattice_m: 10.0,
            model_cell_m: 30.0,
            pad_ramp_m: 15.0,
        }
    }

    /// No relief: the truth terrain is the model's.
    pub fn none() -> Self {
        Self {
            rms_m: 0.0,
            ..Self::measured()
        }
    }
}

/// One draw of the relief over a rectangle: heights up (positive above the model), metres,
/// on a regular lattice; zero outside it.
#[derive(Clone, Debug, PartialEq)]
pub struct ReliefField {
    /// Local north of row 0, metres (rows run north).
    pub north0_m: f64,
    /// Local east of column 0, metres.
    pub east0_m: f64,
    /// Lattice spacing, metres.
    pub spacing_m: f64,
    /// Rows (north) and columns (east).
    pub shape: [usize; 2],
    /// Heights, row-major from (north0, east0).
    pub up_m: Vec<f32>,
}

/// Separable moving sum with clamped edges, along rows (`axis` 1) or columns (`axis` 0),
/// weights `kernel` centred on its middle element.
fn convolve(values: &[f64], shape: [usize; 2], axis: usize, kernel: &[f64]) -> Vec<f64> {
    let [rows, cols] = shape;
    let half = (kernel.len() / 2) as isize;
    let mut out = vec![0.0; values.len()];
    for r in 0..rows {
        for c in 0..cols {
            let mut sum = 0.0;
            for (k, w) in kernel.iter().enumerate() {
                let offset = k as isize - half;
                let (rr, cc) = if axis == 0 {
                    (
                        (r as isize + offset).clamp(0, rows as isize - 1) as usize,
                        c,
                    )
                } else {
                    (
                        r,
                        (c as isize + offset).clamp(0, cols as isize - 1) as usize,
                    )
                };
                sum += w * values[rr * cols + cc];
            }
            out[r * cols + c] = sum;
        }
    }
    out
}

fn convolve_2d(values: &[f64], shape: [usize; 2], kernel: &[f64]) -> Vec<f64> {
    convolve(&convolve(values, shape, 0, kernel), shape, 1, kernel)
}

/// Bilinear interpolation on a row-major lattice of `shape` whose node `i` is `value(i)`, at
/// fractional (row, col), clamped to the lattice.
fn bilinear(value: impl Fn(usize) -> f64, shape: [usize; 2], row: f64, col: f64) -> f64 {
    let [rows, cols] = shape;
    let (r0, c0) = (
        (row.floor().max(0.0) as usize).min(rows - 2),
        (col.floor().max(0.0) as usize).min(cols - 2),
    );
    let (fr, fc) = (
        (row - r0 as f64).clamp(0.0, 1.0),
        (col - c0 as f64).clamp(0.0, 1.0),
    );
    let at = |r: usize, c: usize| value(r * cols + c);
    (at(r0, c0) * (1.0 - fc) + at(r0, c0 + 1) * fc) * (1.0 - fr)
        + (at(r0 + 1, c0) * (1.0 - fc) + at(r0 + 1, c0 + 1) * fc) * fr
}

impl ReliefField {
    /// A draw over `extent_ne_m` ([min north, min east, max north, max east]) from `seed`.
    /// The lattice reaches a model cell beyond the extent on every side, so that the box
    /// averages near its edges see real neighbours.
    pub fn generate(spec: &SubGridRelief, extent_ne_m: [f64; 4], seed: u64) -> Self {
        let s = spec.lattice_m;
        let margin = 2.0 * spec.model_cell_m;
        let (north0_m, east0_m) = (extent_ne_m[0] - margin, extent_ne_m[1] - margin);
        let shape = [
            ((extent_ne_m[2] - extent_ne_m[0] + 2.0 * margin) / s).ceil() as usize + 1,
            ((extent_ne_m[3] - extent_ne_m[1] + 2.0 * margin) / s).ceil() as usize + 1,
        ];
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let nodes = shape[0] * shape[1];
        let white: Vec<f64> = (0..nodes).map(|_| standard_normal(&mut rng)).collect();
        let sigma = spec.smoothing_sigma_m / s;
        let radius = (3.0 * sigma).ceil() as isize;
        let gaussian: Vec<f64> = (-radius..=radius)
            .map(|k| (-0.5 * (k as f64 / sigma).powi(2)).exp())
            .collect();
        let smooth = convolve_2d(&white, shape, &gaussian);

        // The envelope: unit-variance noise on a coarse lattice, [1 2 1]-smoothed, sampled
        // bilinearly; log-normal so that smooth and rough patches alternate.
        let stride = spec.envelope_cell_m / s;
        let coarse_shape = [
            (shape[0] as f64 / stride).ceil() as usize + 2,
            (shape[1] as f64 / stride).ceil() as usize + 2,
        ];
        let coarse_white: Vec<f64> = (0..coarse_shape[0] * coarse_shape[1])
            .map(|_| standard_normal(&mut rng))
            .collect();
        // [1 2 1]/4 in each axis leaves a standard deviation of 6/16.
        let coarse = convolve_2d(&coarse_white, coarse_shape, &[0.25, 0.5, 0.25]);
        let mut field: Vec<f64> = (0..nodes)
            .map(|i| {
                let (r, c) = ((i / shape[1]) as f64, (i % shape[1]) as f64);
                let unit = bilinear(|i| coarse[i], coarse_shape, r / stride, c / stride) / 0.375;
                smooth[i] * (spec.envelope_log_sd * unit).exp()
            })
            .collect();

        // The field less its box average over one model cell.
        let width = ((spec.model_cell_m / s).round() as usize).max(1) | 1;
        let average = convolve_2d(&field, shape, &vec![1.0 / width as f64; width]);
        for (f, a) in field.iter_mut().zip(&average) {
            *f -= a;
        }
        // The RMS the renderer will draw: of the surface between the nodes, which is
        // smoother than the nodes themselves.
        let between = [0.25, 0.5, 0.75];
        let (mut sum_sq, mut samples) = (0.0, 0usize);
        for r in 0..shape[0] - 1 {
            for c in 0..shape[1] - 1 {
                for fr in between {
                    for fc in between {
                        let h = bilinear(|i| field[i], shape, r as f64 + fr, c as f64 + fc);
                        sum_sq += h * h;
                        samples += 1;
                    }
                }
            }
        }
        let rms = (sum_sq / samples.max(1) as f64).sqrt();
        let scale = if rms > 0.0 { spec.rms_m / rms } else { 0.0 };
        Self {
            north0_m,
            east0_m,
            spacing_m: s,
            shape,
            up_m: field.iter().map(|f| (f * scale) as f32).collect(),
        }
    }

    /// The largest relief anywhere on the lattice, metres.
    pub fn largest_m(&self) -> f64 {
        self.up_m.iter().fold(0.0f32, |m, h| m.max(h.abs())) as f64
    }

    /// The relief at local north/east, metres up: bilinear between lattice nodes, zero off
    /// the lattice.
    pub fn up_at(&self, north_m: f64, east_m: f64) -> f64 {
        let (row, col) = (
            (north_m - self.north0_m) / self.spacing_m,
            (east_m - self.east0_m) / self.spacing_m,
        );
        let [rows, cols] = self.shape;
        if rows < 2 || cols < 2 || row < 0.0 || col < 0.0 {
            return 0.0;
        }
        if row > (rows - 1) as f64 || col > (cols - 1) as f64 {
            return 0.0;
        }
        bilinear(|i| self.up_m[i] as f64, self.shape, row, col)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The relief's mean over aligned model cells, as a fraction of its RMS: what is left of
    /// the relief after averaging the truth to the model's grid. Without the high-pass the
    /// smoothed field would keep nearly all of its variance.
    #[test]
    fn the_relief_has_its_rms_and_averaging_to_the_models_cells_removes_most_of_its_variance() {
        let spec = SubGridRelief::measured();
        let field = ReliefField::generate(&spec, [0.0, 0.0, 2000.0, 2000.0], 7);
        let (mut sum_sq, mut cells, mut node_sq, mut nodes) = (0.0, 0, 0.0, 0);
        let per_cell = (spec.model_cell_m / spec.lattice_m) as usize;
        let mut north = 60.0;
        while north + spec.model_cell_m <= 1940.0 {
            let mut east = 60.0;
            while east + spec.model_cell_m <= 1940.0 {
                // The cell's mean by its 2 m samples (not the lattice's own nodes).
                let mut sum = 0.0;
                for i in 0..15 {
                    for j in 0..15 {
                        let h =
                            field.up_at(north + 1.0 + 2.0 * i as f64, east + 1.0 + 2.0 * j as f64);
                        sum += h;
                        node_sq += h * h;
                        nodes += 1;
                    }
                }
                let mean = sum / 225.0;
                sum_sq += mean * mean;
                cells += 1;
                east += spec.model_cell_m;
            }
            north += spec.model_cell_m;
        }
        let (cell_rms, rms) = (
            (sum_sq / cells as f64).sqrt(),
            (node_sq / nodes as f64).sqrt(),
        );
        eprintln!("{cells} cells of {per_cell} x {per_cell} nodes: cell-mean RMS {cell_rms:.3} m, relief RMS {rms:.3} m");
        assert!((rms - spec.rms_m).abs() < 0.1 * spec.rms_m, "RMS {rms}");
        assert!(
            cell_rms.powi(2) < 0.4 * rms.powi(2),
            "cell means {cell_rms} m against {rms} m"
        );
    }

    #[test]
    fn the_same_seed_draws_the_same_relief_and_none_is_flat() {
        let extent = [0.0, 0.0, 300.0, 300.0];
        let a = ReliefField::generate(&SubGridRelief::measured(), extent, 3);
        assert_eq!(
            a,
            ReliefField::generate(&SubGridRelief::measured(), extent, 3)
        );
        assert_ne!(
            a,
            ReliefField::generate(&SubGridRelief::measured(), extent, 4)
        );
        let none = ReliefField::generate(&SubGridRelief::none(), extent, 3);
        assert!(none.up_m.iter().all(|h| *h == 0.0));
        assert_eq!(a.up_at(-1000.0, 10.0), 0.0, "zero off the lattice");
    }
}
