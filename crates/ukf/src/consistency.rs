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

#[cfg(test)]
mod tests {
    use super::*;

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
