//! Scenario files (`vanspr sim SCENARIO.toml`): what to fly, with which IMU, from which seed.
//! Documented in `docs/scenario.md`.

use serde::Deserialize;
use vanspr_inertial::ImuErrorModel;

use crate::handoff::HandoffSigmas;
use crate::landmarks::LandmarkSimSpec;
use crate::profile::{FlightProfile, Oscillation, Wind};
use crate::run::RunSpec;
use crate::terrain::SyntheticTerrain;
use crate::turbulence::{TurbulenceLevel, LIGHT_AIRCRAFT_SPAN_M};
use crate::SimError;

/// The `format` string of the scenarios this crate reads.
pub const SCENARIO_FORMAT: &str = "vanspr-scenario/1";

/// A scenario as written in TOML.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Always [`SCENARIO_FORMAT`].
    pub format: String,
    /// Run name written into `run.toml`.
    pub name: String,
    /// Seed of every random draw.
    pub seed: u64,
    /// The trajectory.
    pub profile: ProfileSpec,
    /// The IMU.
    #[serde(default)]
    pub imu: ImuSpec,
    /// Handoff sigmas (defaults: [`HandoffSigmas::default`]).
    #[serde(default)]
    pub handoff: Option<HandoffSpec>,
    /// Landmark observations (`cam0/landmarks.csv`) to simulate.
    #[serde(default)]
    pub landmarks: Option<LandmarksSpec>,
    /// A barometer (`[baro]`, its fields defaulting to `BaroSimSpec::default`'s), if any.
    #[serde(default)]
    pub baro: Option<crate::baro::BaroSimSpec>,
}

/// The `[landmarks]` table: known points seen by the thesis camera over synthetic terrain.
#[derive(Clone, Copy, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LandmarksSpec {
    /// Points per frame; default 150.
    #[serde(default = "default_points")]
    pub points_per_frame: usize,
    /// Fraction of outliers; default 0.05.
    #[serde(default = "default_outliers")]
    pub outlier_fraction: f64,
    /// Flat terrain at the profile's ground height instead of rolling hills.
    #[serde(default)]
    pub flat_terrain: bool,
    /// Override the per-frame stamp jitter's standard deviation, seconds (thesis: 0.044).
    pub latency_jitter_s: Option<f64>,
    /// Override the camera's mean latency, seconds (thesis, measured on the ground: 0.077).
    pub latency_mean_s: Option<f64>,
    /// Override the spread of each flight's mean latency about the camera's 0.077 s, seconds
    /// (default 0.015); 0 makes every flight's mean the same, one camera flown many times.
    pub latency_flight_sigma_s: Option<f64>,
    /// Override the pixel noise, pixels (default 0.7).
    pub pixel_sigma_px: Option<f64>,
}

impl LandmarksSpec {
    /// The landmark simulation this table asks for over the profile's ground: rolling hills
    /// seeded from the scenario's seed, or flat.
    fn sim_spec(&self, profile: &ProfileSpec, seed: u64) -> Result<LandmarkSimSpec, SimError> {
        if !(0.0..=1.0).contains(&self.outlier_fraction) || self.points_per_frame == 0 {
            return Err(SimError::Invalid(
                "landmarks: outlier_fraction must be within 0..1 and points_per_frame positive"
                    .into(),
            ));
        }
        let terrain = if self.flat_terrain {
            SyntheticTerrain::flat(profile.lat_deg, profile.lon_deg, profile.ground_h_m)
        } else {
            SyntheticTerrain::rolling(
                profile.lat_deg,
                profile.lon_deg,
                profile.ground_h_m,
                seed ^ 0x7E44,
            )
        };
        let mut landmarks = LandmarkSimSpec::thesis_defaults(terrain);
        landmarks.points_per_frame = self.points_per_frame;
        landmarks.outlier_fraction = self.outlier_fraction;
        if let Some(j) = self.latency_jitter_s {
            if !(0.0..=0.2).contains(&j) {
                return Err(SimError::Invalid(
                    "landmarks.latency_jitter_s must be within 0..0.2 s".into(),
                ));
            }
            landmarks.latency.jitter_sd_s = j;
        }
        if let Some(mean) = self.latency_mean_s {
            if !(landmarks.latency.floor_s + 0.005..=0.5).contains(&mean) {
                return Err(SimError::Invalid(format!(
                    "landmarks.latency_mean_s must be within {:.3}..0.5 s",
                    landmarks.latency.floor_s + 0.005
                )));
            }
            landmarks.latency.ground_mean_s = mean;
        }
        if let Some(sigma) = self.latency_flight_sigma_s {
            if !(0.0..=0.05).contains(&sigma) {
                return Err(SimError::Invalid(
                    "landmarks.latency_flight_sigma_s must be within 0..0.05 s".into(),
                ));
            }
            landmarks.latency.flight_mean_sigma_s = sigma;
        }
        if let Some(px) = self.pixel_sigma_px {
            if !(px > 0.0 && px < 20.0) {
                return Err(SimError::Invalid(
                    "landmarks.pixel_sigma_px must be within 0..20".into(),
                ));
            }
            landmarks.accuracy.pixel_sigma_px = px;
        }
        Ok(landmarks)
    }
}

fn default_points() -> usize {
    150
}
fn default_outliers() -> f64 {
    0.05
}

/// Which profile of the thesis's 4.3, and where.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProfileSpec {
    /// `approach` or `cruise`.
    pub kind: ProfileKind,
    /// Start latitude, degrees.
    pub lat_deg: f64,
    /// Start longitude, degrees.
    pub lon_deg: f64,
    /// WGS-84 ellipsoidal height of the ground under the run, metres.
    pub ground_h_m: f64,
    /// Course over the ground, degrees.
    pub track_deg: f64,
    /// Approach: descent angle, degrees (thesis: 6 to 10).
    #[serde(default = "default_descent")]
    pub descent_deg: f64,
    /// Approach: level flight before the push-over, seconds.
    #[serde(default = "default_level")]
    pub level_s: f64,
    /// Cruise: height above the ground, feet (thesis: 200, 500 or 2,000).
    #[serde(default = "default_agl")]
    pub agl_ft: f64,
    /// Indicated airspeed, knots (default: the thesis's 160 for an approach, 120 for a cruise).
    pub airspeed_kt: Option<f64>,
    /// Length: required for cruise; for an approach it caps the profile's own length.
    pub duration_s: Option<f64>,
    /// Wing rock at the start (4.3.3).
    pub wing_rock: Option<OscillationSpec>,
    /// Pitch raps at the start (4.3.3).
    pub pitch_rap: Option<OscillationSpec>,
    /// A constant wind (none: calm).
    pub wind: Option<WindSpec>,
    /// Dryden turbulence: `none`, `light` (the default), `moderate` or `severe`.
    #[serde(default)]
    pub turbulence: TurbulenceLevel,
}

/// A constant wind as scenarios and suites write it.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct WindSpec {
    /// Where it blows from, degrees from north.
    pub from_deg: f64,
    /// Speed, knots.
    pub speed_kt: f64,
}

impl WindSpec {
    /// In SI.
    pub fn wind(&self) -> Result<Wind, SimError> {
        if !(self.from_deg.is_finite() && self.speed_kt.is_finite() && self.speed_kt >= 0.0) {
            return Err(SimError::Invalid(format!(
                "wind: from_deg must be a number and speed_kt a non-negative number, got {} and {}",
                self.from_deg, self.speed_kt
            )));
        }
        Ok(Wind {
            from_deg: self.from_deg,
            speed_mps: self.speed_kt * KNOT_MPS,
        })
    }
}

/// Metres per second in a knot.
const KNOT_MPS: f64 = 1852.0 / 3600.0;

/// The IMU error model of a grade name: `hg1700`, `mems`, or `perfect` (None).
pub fn imu_grade(grade: &str) -> Result<Option<ImuErrorModel>, SimError> {
    match grade {
        "hg1700" => Ok(Some(ImuErrorModel::hg1700())),
        "mems" => Ok(Some(ImuErrorModel::mems())),
        "perfect" => Ok(None),
        other => Err(SimError::Invalid(format!(
            "{other:?} is not known; use \"hg1700\", \"mems\" or \"perfect\""
        ))),
    }
}

fn default_descent() -> f64 {
    8.0
}
fn default_level() -> f64 {
    10.0
}
fn default_agl() -> f64 {
    500.0
}

/// The profile families.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ProfileKind {
    /// Level at 4,100 ft AGL and 160 KIAS, push-over, descent to 500 ft AGL.
    Approach,
    /// Level at `agl_ft` and 120 KIAS.
    Cruise,
}

/// A wing rock or pitch rap.
#[derive(Clone, Copy, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OscillationSpec {
    /// Peak angle, degrees.
    pub amplitude_deg: f64,
    /// Period, seconds.
    pub period_s: f64,
    /// Cycles before the fade.
    pub cycles: f64,
}

/// The IMU of the scenario.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImuSpec {
    /// `hg1700` (thesis table 3.1), `mems` (`ImuErrorModel::mems`) or `perfect`.
    #[serde(default = "default_grade")]
    pub grade: String,
    /// Sample rate, Hz.
    #[serde(default = "default_rate")]
    pub rate_hz: f64,
}

fn default_grade() -> String {
    "hg1700".into()
}
fn default_rate() -> f64 {
    100.0
}

impl Default for ImuSpec {
    fn default() -> Self {
        Self {
            grade: default_grade(),
            rate_hz: default_rate(),
        }
    }
}

/// Handoff errors as written in the scenario; each absent sigma keeps its default.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HandoffSpec {
    /// Position, north east down, metres.
    pub sigma_pos_ned_m: Option<[f64; 3]>,
    /// Velocity, m/s.
    pub sigma_vel_ned_mps: Option<[f64; 3]>,
    /// Tilt north, tilt east, heading, degrees.
    pub sigma_rpy_deg: Option<[f64; 3]>,
    /// Hand off the exact truth (the sigmas are still stated in `run.toml`): for checking
    /// that a perfect IMU replays to truth.
    #[serde(default)]
    pub exact: bool,
    /// Suites only: lost handoffs. Run k's horizontal position error is exactly
    /// `lost_by_m[k % len]` metres, in a direction drawn per run, stated with a north and east
    /// sigma of half of it (the error a 2-sigma one); the other errors are drawn as usual.
    #[serde(default)]
    pub lost_by_m: Vec<f64>,
}

impl HandoffSpec {
    /// The sigmas, each absent one at its default.
    pub fn sigmas(&self) -> HandoffSigmas {
        let d = HandoffSigmas::default();
        HandoffSigmas {
            pos_ned_m: self.sigma_pos_ned_m.unwrap_or(d.pos_ned_m),
            vel_ned_mps: self.sigma_vel_ned_mps.unwrap_or(d.vel_ned_mps),
            att_ned_deg: self.sigma_rpy_deg.unwrap_or(d.att_ned_deg),
        }
    }
}

impl Scenario {
    /// Parse and check a scenario; errors say which field is wrong.
    pub fn from_toml(text: &str) -> Result<Self, SimError> {
        let scenario: Scenario = toml::from_str(text)?;
        if scenario.format != SCENARIO_FORMAT {
            return Err(SimError::Invalid(format!(
                "format is {:?}; this vanspr reads {SCENARIO_FORMAT:?}",
                scenario.format
            )));
        }
        let p = &scenario.profile;
        if p.lat_deg.abs() > 85.0 || p.lon_deg.abs() > 180.0 {
            return Err(SimError::Invalid(format!(
                "profile lat_deg {} / lon_deg {} out of range (|lat| <= 85)",
                p.lat_deg, p.lon_deg
            )));
        }
        if p.kind == ProfileKind::Cruise && p.duration_s.is_none() {
            return Err(SimError::Invalid(
                "a cruise profile needs duration_s".into(),
            ));
        }
        if p.duration_s
            .is_some_and(|d| !(d > 0.0 && d <= 4.0 * 3600.0))
        {
            return Err(SimError::Invalid(
                "duration_s must be positive and at most 4 hours".into(),
            ));
        }
        if p.airspeed_kt
            .is_some_and(|kt| !(40.0..=350.0).contains(&kt))
        {
            return Err(SimError::Invalid(format!(
                "profile.airspeed_kt {} must be between 40 and 350 knots",
                p.airspeed_kt.unwrap_or(f64::NAN)
            )));
        }
        if !(scenario.imu.rate_hz >= 10.0 && scenario.imu.rate_hz <= 2000.0) {
            return Err(SimError::Invalid(format!(
                "imu.rate_hz {} must be between 10 and 2000",
                scenario.imu.rate_hz
            )));
        }
        scenario.imu_model()?;
        Ok(scenario)
    }

    fn imu_model(&self) -> Result<Option<ImuErrorModel>, SimError> {
        imu_grade(self.imu.grade.as_str()).map_err(|e| e.under("imu.grade"))
    }

    /// The run this scenario describes.
    pub fn run_spec(&self) -> Result<RunSpec, SimError> {
        let p = &self.profile;
        let mut profile = match p.kind {
            ProfileKind::Approach => FlightProfile::approach_at(
                p.lat_deg,
                p.lon_deg,
                p.ground_h_m,
                4100.0,
                p.airspeed_kt.unwrap_or(160.0),
                p.track_deg,
                p.descent_deg,
                p.level_s,
            ),
            ProfileKind::Cruise => FlightProfile::cruise_at(
                p.lat_deg,
                p.lon_deg,
                p.ground_h_m,
                p.agl_ft,
                p.airspeed_kt.unwrap_or(120.0),
                p.track_deg,
                p.duration_s.unwrap_or(60.0),
            ),
        };
        if let Some(cap) = p.duration_s {
            profile.duration_s = profile.duration_s.min(cap);
        }
        let oscillation = |o: &OscillationSpec| Oscillation {
            amplitude_deg: o.amplitude_deg,
            period_s: o.period_s,
            cycles: o.cycles,
        };
        profile.wing_rock = p.wing_rock.as_ref().map(oscillation);
        profile.pitch_rap = p.pitch_rap.as_ref().map(oscillation);
        profile.rebuild();
        if let Some(w) = p.wind {
            profile = profile.with_wind(w.wind()?)?;
        }
        let profile =
            profile.with_turbulence(p.turbulence, p.ground_h_m, LIGHT_AIRCRAFT_SPAN_M, self.seed);
        let mut spec = RunSpec::hg1700(&self.name, profile, self.seed);
        if let Some(l) = &self.landmarks {
            spec.landmarks = Some(l.sim_spec(p, self.seed)?);
        }
        spec.imu_errors = self.imu_model()?;
        spec.imu_rate_hz = self.imu.rate_hz;
        spec.baro = self.baro;
        if let Some(h) = &self.handoff {
            if !h.lost_by_m.is_empty() {
                return Err(SimError::Invalid(
                    "handoff.lost_by_m is for suites; a scenario states its sigmas".into(),
                ));
            }
            spec.handoff = h.sigmas();
            spec.exact_handoff = h.exact;
        }
        Ok(spec)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const APPROACH: &str = r#"
format = "vanspr-scenario/1"
name = "t"
seed = 3
[profile]
kind = "approach"
lat_deg = 35.0
lon_deg = -117.0
ground_h_m = 700.0
track_deg = 30.0
"#;

    #[test]
    fn a_minimal_approach_reads_with_thesis_defaults() {
        let s = Scenario::from_toml(APPROACH).expect("valid");
        let spec = s.run_spec().expect("spec");
        assert_eq!(spec.imu_rate_hz, 100.0);
        assert!(spec.imu_errors.is_some());
        assert_eq!(spec.profile.descent.map(|d| d.angle_deg), Some(8.0));
        // Light turbulence unless the scenario says otherwise.
        let calm = Scenario::from_toml(&APPROACH.replace(
            "track_deg = 30.0",
            "track_deg = 30.0\nturbulence = \"none\"",
        ))
        .expect("valid")
        .run_spec()
        .expect("spec");
        let rolled = |p: &FlightProfile| p.kinematics(20.0).w_eb_in_b.x.abs();
        assert!(rolled(&spec.profile) > 1e-4, "{}", rolled(&spec.profile));
        assert_eq!(rolled(&calm.profile), 0.0);
    }

    #[test]
    fn a_mems_grade_and_a_wind_are_read() {
        let text = APPROACH.replace(
            "track_deg = 30.0",
            "track_deg = 30.0\nwind = { from_deg = 270.0, speed_kt = 20.0 }",
        ) + "[imu]\ngrade = \"mems\"\n";
        let spec = Scenario::from_toml(&text)
            .expect("valid")
            .run_spec()
            .expect("spec");
        assert_eq!(spec.imu_errors, Some(ImuErrorModel::mems()));
        // 20 kt from the west on a 30-degree track: the nose turns left of the track.
        assert!(spec.profile.crab_deg < -3.0, "{}", spec.profile.crab_deg);
    }

    #[test]
    fn typos_and_bad_values_are_named() {
        let typo = APPROACH.replace("track_deg", "track");
        assert!(Scenario::from_toml(&typo)
            .expect_err("should be rejected")
            .to_string()
            .contains("track"));
        let grade = format!("{APPROACH}[imu]\ngrade = \"consumer\"\n");
        assert!(Scenario::from_toml(&grade)
            .expect_err("should be rejected")
            .to_string()
            .contains("consumer"));
        let gale = APPROACH.replace(
            "track_deg = 30.0",
            "track_deg = 30.0\nwind = { from_deg = 120.0, speed_kt = 400.0 }",
        );
        assert!(Scenario::from_toml(&gale)
            .expect("reads")
            .run_spec()
            .expect_err("should be rejected")
            .to_string()
            .contains("crosswind"));
        let cruise = APPROACH.replace("\"approach\"", "\"cruise\"");
        assert!(Scenario::from_toml(&cruise)
            .expect_err("should be rejected")
            .to_string()
            .contains("duration_s"));
    }
}
