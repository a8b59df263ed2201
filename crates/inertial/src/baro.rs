//! A third-order baro-damped vertical channel.
//!
//! Free inertial height diverges with a time constant of about sqrt(R / 2g), 10 minutes. A
//! barometric altitude stabilizes it through three gains on the height difference: height,
//! vertical velocity, and an integrated vertical-acceleration correction (Widnall and Sinha,
//! "Optimizing the gains of the baro-inertial vertical channel", 1980), placed as a triple pole
//! at -1/τ.

use crate::strapdown::NavState;

/// State and gains of the baro loop.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BaroLoop {
    k1: f64,
    k2: f64,
    k3: f64,
    accel_correction_mps2: f64,
}

impl BaroLoop {
    /// A loop whose error poles all sit at -1/`time_constant_s`.
    pub fn new(time_constant_s: f64) -> Self {
        let tau = time_constant_s;
        Self {
            k1: 3.0 / tau,
            k2: 3.0 / (tau * tau),
            k3: 1.0 / (tau * tau * tau),
            accel_correction_mps2: 0.0,
        }
    }

    /// Correct `state`'s height and vertical velocity after a step of `dt_s` towards the
    /// barometric height `baro_h_m` (same datum as the state's height).
    pub fn correct(&mut self, state: &mut NavState, baro_h_m: f64, dt_s: f64) {
        let excess_m = state.pos.h_m - baro_h_m;
        self.accel_correction_mps2 += self.k3 * excess_m * dt_s;
        state.pos.h_m -= self.k1 * excess_m * dt_s;
        // Down velocity grows when the INS is too high.
        state.v_ned_mps.z += (self.k2 * excess_m + self.accel_correction_mps2) * dt_s;
    }
}
