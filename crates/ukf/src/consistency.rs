//! Consistency statistics: NEES, and the chi-square bounds they are judged by.

use nalgebra::{DMatrix, DVector};
use statrs::distribution::{ChiSquared, ContinuousCDF};

/// The `p` quantile of the chi-square distribution with `dof` degrees of freedom.
pub fn chi_square_quantile(p: f64, dof: f64) -> f64 {
    ChiSquared::new(dof)
        .map(|d| d.inverse_cdf(p))
        .unwrap_or(f64::NAN)
}

/// Normalized estimation error squared e^T P^-1 e; None when P is not positive definite.
pub fn nees(error: &DVector<f64>, cov: &DMatrix<f64>) -> Option<f64> {
    let chol = cov.clone().cholesky()?;
    Some(error.dot(&chol.solve(error)))
}

/// The two-sided 95 % band of the average NEES over `runs` runs of a `dim`-state filter:
/// runs x ANEES is chi-square with runs x dim degrees of freedom.
pub fn anees_band_95(dim: usize, runs: usize) -> (f64, f64) {
    let dof = (dim * runs) as f64;
    (
        chi_square_quantile(0.025, dof) / runs as f64,
        chi_square_quantile(0.975, dof) / runs as f64,
    )
}

/// The average NEES over Monte Carlo runs at each epoch that every run reaches, judged
/// against its 95 % band.
#[derive(Clone, Debug, PartialEq)]
pub struct AneesOverRuns {
    /// ANEES at each common epoch.
    pub values: Vec<f64>,
    /// Its 95 % band (`anees_band_95`).
    pub band: (f64, f64),
    /// Of the epochs, the share whose ANEES lies inside the band.
    pub fraction_in_band: f64,
    /// States per NEES (the first run's first epoch's).
    pub dim: usize,
    /// How many runs were averaged.
    pub runs: usize,
}

/// ANEES over `runs`, each a series of (NEES, states) per epoch; None without a common epoch.
pub fn anees_over_runs(runs: &[Vec<(f64, usize)>]) -> Option<AneesOverRuns> {
    let epochs = runs.iter().map(Vec::len).min().filter(|&e| e > 0)?;
    let dim = runs[0][0].1;
    let band = anees_band_95(dim, runs.len());
    let values: Vec<f64> = (0..epochs)
        .map(|k| runs.iter().map(|r| r[k].0).sum::<f64>() / runs.len() as f64)
        .collect();
    let inside = values
        .iter()
        .filter(|a| (band.0..=band.1).contains(*a))
        .count();
    Some(AneesOverRuns {
        fraction_in_band: inside as f64 / epochs as f64,
        values,
        band,
        dim,
        runs: runs.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn anees_averages_the_runs_over_their_common_epochs() {
        let runs = vec![
            vec![(2.0, 3), (4.0, 3), (9.0, 3)],
            vec![(4.0, 3), (60.0, 3)],
        ];
        let a = anees_over_runs(&runs).expect("two common epochs");
        assert_eq!(a.values, [3.0, 32.0]);
        assert_eq!(a.band, anees_band_95(3, 2));
        // 3 is inside [0.61, 7.2] for 6 degrees of freedom over 2 runs; 32 is not.
        assert_eq!(a.fraction_in_band, 0.5);
        assert!(anees_over_runs(&[vec![], vec![(1.0, 3)]]).is_none());
    }

    #[test]
    fn quantiles_match_the_tables() {
        // Abramowitz and Stegun table 26.8.
        assert!((chi_square_quantile(0.95, 2.0) - 5.991).abs() < 1e-3);
        assert!((chi_square_quantile(0.975, 10.0) - 20.483).abs() < 1e-3);
        assert!((chi_square_quantile(0.025, 10.0) - 3.247).abs() < 1e-3);
        assert!((chi_square_quantile(0.99, 1.0) - 6.635).abs() < 1e-3);
    }

    #[test]
    fn anees_band_is_the_normal_approximation_for_many_degrees_of_freedom() {
        // 750 dof: 750 +- 1.96 sqrt(1500), over 50 runs is 15 +- 1.52.
        let (lo, hi) = anees_band_95(15, 50);
        assert!(
            (lo - 13.48).abs() < 0.05 && (hi - 16.52).abs() < 0.05,
            "{lo} {hi}"
        );
        let (lo100, hi100) = anees_band_95(15, 100);
        assert!(hi100 - lo100 < hi - lo);
    }
}
