//! The handoff at release, drawn with honest errors.

use nalgebra::{UnitQuaternion, Vector3};
use rand_chacha::ChaCha8Rng;
use vanspr_geodesy::LocalTangentFrame;
use vanspr_inertial::attitude::{quat_from_rpy, rpy_deg_from_quat};
use vanspr_runlog::{Handoff, TruthSample};

/// 1-sigma errors of the handoff. The defaults are a tactical-grade transfer alignment from a
/// carrier aircraft with GPS: 3 m horizontal and 5 m vertical position, 0.1 m/s velocity,
/// 0.03 deg tilt and 0.1 deg heading.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HandoffSigmas {
    /// North, east, down, metres.
    pub pos_ned_m: [f64; 3],
    /// North, east, down, m/s.
    pub vel_ned_mps: [f64; 3],
    /// Tilt about north and east, heading about down, degrees.
    pub att_ned_deg: [f64; 3],
}

impl Default for HandoffSigmas {
    fn default() -> Self {
        Self {
            pos_ned_m: [3.0, 3.0, 5.0],
            vel_ned_mps: [0.1, 0.1, 0.1],
            att_ned_deg: [0.03, 0.03, 0.1],
        }
    }
}

/// The handoff for a true state: the truth plus errors drawn from `sigmas`, with those sigmas.
/// The attitude error ψ follows the convention C_true = Exp(ψ) C_handoff.
pub fn draw_handoff(truth: &TruthSample, sigmas: &HandoffSigmas, rng: &mut ChaCha8Rng) -> Handoff {
    let mut draw = |s: [f64; 3]| Vector3::from_fn(|i, _| s[i] * crate::standard_normal(rng));
    let dp = draw(sigmas.pos_ned_m);
    let dv = draw(sigmas.vel_ned_mps);
    let psi = draw(sigmas.att_ned_deg).map(f64::to_radians);
    let frame = LocalTangentFrame::new(vanspr_geodesy::Geodetic::from_degrees(
        truth.lat_deg,
        truth.lon_deg,
        truth.h_m,
    ));
    // The handoff is off by -δp from the truth: error = true - handoff.
    let pos = frame.geodetic_of(&-dp);
    let r = truth.rpy_deg.map(f64::to_radians);
    let q_true = quat_from_rpy(r.x, r.y, r.z);
    let q_handoff = UnitQuaternion::from_scaled_axis(-psi) * q_true;
    let rpy = rpy_deg_from_quat(&q_handoff);
    let v = truth.v_ned_mps - dv;
    Handoff {
        timestamp_ns: truth.t_ns,
        lat_deg: pos.lat_deg(),
        lon_deg: pos.lon_deg(),
        h_m: pos.h_m,
        vel_ned_mps: [v.x, v.y, v.z],
        rpy_deg: [rpy.x, rpy.y, rpy.z],
        sigma_pos_ned_m: sigmas.pos_ned_m,
        sigma_vel_ned_mps: sigmas.vel_ned_mps,
        sigma_rpy_deg: sigmas.att_ned_deg,
    }
}
