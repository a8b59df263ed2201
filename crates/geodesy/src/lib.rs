//! WGS-84 geodesy: the leaf crate every other VANSPR stage stands on.
//!
//! - [`Geodetic`]: latitude, longitude (radians) and WGS-84 ellipsoidal height (metres), with
//!   exact conversion to and from ECEF ([`Geodetic::to_ecef`], [`Geodetic::from_ecef`]).
//! - [`rot_ecef_to_ned`] and [`LocalTangentFrame`]: the local North-East-Down frame at a point.
//! - [`meridian_radius_m`], [`prime_vertical_radius_m`]: radii of curvature.
//! - [`normal_gravity_mps2`], [`gravity_ned_mps2`]: Somigliana normal gravity with the WGS-84
//!   height correction.
//! - [`earth_rate_ned_radps`], [`transport_rate_ned_radps`]: the rotation rates a local-level
//!   mechanization compensates.
//! - [`geodesic_inverse`]: distance and azimuths on the ellipsoid (Karney 2013, through
//!   geographiclib-rs, the reference implementation's own Rust port).
//! - [`GeoidGrid`]: geoid heights above the ellipsoid from PROJ's grids (EGM96, EGM2008).
//!
//! Conventions (frames, units, heights) are stated once in `docs/conventions.md`.
#![deny(missing_docs)]

mod ellipsoid;
mod frames;
mod geoid;
mod gravity;

pub use ellipsoid::{
    meridian_radius_m, prime_vertical_radius_m, Geodetic, EARTH_RATE_RADPS, WGS84_A_M, WGS84_B_M,
    WGS84_E2, WGS84_F, WGS84_GM_M3PS2,
};
pub use frames::{
    earth_rate_ned_radps, geodesic_inverse, rot_ecef_to_ned, transport_rate_ned_radps,
    GeodesicInverse, LocalTangentFrame,
};
pub use geoid::{GeoidError, GeoidGrid, EGM2008_GRID, EGM96_GRID};
pub use gravity::{gravity_ned_mps2, normal_gravity_mps2};
