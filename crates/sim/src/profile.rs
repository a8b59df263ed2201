//! Smooth flight profiles with analytic derivatives.
//!
//! The profile is flown in the Earth-fixed tangent frame n' at its start point (thesis 2.2.5):
//! a track at constant ground speed whose flight-path angle eases from level into a descent
//! with a quintic smoothstep (continuous acceleration and jerk), with optional wing rock and
//! pitch raps (4.3.3). Wing rock is flown coordinated: a bank φ turns the track at
//! g tan φ / V, so it brings the lateral accelerations that make heading observable, as it does
//! in a real transfer alignment. Velocity and acceleration are analytic in the track and
//! flight-path angles; the track and the position are integrals (8-point Gauss-Legendre
//! between knots at every second and every breakpoint), so they agree with their rates to
//! rounding.

use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use vanspr_geodesy::{rot_ecef_to_ned, Geodetic};
use vanspr_inertial::attitude::{body_rate_from_euler_rates, quat_from_rpy};

use crate::turbulence::{Turbulence, TurbulenceLevel};
use crate::SimError;

/// The push-over from level flight into a steady descent.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Descent {
    /// When the push-over begins, seconds from the start.
    pub start_s: f64,
    /// How long the push-over takes.
    pub transition_s: f64,
    /// Steady descent angle, degrees below the horizon.
    pub angle_deg: f64,
}

/// A constant wind, the direction it blows from and its speed.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Wind {
    /// Where it blows from, degrees from north (meteorological convention).
    pub from_deg: f64,
    /// Speed, m/s.
    pub speed_mps: f64,
}

impl Wind {
    /// The wind triangle for holding `track_deg` at true airspeed `tas_mps`: the crab angle
    /// (heading minus track, degrees) that cancels the crosswind, and the speed over the
    /// ground. Solved in the horizontal plane with the airspeed along the flight path (at a
    /// 10-degree descent the airspeed's horizontal part is 1.5 % smaller, a second-order
    /// change to the crab).
    pub fn triangle(&self, track_deg: f64, tas_mps: f64) -> Result<(f64, f64), SimError> {
        let toward = (self.from_deg + 180.0).to_radians();
        let chi = track_deg.to_radians();
        let along = self.speed_mps * (toward - chi).cos();
        let cross = self.speed_mps * (toward - chi).sin();
        if cross.abs() >= tas_mps {
            return Err(SimError::Invalid(format!(
                "a {:.1} m/s crosswind cannot be held at {tas_mps:.1} m/s true airspeed",
                cross.abs()
            )));
        }
        let crab = (-cross / tas_mps).asin();
        let ground = tas_mps * crab.cos() + along;
        if ground < 1.0 {
            return Err(SimError::Invalid(format!(
                "a {along:.1} m/s headwind leaves {ground:.1} m/s over the ground"
            )));
        }
        Ok((crab.to_degrees(), ground))
    }
}

/// A sinusoidal attitude excitation (wing rock or pitch rap) that fades out smoothly.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Oscillation {
    /// Peak angle, degrees.
    pub amplitude_deg: f64,
    /// Period, seconds.
    pub period_s: f64,
    /// Whole cycles before the fade (the fade takes one more period).
    pub cycles: f64,
}

/// A flight profile: everything needed to evaluate the trajectory at any time.
#[derive(Clone, Debug, PartialEq)]
pub struct FlightProfile {
    /// Position of the body origin at t = 0.
    pub start: Geodetic,
    /// Course over the ground in n', degrees from north.
    pub track_deg: f64,
    /// Constant speed over the ground, m/s.
    pub ground_speed_mps: f64,
    /// Length of the profile, seconds.
    pub duration_s: f64,
    /// Optional push-over into a descent.
    pub descent: Option<Descent>,
    /// Angle of attack: pitch above the flight path, degrees.
    pub aoa_deg: f64,
    /// Crab: heading minus track, degrees (into a crosswind).
    pub crab_deg: f64,
    /// Optional wing rock (roll).
    pub wing_rock: Option<Oscillation>,
    /// Optional pitch raps.
    pub pitch_rap: Option<Oscillation>,
    /// The aircraft's motions in turbulence, added to the profile it holds (calm: none).
    pub turbulence: Turbulence,
    track_knots: Vec<(f64, f64)>,
    knots: Vec<(f64, Vector3<f64>)>,
}

/// The state of the body at one instant, in ECEF.
///
/// # Units
/// SI: metres, m/s, m/s^2, rad/s.
#[derive(Clone, Copy, Debug)]
pub struct Kinematics {
    /// Position of the body origin.
    pub p_b_in_e: Vector3<f64>,
    /// Velocity with respect to the Earth, ECEF axes.
    pub v_b_in_e: Vector3<f64>,
    /// Acceleration with respect to the Earth, ECEF axes.
    pub a_b_in_e: Vector3<f64>,
    /// Attitude: body to ECEF.
    pub q_b_to_e: UnitQuaternion<f64>,
    /// Angular rate of the body with respect to the Earth, body axes.
    pub w_eb_in_b: Vector3<f64>,
}

/// A scalar with its time derivative.
#[derive(Clone, Copy)]
struct Smooth {
    value: f64,
    rate: f64,
}

/// Quintic smoothstep on [0, 1] and its derivative with respect to x.
fn smoothstep(x: f64) -> (f64, f64) {
    if x <= 0.0 {
        (0.0, 0.0)
    } else if x >= 1.0 {
        (1.0, 0.0)
    } else {
        (
            x * x * x * (10.0 + x * (-15.0 + 6.0 * x)),
            30.0 * x * x * (1.0 - x) * (1.0 - x),
        )
    }
}

impl Oscillation {
    fn at(&self, t: f64) -> Smooth {
        let amp = self.amplitude_deg.to_radians();
        let w = std::f64::consts::TAU / self.period_s;
        let fade_start = self.cycles * self.period_s;
        let (s, ds) = smoothstep((t - fade_start) / self.period_s);
        let (envelope, envelope_rate) = (1.0 - s, -ds / self.period_s);
        Smooth {
            value: amp * (w * t).sin() * envelope,
            rate: amp * (w * (w * t).cos() * envelope + (w * t).sin() * envelope_rate),
        }
    }

    fn breakpoints(&self) -> [f64; 2] {
        [
            self.cycles * self.period_s,
            (self.cycles + 1.0) * self.period_s,
        ]
    }
}

/// ISA true airspeed for an indicated airspeed at a pressure altitude, ignoring
/// compressibility (under 1 % below 250 kt): TAS = IAS sqrt(ρ0 / ρ), with the troposphere's
/// ρ / ρ0 = (1 - 2.25577e-5 h)^4.25588.
pub fn true_airspeed_mps(indicated_kt: f64, pressure_altitude_m: f64) -> f64 {
    let density_ratio = (1.0 - 2.255_77e-5 * pressure_altitude_m).powf(4.255_88);
    indicated_kt * 1852.0 / 3600.0 / density_ratio.sqrt()
}

const FEET_M: f64 = 0.3048;

/// Standard gravity, which sets the turn rate of a coordinated bank (the exact local gravity
/// only changes the sideslip, and the IMU synthesis takes the motion as given).
const STANDARD_GRAVITY_MPS2: f64 = 9.806_65;

const GAUSS_LEGENDRE_8: [(f64, f64); 8] = [
    (-0.960_289_856_497_536_3, 0.101_228_536_290_376_26),
    (-0.796_666_477_413_626_7, 0.222_381_034_453_374_47),
    (-0.525_532_409_916_329, 0.313_706_645_877_887_3),
    (-0.183_434_642_495_649_8, 0.362_683_783_378_362),
    (0.183_434_642_495_649_8, 0.362_683_783_378_362),
    (0.525_532_409_916_329, 0.313_706_645_877_887_3),
    (0.796_666_477_413_626_7, 0.222_381_034_453_374_47),
    (0.960_289_856_497_536_3, 0.101_228_536_290_376_26),
];

/// ∫ f over [from, to] by 8-point Gauss-Legendre.
fn gauss_legendre_8(from: f64, to: f64, f: impl Fn(f64) -> f64) -> f64 {
    let half = 0.5 * (to - from);
    let mid = 0.5 * (to + from);
    GAUSS_LEGENDRE_8
        .iter()
        .map(|(x, w)| f(mid + half * x) * (w * half))
        .sum()
}

impl FlightProfile {
    /// A profile from its parts; call after setting every field by hand too.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        start: Geodetic,
        track_deg: f64,
        ground_speed_mps: f64,
        duration_s: f64,
        descent: Option<Descent>,
    ) -> Self {
        let mut p = Self {
            start,
            track_deg,
            ground_speed_mps,
            duration_s,
            descent,
            aoa_deg: 2.0,
            crab_deg: 0.0,
            wing_rock: None,
            pitch_rap: None,
            turbulence: Turbulence::default(),
            track_knots: vec![],
            knots: vec![],
        };
        p.rebuild();
        p
    }

    /// A body at rest on the Earth, level and facing `heading_deg`, for `duration_s`.
    pub fn stationary(at: Geodetic, heading_deg: f64, duration_s: f64) -> Self {
        let mut p = Self::new(at, heading_deg, 0.0, duration_s, None);
        p.aoa_deg = 0.0;
        p.rebuild();
        p
    }

    /// The thesis's weapon profile (4.3.2): level at 4,100 ft above `ground_h_m` and
    /// 160 KIAS, pushed over after `level_s` into a `descent_deg` descent, ending when the
    /// height above the ground is 500 ft. The start point is `start` at the level altitude.
    pub fn approach(
        start_lat_deg: f64,
        start_lon_deg: f64,
        ground_h_m: f64,
        track_deg: f64,
        descent_deg: f64,
        level_s: f64,
    ) -> Self {
        Self::approach_from(
            start_lat_deg,
            start_lon_deg,
            ground_h_m,
            4100.0,
            track_deg,
            descent_deg,
            level_s,
        )
    }

    /// The approach from `start_agl_ft` instead of 4,100 ft: runs sized to a world's imagery.
    pub fn approach_from(
        start_lat_deg: f64,
        start_lon_deg: f64,
        ground_h_m: f64,
        start_agl_ft: f64,
        track_deg: f64,
        descent_deg: f64,
        level_s: f64,
    ) -> Self {
        Self::approach_at(
            start_lat_deg,
            start_lon_deg,
            ground_h_m,
            start_agl_ft,
            160.0,
            track_deg,
            descent_deg,
            level_s,
        )
    }

    /// The approach from `start_agl_ft` at `indicated_kt` instead of the thesis's 160 KIAS.
    #[allow(clippy::too_many_arguments)]
    pub fn approach_at(
        start_lat_deg: f64,
        start_lon_deg: f64,
        ground_h_m: f64,
        start_agl_ft: f64,
        indicated_kt: f64,
        track_deg: f64,
        descent_deg: f64,
        level_s: f64,
    ) -> Self {
        let level_h_m = ground_h_m + start_agl_ft * FEET_M;
        let speed = true_airspeed_mps(indicated_kt, level_h_m);
        let descent = Descent {
            start_s: level_s,
            transition_s: 12.0,
            angle_deg: descent_deg,
        };
        let drop_m = (start_agl_ft - 500.0).max(0.0) * FEET_M;
        // Time to lose `drop_m`: the transition loses half its steady rate over its length.
        let sink_mps = speed * descent_deg.to_radians().sin();
        let duration_s = level_s + descent.transition_s / 2.0 + drop_m / sink_mps;
        let mut p = Self::new(
            Geodetic::from_degrees(start_lat_deg, start_lon_deg, level_h_m),
            track_deg,
            speed,
            duration_s,
            Some(descent),
        );
        // The smoothstep's exact half-area makes that time right to the metre; the Earth's
        // curvature under the tangent frame adds d^2 / 2R, which the last trim removes.
        let end_h = p.geodetic_at(p.duration_s).h_m;
        p.duration_s += (end_h - (ground_h_m + 500.0 * FEET_M)) / sink_mps;
        p.rebuild();
        p
    }

    /// The thesis's cruise profile (4.3.1): level at `agl_ft` above `ground_h_m` at 120 KIAS.
    pub fn cruise(
        start_lat_deg: f64,
        start_lon_deg: f64,
        ground_h_m: f64,
        agl_ft: f64,
        track_deg: f64,
        duration_s: f64,
    ) -> Self {
        Self::cruise_at(
            start_lat_deg,
            start_lon_deg,
            ground_h_m,
            agl_ft,
            120.0,
            track_deg,
            duration_s,
        )
    }

    /// The cruise at `indicated_kt` instead of the thesis's 120 KIAS.
    pub fn cruise_at(
        start_lat_deg: f64,
        start_lon_deg: f64,
        ground_h_m: f64,
        agl_ft: f64,
        indicated_kt: f64,
        track_deg: f64,
        duration_s: f64,
    ) -> Self {
        let h = ground_h_m + agl_ft * FEET_M;
        Self::new(
            Geodetic::from_degrees(start_lat_deg, start_lon_deg, h),
            track_deg,
            true_airspeed_mps(indicated_kt, h),
            duration_s,
            None,
        )
    }

    /// The same profile flown through `wind`, from a calm one (whose ground speed is its true
    /// airspeed): the heading crabs into the crosswind so that the track holds, the speed over
    /// the ground takes the along-track wind, and a descent is lengthened or shortened to
    /// lose the same height. The crab is solved for the initial track and held through the
    /// wing rock's few degrees of turn.
    pub fn with_wind(mut self, wind: Wind) -> Result<Self, SimError> {
        if wind.speed_mps == 0.0 {
            return Ok(self);
        }
        let end_h_m = self.geodetic_at(self.duration_s).h_m;
        let (crab_deg, ground_mps) = wind.triangle(self.track_deg, self.ground_speed_mps)?;
        self.crab_deg = crab_deg;
        self.ground_speed_mps = ground_mps;
        self.rebuild();
        if let Some(d) = self.descent {
            let sink_mps = ground_mps * d.angle_deg.to_radians().sin();
            for _ in 0..3 {
                let h = self.geodetic_at(self.duration_s).h_m;
                self.duration_s += (h - end_h_m) / sink_mps;
                self.rebuild();
            }
        }
        Ok(self)
    }

    /// The same profile flown through Dryden turbulence of `level`, drawn from `seed`, with the
    /// specification's parameters at the profile's mean height above `ground_h_m` and for a
    /// wing span of `span_m`. The ground speed stands in for the airspeed in the spectra's
    /// time scale (in a 20 kt wind a 13 % change, well inside the specification's scatter).
    pub fn with_turbulence(
        mut self,
        level: TurbulenceLevel,
        ground_h_m: f64,
        span_m: f64,
        seed: u64,
    ) -> Self {
        let mean_agl_m =
            0.5 * (self.start.h_m + self.geodetic_at(self.duration_s).h_m) - ground_h_m;
        self.turbulence =
            Turbulence::dryden(level, mean_agl_m, self.ground_speed_mps, span_m, seed);
        self
    }

    /// Recompute the position knots after changing fields.
    pub fn rebuild(&mut self) {
        let mut times: Vec<f64> = (0..=self.duration_s.ceil() as usize + 1)
            .map(|s| s as f64)
            .collect();
        times.extend(self.breakpoints());
        times.retain(|t| *t >= 0.0);
        times.sort_by(f64::total_cmp);
        times.dedup();
        self.track_knots = vec![(0.0, self.track_deg.to_radians())];
        for pair in times.windows(2) {
            let last = self.track_knots.last().map_or(0.0, |k| k.1);
            let turned = gauss_legendre_8(pair[0], pair[1], |t| self.turn_rate(t));
            self.track_knots.push((pair[1], last + turned));
        }
        self.knots = vec![(0.0, Vector3::zeros())];
        for pair in times.windows(2) {
            let last = self.knots.last().map_or(Vector3::zeros(), |k| k.1);
            let moved = self.integrate_velocity(pair[0], pair[1]);
            self.knots.push((pair[1], last + moved));
        }
    }

    /// Bank angle (wing rock) with its rate.
    fn roll(&self, t: f64) -> Smooth {
        self.wing_rock.map_or(
            Smooth {
                value: 0.0,
                rate: 0.0,
            },
            |o| o.at(t),
        )
    }

    /// Rate of change of the track in a coordinated bank, rad/s.
    fn turn_rate(&self, t: f64) -> f64 {
        if self.ground_speed_mps < 1.0 {
            return 0.0;
        }
        STANDARD_GRAVITY_MPS2 * self.roll(t).value.tan() / self.ground_speed_mps
    }

    /// Track angle at `t`, radians.
    fn track(&self, t: f64) -> f64 {
        let i = self
            .track_knots
            .partition_point(|k| k.0 <= t)
            .saturating_sub(1);
        let (t0, chi0) = self.track_knots[i];
        chi0 + gauss_legendre_8(t0, t, |s| self.turn_rate(s))
    }

    fn flight_path_angle(&self, t: f64) -> Smooth {
        match self.descent {
            None => Smooth {
                value: 0.0,
                rate: 0.0,
            },
            Some(d) => {
                let (s, ds) = smoothstep((t - d.start_s) / d.transition_s);
                let angle = -d.angle_deg.to_radians();
                Smooth {
                    value: angle * s,
                    rate: angle * ds / d.transition_s,
                }
            }
        }
    }

    /// Velocity in n' (NED at the start).
    fn velocity_np(&self, t: f64) -> Vector3<f64> {
        let gamma = self.flight_path_angle(t).value;
        let chi = self.track(t);
        self.ground_speed_mps
            * Vector3::new(
                gamma.cos() * chi.cos(),
                gamma.cos() * chi.sin(),
                -gamma.sin(),
            )
    }

    fn acceleration_np(&self, t: f64) -> Vector3<f64> {
        let gamma = self.flight_path_angle(t);
        let (chi, chi_rate) = (self.track(t), self.turn_rate(t));
        let (sg, cg) = gamma.value.sin_cos();
        let (sc, cc) = chi.sin_cos();
        self.ground_speed_mps
            * Vector3::new(
                -sg * gamma.rate * cc - cg * sc * chi_rate,
                -sg * gamma.rate * sc + cg * cc * chi_rate,
                -cg * gamma.rate,
            )
    }

    fn integrate_velocity(&self, from: f64, to: f64) -> Vector3<f64> {
        let half = 0.5 * (to - from);
        let mid = 0.5 * (to + from);
        GAUSS_LEGENDRE_8
            .iter()
            .map(|(x, w)| self.velocity_np(mid + half * x) * (w * half))
            .sum()
    }

    fn position_np(&self, t: f64) -> Vector3<f64> {
        let i = self.knots.partition_point(|k| k.0 <= t).saturating_sub(1);
        let (t0, p0) = self.knots[i];
        p0 + self.integrate_velocity(t0, t)
    }

    fn attitude_np(&self, t: f64) -> (Vector3<f64>, Vector3<f64>) {
        let gamma = self.flight_path_angle(t);
        let roll = self.roll(t);
        let rap = self.pitch_rap.map_or(
            Smooth {
                value: 0.0,
                rate: 0.0,
            },
            |o| o.at(t),
        );
        let yaw = self.track(t) + self.crab_deg.to_radians();
        let rpy = Vector3::new(
            roll.value,
            gamma.value + self.aoa_deg.to_radians() + rap.value,
            yaw,
        );
        (
            rpy,
            Vector3::new(roll.rate, gamma.rate + rap.rate, self.turn_rate(t)),
        )
    }

    fn rot_np_to_e(&self) -> Matrix3<f64> {
        rot_ecef_to_ned(self.start.lat_rad, self.start.lon_rad).transpose()
    }

    /// Kinematics of the body origin at time `t_s` after the start.
    pub fn kinematics(&self, t_s: f64) -> Kinematics {
        let c = self.rot_np_to_e();
        let (mut rpy, mut rpy_rate) = self.attitude_np(t_s);
        let gusts = self.turbulence.at(t_s);
        rpy += gusts.attitude_rad[0];
        rpy_rate += gusts.attitude_rad[1];
        // Along track, right of it, down: into n' by the profile's initial track.
        let (s, cs) = self.track_deg.to_radians().sin_cos();
        let track_to_np = Matrix3::new(cs, -s, 0.0, s, cs, 0.0, 0.0, 0.0, 1.0);
        let [dp, dv, da] = gusts.displacement_m.map(|d| c * (track_to_np * d));
        let q_np_to_e = UnitQuaternion::from_matrix(&c);
        Kinematics {
            p_b_in_e: self.start.to_ecef() + c * self.position_np(t_s) + dp,
            v_b_in_e: c * self.velocity_np(t_s) + dv,
            a_b_in_e: c * self.acceleration_np(t_s) + da,
            q_b_to_e: q_np_to_e * quat_from_rpy(rpy.x, rpy.y, rpy.z),
            // n' is fixed to the Earth, so the body's rate with respect to n' is ω_eb.
            w_eb_in_b: body_rate_from_euler_rates(&rpy, &rpy_rate),
        }
    }

    /// Geodetic position of the body origin at `t_s`.
    pub fn geodetic_at(&self, t_s: f64) -> Geodetic {
        Geodetic::from_ecef(&self.kinematics(t_s).p_b_in_e)
    }

    /// Times where the motion's higher derivatives jump (segment boundaries).
    pub fn breakpoints(&self) -> Vec<f64> {
        let mut b = Vec::new();
        if let Some(d) = self.descent {
            b.extend([d.start_s, d.start_s + d.transition_s]);
        }
        for o in [self.wing_rock, self.pitch_rap].into_iter().flatten() {
            b.extend(o.breakpoints());
        }
        b
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn true_airspeed_follows_isa_density() {
        assert!((true_airspeed_mps(160.0, 0.0) - 82.311).abs() < 1e-3);
        // ISA density ratio at 1,500 m is 0.8637 (standard tables).
        let ratio = (true_airspeed_mps(160.0, 1500.0) / true_airspeed_mps(160.0, 0.0)).powi(-2);
        assert!((ratio - 0.8637).abs() < 5e-4, "{ratio}");
    }

    #[test]
    fn approach_descends_from_4100_to_500_ft_agl() {
        let p = FlightProfile::approach(35.0, -117.0, 700.0, 30.0, 8.0, 10.0);
        let start_agl_ft = (p.geodetic_at(0.0).h_m - 700.0) / FEET_M;
        let end_agl_ft = (p.geodetic_at(p.duration_s).h_m - 700.0) / FEET_M;
        assert!((start_agl_ft - 4100.0).abs() < 1e-6);
        assert!((end_agl_ft - 500.0).abs() < 1.0, "{end_agl_ft}");
        assert!((60.0..120.0).contains(&p.duration_s), "{}", p.duration_s);
    }

    #[test]
    fn position_velocity_and_acceleration_agree_by_differentiation() {
        let mut p = FlightProfile::approach(35.0, -117.0, 700.0, 45.0, 8.0, 5.0);
        p.wing_rock = Some(Oscillation {
            amplitude_deg: 10.0,
            period_s: 4.0,
            cycles: 2.0,
        });
        p.rebuild();
        let p = p.with_turbulence(TurbulenceLevel::Moderate, 700.0, 11.0, 5);
        // Turbulence jerks at up to 40 rad/s: a step short enough for its difference quotients.
        let h = 1e-4;
        for t in [3.0, 7.5, 11.0, 40.0] {
            let k = p.kinematics(t);
            let dp = (p.kinematics(t + h).p_b_in_e - p.kinematics(t - h).p_b_in_e) / (2.0 * h);
            let dv = (p.kinematics(t + h).v_b_in_e - p.kinematics(t - h).v_b_in_e) / (2.0 * h);
            assert!(
                (dp - k.v_b_in_e).norm() < 1e-5,
                "t {t}: {}",
                (dp - k.v_b_in_e).norm()
            );
            assert!(
                (dv - k.a_b_in_e).norm() < 1e-6,
                "t {t}: {}",
                (dv - k.a_b_in_e).norm()
            );
            let dq = p.kinematics(t - h).q_b_to_e.inverse() * p.kinematics(t + h).q_b_to_e;
            let w = dq.scaled_axis() / (2.0 * h);
            assert!(
                (w - k.w_eb_in_b).norm() < 1e-6,
                "t {t}: {w} vs {}",
                k.w_eb_in_b
            );
        }
    }
}

#[cfg(test)]
mod coordinated_tests {
    use super::*;

    #[test]
    fn in_wind_the_air_velocity_points_along_the_heading_at_the_true_airspeed() {
        let calm = FlightProfile::approach(35.0, -117.0, 700.0, 30.0, 8.0, 5.0);
        let tas = calm.ground_speed_mps;
        let wind = Wind {
            from_deg: 270.0,
            speed_mps: 20.0,
        };
        let windy = calm.clone().with_wind(wind).expect("holdable");
        // From the west onto a 30-degree track: a quartering tailwind from the left, so the
        // nose turns left of the track and the ground speed grows.
        assert!(windy.crab_deg < -5.0, "{}", windy.crab_deg);
        assert!(windy.ground_speed_mps > tas);
        let toward = (wind.from_deg + 180.0).to_radians();
        let w = Vector3::new(toward.cos(), toward.sin(), 0.0) * wind.speed_mps;
        // Level (exact) and in the 8-degree descent (the triangle's horizontal-plane
        // approximation: within 0.3 degrees and 2 %).
        for (t, heading_tol, speed_tol) in [(2.0, 1e-9, 1e-9), (40.0, 0.3f64.to_radians(), 0.02)] {
            let air = windy.velocity_np(t) - w;
            let (rpy, _) = windy.attitude_np(t);
            let heading = air.y.atan2(air.x);
            assert!(
                (heading - rpy.z).abs() < heading_tol,
                "t {t}: {heading} vs {}",
                rpy.z
            );
            let horizontal_tas = tas * windy.flight_path_angle(t).value.cos();
            assert!(
                (air.xy().norm() - horizontal_tas).abs() <= speed_tol * tas,
                "t {t}"
            );
        }
        // The same height is lost: it still ends 500 ft above the ground.
        let end_agl_ft = (windy.geodetic_at(windy.duration_s).h_m - 700.0) / FEET_M;
        assert!((end_agl_ft - 500.0).abs() < 1.0, "{end_agl_ft}");
        let gale = Wind {
            from_deg: 120.0,
            speed_mps: 200.0,
        };
        assert!(calm.with_wind(gale).is_err());
    }

    #[test]
    fn wing_rock_is_flown_as_coordinated_turns() {
        let mut p = FlightProfile::cruise(35.0, -117.0, 0.0, 500.0, 0.0, 30.0);
        p.wing_rock = Some(Oscillation {
            amplitude_deg: 15.0,
            period_s: 8.0,
            cycles: 2.0,
        });
        p.rebuild();
        // A quarter period in, the bank has turned the track right (east of north).
        let k = p.kinematics(4.0);
        let frame = rot_ecef_to_ned(p.start.lat_rad, p.start.lon_rad);
        let v = frame * k.v_b_in_e;
        assert!(v.y > 1.0, "track did not turn: {v}");
        // The lateral acceleration is g tan(bank) at the peak bank (t = 2 s).
        let a = frame * p.kinematics(2.0).a_b_in_e;
        assert!(
            (a.xy().norm() - 9.806_65 * 15f64.to_radians().tan()).abs() < 0.01,
            "{a}"
        );
    }
}
