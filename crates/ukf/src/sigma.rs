//! Sigma-point weights and the matrix square root.

use nalgebra::DMatrix;

/// The scaled unscented transform's parameters (Julier 2002; thesis 2.70-2.73).
///
/// λ = α² (n + κ) − n; points at ± sqrt(n + λ) columns of the covariance's square root.
/// The defaults α = 1, κ = 0 (so λ = 0) put the points at ± sqrt(n) sigma with no negative
/// weight, as the thesis's 3.2.3 chose; β = 2 is optimal for Gaussian priors.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct SigmaWeights {
    /// Spread.
    pub alpha: f64,
    /// Prior-distribution term of the central covariance weight.
    pub beta: f64,
    /// Secondary scaling.
    pub kappa: f64,
}

impl Default for SigmaWeights {
    fn default() -> Self {
        Self {
            alpha: 1.0,
            beta: 2.0,
            kappa: 0.0,
        }
    }
}

impl SigmaWeights {
    /// sqrt(n + λ): the scale of the square-root columns.
    pub fn spread(&self, n: usize) -> f64 {
        (self.alpha * self.alpha * (n as f64 + self.kappa)).sqrt()
    }

    /// (mean weights, covariance weights) for the 2n + 1 points: centre first, then +i, −i.
    pub fn weights(&self, n: usize) -> (Vec<f64>, Vec<f64>) {
        let c = self.alpha * self.alpha * (n as f64 + self.kappa);
        let lambda = c - n as f64;
        let mut wm = vec![1.0 / (2.0 * c); 2 * n + 1];
        let mut wc = wm.clone();
        wm[0] = lambda / c;
        wc[0] = lambda / c + 1.0 - self.alpha * self.alpha + self.beta;
        (wm, wc)
    }
}

/// Lower Cholesky factor L (P = L L^T) of a covariance, and whether the fallback was needed.
///
/// The covariance is symmetrized first. If it is not numerically positive definite (round-off
/// after many updates, or a state that became exactly determined), the fallback clamps its
/// eigenvalues to at least 1e-12 of the largest (and 1e-30 absolute) and factors the repaired
/// matrix; the caller counts the event and reports it.
pub fn robust_cholesky(p: &DMatrix<f64>) -> (DMatrix<f64>, bool) {
    let sym = (p + p.transpose()) * 0.5;
    if let Some(chol) = sym.clone().cholesky() {
        return (chol.l(), false);
    }
    let eigen = sym.symmetric_eigen();
    let largest = eigen.eigenvalues.iter().fold(0.0f64, |m, v| m.max(*v));
    let floor = (largest * 1e-12).max(1e-30);
    let clamped = eigen.eigenvalues.map(|v| v.max(floor));
    let repaired =
        &eigen.eigenvectors * DMatrix::from_diagonal(&clamped) * eigen.eigenvectors.transpose();
    let repaired = (&repaired + repaired.transpose()) * 0.5;
    let l = repaired
        .clone()
        .cholesky()
        .map(|c| c.l())
        .unwrap_or_else(|| DMatrix::from_diagonal(&clamped.map(f64::sqrt)));
    (l, true)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_weights_are_non_negative_and_sum_to_one() {
        let (wm, wc) = SigmaWeights::default().weights(15);
        assert!(wm.iter().chain(&wc).all(|w| *w >= 0.0));
        assert!((wm.iter().sum::<f64>() - 1.0).abs() < 1e-15);
        assert_eq!(wc[0], 2.0);
        assert!((SigmaWeights::default().spread(15) - 15f64.sqrt()).abs() < 1e-15);
    }

    #[test]
    fn the_unscented_transform_is_exact_for_a_linear_map() {
        let p = DMatrix::from_row_slice(2, 2, &[4.0, 1.0, 1.0, 2.0]);
        let (l, fallback) = robust_cholesky(&p);
        assert!(!fallback);
        let w = SigmaWeights {
            alpha: 0.5,
            beta: 2.0,
            kappa: 1.0,
        };
        let (wm, wc) = w.weights(2);
        let s = w.spread(2);
        let mut points = vec![nalgebra::DVector::zeros(2)];
        for i in 0..2 {
            points.push(l.column(i) * s);
            points.push(-l.column(i) * s);
        }
        let a = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, -1.0, 0.5]);
        let mapped: Vec<_> = points.iter().map(|x| &a * x).collect();
        let mean: nalgebra::DVector<f64> = mapped.iter().zip(&wm).map(|(y, w)| y * *w).sum();
        // The centre's covariance weight only multiplies a zero deviation here.
        let cov: DMatrix<f64> = mapped
            .iter()
            .zip(&wc)
            .map(|(y, w)| (y - &mean) * (y - &mean).transpose() * *w)
            .sum();
        assert!(mean.norm() < 1e-14);
        assert!((cov - &a * &p * a.transpose()).norm() < 1e-12);
    }

    #[test]
    fn an_indefinite_covariance_is_repaired_not_fatal() {
        let p = DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 1.0, 1.0 - 1e-9]);
        let (l, fallback) = robust_cholesky(&p);
        assert!(fallback);
        assert!((&l * l.transpose() - &p).norm() < 1e-6);
    }
}
