//! The handoff: the navigation state the filter starts from, as a plain type (the run-log
//! crate reads it from `run.toml`).

use serde::{Deserialize, Serialize};

/// The navigation state handed to the filter at release, with the honest sigmas of its error.
///
/// # Units
/// Suffixes: degrees, metres (WGS-84 ellipsoidal height), m/s, nanoseconds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Handoff {
    /// Time of the handoff; the first IMU interval begins here.
    pub timestamp_ns: i64,
    /// Geodetic latitude.
    pub lat_deg: f64,
    /// Longitude.
    pub lon_deg: f64,
    /// WGS-84 ellipsoidal height.
    pub h_m: f64,
    /// Velocity of the body in NED.
    pub vel_ned_mps: [f64; 3],
    /// Roll, pitch, yaw of the body with respect to NED (yaw-pitch-roll order).
    pub rpy_deg: [f64; 3],
    /// 1-sigma position error, north east down.
    pub sigma_pos_ned_m: [f64; 3],
    /// 1-sigma velocity error, north east down.
    pub sigma_vel_ned_mps: [f64; 3],
    /// 1-sigma attitude error: tilt about north and east, heading about down.
    pub sigma_rpy_deg: [f64; 3],
}
