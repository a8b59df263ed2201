//! Why a filter cannot start.

/// Why a filter cannot start from the given estimate.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum UkfError {
    /// The covariance or the augmented states do not fit the layout.
    #[error("covariance is {covariance_shape:?} and extra state {extra_len} long; the layout needs {dim}x{dim} and {layout_extra_len}")]
    Shape {
        /// Rows and columns of the covariance given.
        covariance_shape: (usize, usize),
        /// Length of the augmented states given.
        extra_len: usize,
        /// The layout's error-state dimension.
        dim: usize,
        /// The layout's number of augmented states.
        layout_extra_len: usize,
    },
    /// The covariance holds NaN or infinite values.
    #[error("initial covariance holds NaN or infinite values")]
    NonFiniteCovariance,
    /// The consider states and their priors differ in number.
    #[error("{states} consider states but {priors} priors")]
    ConsiderPriors {
        /// Consider states in the layout.
        states: usize,
        /// Priors given for them.
        priors: usize,
    },
    /// The layout carries a barometer bias but no prior was found for it.
    #[error("the layout carries a barometer bias but no prior was given for it")]
    BaroPrior,
    /// A prior sigma is negative, NaN or infinite.
    #[error(
        "prior sigma of state {index} is {sigma}; prior sigmas must be finite and non-negative"
    )]
    PriorSigma {
        /// The state's index in the layout.
        index: usize,
        /// The sigma given.
        sigma: f64,
    },
}
