//! One step of the local-level (NED, latitude-longitude-height) strapdown mechanization.
//!
//! Attitude: C_b^n(k) = Exp(-ζ) C_b^n(k-1) Exp(Δθ + coning), where ζ = (ω_ie^n + ω_en^n) Δt is
//! the turn of the NED frame over the interval. Velocity: Δv in the body frame gets the
//! rotation and sculling corrections, is resolved in the mid-interval NED frame, and gravity
//! and Coriolis are added at the mid-interval state. Position integrates the trapezoidal
//! velocity over mid-interval radii of curvature. Every mid-interval quantity comes from a
//! predictor pass, so the step is second-order accurate (Savage, Strapdown Analytics, ch. 7;
//! thesis 3.2.5 with ERRATA's WGS-84 repairs). Coning and sculling use the previous interval's
//! increments (the two-sample algorithms for increments from consecutive rows).

use nalgebra::{UnitQuaternion, Vector3};
use vanspr_geodesy::{
    earth_rate_ned_radps, gravity_ned_mps2, meridian_radius_m, prime_vertical_radius_m,
    transport_rate_ned_radps, Geodetic,
};

/// The navigation solution at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NavState {
    /// Time of validity, ns.
    pub t_ns: i64,
    /// Position of the body origin, WGS-84.
    pub pos: Geodetic,
    /// Velocity with respect to the Earth, resolved in NED, m/s.
    pub v_ned_mps: Vector3<f64>,
    /// Attitude: body to NED.
    pub q_b_to_n: UnitQuaternion<f64>,
}

/// Compensated inertial increments over one interval, in the body frame.
///
/// # Units
/// `dtheta_rad`: the integral of ω_ib^b, radians; `dv_mps`: the integral of the specific
/// force at the body origin, m/s; `dt_s` seconds; `t_ns` the end of the interval.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImuIncrement {
    /// End of the interval.
    pub t_ns: i64,
    /// Length of the interval.
    pub dt_s: f64,
    /// Angle increment.
    pub dtheta_rad: Vector3<f64>,
    /// Velocity increment.
    pub dv_mps: Vector3<f64>,
}

/// Advance `state` over the interval of `current`. `previous` is the increment just before it
/// (None at the start of a run), used by the coning and sculling corrections.
pub fn propagate(
    state: &NavState,
    previous: Option<&ImuIncrement>,
    current: &ImuIncrement,
) -> NavState {
    let dt = current.dt_s;
    let (dth, dv) = (current.dtheta_rad, current.dv_mps);
    let (coning, sculling) = match previous {
        Some(p) => (
            p.dtheta_rad.cross(&dth) / 12.0,
            (p.dtheta_rad.cross(&dv) + p.dv_mps.cross(&dth)) / 12.0,
        ),
        None => (Vector3::zeros(), Vector3::zeros()),
    };
    let dv_b = dv + 0.5 * dth.cross(&dv) + sculling;
    let dv_n_start = state.q_b_to_n * dv_b;

    let (lat0, lon0, h0, v0) = (
        state.pos.lat_rad,
        state.pos.lon_rad,
        state.pos.h_m,
        state.v_ned_mps,
    );
    let (mut lat1, mut lon1, mut h1, mut v1) = (lat0, lon0, h0, v0);
    let mut zeta = Vector3::zeros();
    // Pass 1 predicts the end state from start-of-interval rates; pass 2 redoes it with
    // mid-interval rates from that prediction.
    for _pass in 0..2 {
        let lat_m = 0.5 * (lat0 + lat1);
        let h_m = 0.5 * (h0 + h1);
        let v_m = 0.5 * (v0 + v1);
        let w_ie = earth_rate_ned_radps(lat_m);
        let w_en = transport_rate_ned_radps(lat_m, h_m, &v_m);
        zeta = (w_ie + w_en) * dt;
        let dv_n = dv_n_start - 0.5 * zeta.cross(&dv_n_start);
        let coriolis = (2.0 * w_ie + w_en).cross(&v_m);
        v1 = v0 + dv_n + (gravity_ned_mps2(lat_m, h_m) - coriolis) * dt;
        let v_avg = 0.5 * (v0 + v1);
        h1 = h0 - v_avg.z * dt;
        let h_mid = 0.5 * (h0 + h1);
        lat1 = lat0 + v_avg.x / (meridian_radius_m(lat_m) + h_mid) * dt;
        lon1 = lon0 + v_avg.y / ((prime_vertical_radius_m(lat_m) + h_mid) * lat_m.cos()) * dt;
    }
    let q = UnitQuaternion::from_scaled_axis(-zeta)
        * state.q_b_to_n
        * UnitQuaternion::from_scaled_axis(dth + coning);
    NavState {
        t_ns: current.t_ns,
        pos: Geodetic {
            lat_rad: lat1,
            lon_rad: lon1,
            h_m: h1,
        },
        v_ned_mps: v1,
        q_b_to_n: UnitQuaternion::new_normalize(q.into_inner()),
    }
}

/// A free-running strapdown navigator over a stream of raw IMU rows: compensation, then
/// [`propagate`], remembering what the coning, sculling and lever-arm terms need.
#[derive(Clone, Debug)]
pub struct Strapdown {
    state: NavState,
    mount: crate::RigidTransform,
    corrections: crate::ImuCorrections,
    history: crate::RowHistory,
    previous_increment: Option<ImuIncrement>,
}

impl Strapdown {
    /// Start at `initial` with an IMU mounted by `mount` and the given sensor corrections.
    pub fn new(
        initial: NavState,
        mount: crate::RigidTransform,
        corrections: crate::ImuCorrections,
    ) -> Self {
        Self {
            state: initial,
            mount,
            corrections,
            history: crate::RowHistory::default(),
            previous_increment: None,
        }
    }

    /// Start at `initial` as if the rows of `history` had just been processed, so the coning,
    /// sculling and lever-arm terms of the next row are complete (the filter restarts its
    /// sigma points every step).
    pub fn resume(
        initial: NavState,
        mount: crate::RigidTransform,
        corrections: crate::ImuCorrections,
        history: crate::RowHistory,
    ) -> Self {
        let earlier = crate::RowHistory {
            last: history.before_last,
            before_last: None,
        };
        let previous_increment = history
            .last
            .map(|row| crate::compensate(&row, &earlier, &corrections, &mount));
        Self {
            state: initial,
            mount,
            corrections,
            history,
            previous_increment,
        }
    }

    /// The raw rows the next step will use as history.
    pub fn history(&self) -> crate::RowHistory {
        self.history
    }

    /// The current solution.
    pub fn state(&self) -> &NavState {
        &self.state
    }

    /// Replace the solution (after a filter correction) without losing the sample history.
    pub fn set_state(&mut self, state: NavState) {
        self.state = state;
    }

    /// γ(IMU) - γ(body origin) in body axes: the IMU senses specific force against the gravity
    /// at its own position, and the mechanization adds the gravity at the body origin. The
    /// normal-gravity gradient is diag(-g/R, -g/R, 2g/R) in NED; over a 1 m lever arm the
    /// difference is about 2e-6 m/s^2, a centimetre in 90 s.
    fn gravity_difference_at_sensor(&self) -> Vector3<f64> {
        let lever_b = self.mount.translation_m;
        if lever_b == Vector3::zeros() {
            return Vector3::zeros();
        }
        let pos = self.state.pos;
        let g = vanspr_geodesy::normal_gravity_mps2(pos.lat_rad, pos.h_m);
        let radius = (meridian_radius_m(pos.lat_rad) * prime_vertical_radius_m(pos.lat_rad)).sqrt()
            + pos.h_m;
        let lever_n = self.state.q_b_to_n * lever_b;
        let diff_n = Vector3::new(-lever_n.x, -lever_n.y, 2.0 * lever_n.z) * (g / radius);
        self.state.q_b_to_n.inverse() * diff_n
    }

    /// Advance over one raw row.
    pub fn step(&mut self, row: &crate::ImuSample) -> &NavState {
        let mut increment = crate::compensate(row, &self.history, &self.corrections, &self.mount);
        increment.dv_mps += self.gravity_difference_at_sensor() * increment.dt_s;
        self.state = propagate(&self.state, self.previous_increment.as_ref(), &increment);
        self.history = self.history.push(*row);
        self.previous_increment = Some(increment);
        &self.state
    }
}
