//! Why an update cannot be made or set up.

/// Why an update cannot be made or set up.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum UpdaterError {
    /// The tight update was given a layout without the camera's states.
    #[error("the tight update needs the time-offset and mount-rotation states")]
    MissingCameraStates,
    /// The grid's centre render matched too little to score the grid.
    #[error("the render at the mean had too few matches")]
    CentreStarved,
    /// Too few matches for the thesis's SIFT weight (table 3.2).
    #[error("{matches} matches: table 3.2 gives no update")]
    TooFewForTable32 {
        /// The best cell's matches.
        matches: usize,
    },
}
