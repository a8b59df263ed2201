//! The map's errors as consider states: a site-wide north/east shift of the orthoimagery, and
//! the elevation source's vertical bias with its north and east slopes. They are estimated
//! only through their effect on the other states (consider states: the filter carries their
//! covariance but never corrects them), so that every point of a frame shares one map error
//! instead of each point's being taken as independent.

use crate::LandmarkAccuracy;
use vanspr_ukf::{StateLayout, Ukf};

/// Where the map-offset states sit in the layout, and the map accuracy they model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MapStates {
    /// Index of the north shift (east follows).
    pub shift_index: usize,
    /// Index of the vertical bias (map minus true height) at the centroid of the frame's
    /// points; its north and east slopes (metres per metre) follow it.
    pub vertical_index: usize,
    /// The map's stated accuracy.
    pub accuracy: LandmarkAccuracy,
}

impl MapStates {
    /// The consider states' names, in layout order.
    pub const NAMES: [&'static str; 5] = [
        "map_shift_n [m]",
        "map_shift_e [m]",
        "map_vertical [m]",
        "map_slope_n [m m^-1]",
        "map_slope_e [m m^-1]",
    ];

    /// Append the map states to `layout` as its consider states, and give their priors (mean,
    /// sigma) in the same order: zero mean, the accuracy's sigmas, and slopes of the vertical
    /// sigma over its correlation length.
    pub fn add_to(layout: &mut StateLayout, accuracy: LandmarkAccuracy) -> (Self, Vec<(f64, f64)>) {
        layout.consider = Self::NAMES.iter().map(|n| n.to_string()).collect();
        let (h, v) = (
            accuracy.horizontal_shift_sigma_m.max(1e-3),
            accuracy.vertical_bias_sigma_m.max(1e-3),
        );
        let slope = v / accuracy.vertical_bias_correlation_m.max(1.0);
        let priors = vec![(0.0, h), (0.0, h), (0.0, v), (0.0, slope), (0.0, slope)];
        let states = Self {
            shift_index: layout.consider_index(),
            vertical_index: layout.consider_index() + 2,
            accuracy,
        };
        (states, priors)
    }

    /// After a propagation step of `dt_s`: the elevation source's vertical error is correlated
    /// over `vertical_bias_correlation_m` on the ground, so the bias the camera sees changes
    /// as its view moves, and the vertical state and its slopes decorrelate over the time the
    /// aircraft takes to cross one correlation length.
    pub fn decorrelate(&self, filter: &mut Ukf, dt_s: f64) {
        let accuracy = &self.accuracy;
        let ground_speed = filter.mean().nav.v_ned_mps.xy().norm().max(1.0);
        let tau_s = accuracy.vertical_bias_correlation_m / ground_speed;
        let slope_sigma =
            accuracy.vertical_bias_sigma_m / accuracy.vertical_bias_correlation_m.max(1.0);
        filter.decorrelate(
            self.vertical_index,
            accuracy.vertical_bias_sigma_m,
            tau_s,
            dt_s,
        );
        filter.decorrelate(self.vertical_index + 1, slope_sigma, tau_s, dt_s);
        filter.decorrelate(self.vertical_index + 2, slope_sigma, tau_s, dt_s);
    }
}
