//! Suites (`vanspr sim SUITE.toml`): the thesis's test matrix of table 4.2 as approach runs
//! over the sites of a world, each run with rendered camera frames (docs/scenario.md).

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;
use vanspr_geodesy::{Geodetic, LocalTangentFrame};
use vanspr_runlog::CameraStream;
use vanspr_world::World;

use crate::frames::{simulate_frames, FrameRun, FrameSimSpec};
use crate::profile::{FlightProfile, Oscillation};
use crate::run::{simulate_run, RunSpec, SimulatedRun};
use crate::scenario::{imu_grade, HandoffSpec, WindSpec};
use crate::turbulence::{TurbulenceLevel, LIGHT_AIRCRAFT_SPAN_M};
use crate::SimError;

/// The `format` of suite files.
pub const SUITE_FORMAT: &str = "vanspr-suite/1";

/// A suite as written in TOML.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Suite {
    /// Always [`SUITE_FORMAT`].
    pub format: String,
    /// Suite name.
    pub name: String,
    /// Seed; run k uses seed + k.
    pub seed: u64,
    /// The world package the frames are rendered from, relative to the suite file.
    pub world: PathBuf,
    /// Run-in headings from each site's reference axis, degrees (thesis: 0, 30, 45).
    pub headings_deg: Vec<f64>,
    /// The approach flown at every site (a suite has this or `cruise`).
    #[serde(default)]
    pub approach: Option<ApproachSpec>,
    /// The cruise flown past every site (thesis table 4.1).
    #[serde(default)]
    pub cruise: Option<CruiseSpec>,
    /// IMU grade of every run: `hg1700` (default) or `mems`.
    #[serde(default)]
    pub imu: Option<String>,
    /// A constant wind over every run (none: calm).
    #[serde(default)]
    pub wind: Option<WindSpec>,
    /// Whether runs open with a manoeuvre (even runs a 10-degree wing rock, odd runs a pitch
    /// rap; default true): `false` flies every run straight, where only the small rotations of
    /// the flight itself separate the camera's time offset from position.
    #[serde(default = "manoeuvres_by_default")]
    pub manoeuvres: bool,
    /// Dryden turbulence over every run: `none`, `light` (the default), `moderate`, `severe`.
    #[serde(default)]
    pub turbulence: TurbulenceLevel,
    /// Handoff error sigmas of every run (absent ones at their defaults); each run draws its
    /// own errors from them.
    pub handoff: Option<HandoffSpec>,
    /// A barometer on every run (`[baro]`), if any.
    #[serde(default)]
    pub baro: Option<crate::baro::BaroSimSpec>,
    /// The camera's depression below the nose, degrees (default the thesis's 12.5, whose
    /// field reaches the horizon in level flight; a steeper camera sees a bounded footprint).
    #[serde(default)]
    pub camera_depression_deg: Option<f64>,
    /// The sites.
    pub site: Vec<SiteSpec>,
}

fn manoeuvres_by_default() -> bool {
    true
}

/// The thesis's excitation (4.3.3) at the start of run `k`: a 10-degree wing rock on even runs,
/// a 3-degree pitch rap on odd ones, one cycle each.
fn open_with_a_manoeuvre(profile: &mut FlightProfile, k: usize) {
    if k.is_multiple_of(2) {
        profile.wing_rock = Some(Oscillation {
            amplitude_deg: 10.0,
            period_s: 4.0,
            cycles: 1.0,
        });
    } else {
        profile.pitch_rap = Some(Oscillation {
            amplitude_deg: 3.0,
            period_s: 3.0,
            cycles: 1.0,
        });
    }
}

/// The approach of every run, sized to the world's imagery.
#[derive(Clone, Copy, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ApproachSpec {
    /// Start height above the site, feet (the thesis: 4,100).
    pub start_agl_ft: f64,
    /// Descent angle, degrees.
    pub descent_deg: f64,
    /// Level flight before the push-over, seconds.
    pub level_s: f64,
    /// Distance short of the site where the run ends at 500 ft, metres: where the site sits
    /// about a quarter of the way down from the top of the image.
    pub end_standoff_m: f64,
    /// Cap on the run's length, seconds (the thesis's logs are 60 s): a capped run ends
    /// higher than 500 ft, still `end_standoff_m` short of the site.
    pub duration_s: Option<f64>,
}

/// The cruise of every run: level at `agl_ft` and 120 KIAS, ending `end_standoff_m` short of
/// the site.
#[derive(Clone, Copy, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CruiseSpec {
    /// Height above the site, feet (the thesis: 200, 500 or 2,000).
    pub agl_ft: f64,
    /// Length of the run, seconds.
    pub duration_s: f64,
    /// Distance short of the site where the run ends, metres.
    pub end_standoff_m: f64,
}

/// A site and its reference axis.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SiteSpec {
    /// Name.
    pub name: String,
    /// Local north of the world's origin, metres.
    pub north_m: f64,
    /// Local east, metres.
    pub east_m: f64,
    /// The site's reference axis, degrees from north.
    pub axis_deg: f64,
}

/// One run of a suite.
#[derive(Clone, Debug)]
pub struct SuiteRun {
    /// `<site>-<heading>`.
    pub name: String,
    /// The run.
    pub spec: RunSpec,
}

impl Suite {
    /// The runs named in `names` (all where None), in the suite's order; every name must be
    /// a run (a typo among several is not skipped in silence): else why not, with the
    /// suite's runs (`file` names the suite).
    pub fn select<'r>(
        runs: &'r [SuiteRun],
        names: Option<&[String]>,
        file: &std::path::Path,
    ) -> Result<Vec<&'r SuiteRun>, SimError> {
        let selected: Vec<&SuiteRun> = runs
            .iter()
            .filter(|r| names.is_none_or(|names| names.contains(&r.name)))
            .collect();
        let unknown: Vec<&str> = names
            .into_iter()
            .flatten()
            .filter(|name| runs.iter().all(|r| &r.name != *name))
            .map(String::as_str)
            .collect();
        if !unknown.is_empty() || selected.is_empty() {
            let all: Vec<&str> = runs.iter().map(|r| r.name.as_str()).collect();
            return Err(SimError::Invalid(format!(
                "no run of {} is named {}; its runs: {}",
                file.display(),
                unknown.join(", "),
                all.join(", ")
            )));
        }
        Ok(selected)
    }

    /// The frozen frame defaults with this suite's camera mount.
    pub fn frame_spec(&self) -> FrameSimSpec {
        let mut frames = FrameSimSpec::frozen();
        if let Some(depression_deg) = self.camera_depression_deg {
            frames.rig.nominal_mount.rot_s_to_b =
                crate::rig::forward_camera_rotation(depression_deg);
        }
        frames
    }

    /// `suite.json` beside the runs in `out`: their names and the hash of the frozen
    /// difficulty defaults `frames`.
    pub fn write_index(
        &self,
        out: &std::path::Path,
        frames: &FrameSimSpec,
    ) -> Result<(), vanspr_runlog::Error> {
        let index = serde_json::json!({ "suite": self.name, "seed": self.seed, "difficulty_hash": format!("{:08x}", crc32fast::hash(frames.describe().as_bytes())) });
        let text = serde_json::to_string_pretty(&index).unwrap_or_default() + "\n";
        vanspr_runlog::write_atomically(&out.join("suite.json"), text.as_bytes())
    }

    /// Parse and check a suite.
    pub fn from_toml(text: &str) -> Result<Self, SimError> {
        let suite: Suite = toml::from_str(text)?;
        if suite.format != SUITE_FORMAT {
            return Err(SimError::Invalid(format!(
                "format is {:?}; this vanspr reads {SUITE_FORMAT:?}",
                suite.format
            )));
        }
        match (suite.approach, suite.cruise) {
            (Some(a), None) => {
                if !(a.start_agl_ft > 500.0
                    && a.descent_deg > 0.5
                    && a.descent_deg < 20.0
                    && a.level_s >= 0.0
                    && a.end_standoff_m >= 0.0
                    && a.duration_s.is_none_or(|d| d > 1.0))
                {
                    return Err(SimError::Invalid("approach: start_agl_ft must exceed 500, descent_deg lie in (0.5, 20), level_s and end_standoff_m be non-negative, duration_s exceed 1".into()));
                }
            }
            (None, Some(c)) => {
                if !(c.agl_ft >= 50.0 && c.duration_s > 1.0 && c.end_standoff_m >= 0.0) {
                    return Err(SimError::Invalid("cruise: agl_ft must be at least 50, duration_s over 1 and end_standoff_m non-negative".into()));
                }
            }
            _ => {
                return Err(SimError::Invalid(
                    "a suite has exactly one of [approach] and [cruise]".into(),
                ))
            }
        }
        if suite
            .camera_depression_deg
            .is_some_and(|d| !(0.0..=90.0).contains(&d))
        {
            return Err(SimError::Invalid(
                "camera_depression_deg must lie in [0, 90] degrees below the nose".into(),
            ));
        }
        if suite.site.is_empty() || suite.headings_deg.is_empty() {
            return Err(SimError::Invalid(
                "a suite needs at least one [[site]] and one heading".into(),
            ));
        }
        Ok(suite)
    }

    /// The suite's profile flown on `track_deg` through `wind`, started back along the track so
    /// that it ends its standoff short of the site at `site_geo`.
    fn profile_toward(
        &self,
        site_geo: &Geodetic,
        track_deg: f64,
        wind: crate::profile::Wind,
    ) -> Result<FlightProfile, SimError> {
        let profile_from = |lat_deg: f64, lon_deg: f64| -> Result<FlightProfile, SimError> {
            let calm = match (self.approach, self.cruise) {
                (Some(a), _) => {
                    let mut p = FlightProfile::approach_from(
                        lat_deg,
                        lon_deg,
                        site_geo.h_m,
                        a.start_agl_ft,
                        track_deg,
                        a.descent_deg,
                        a.level_s,
                    );
                    if let Some(cap) = a.duration_s {
                        p.duration_s = p.duration_s.min(cap);
                        p.rebuild();
                    }
                    p
                }
                (None, Some(c)) => FlightProfile::cruise(
                    lat_deg,
                    lon_deg,
                    site_geo.h_m,
                    c.agl_ft,
                    track_deg,
                    c.duration_s,
                ),
                (None, None) => {
                    return Err(SimError::Invalid(
                        "a suite needs [approach] or [cruise]".into(),
                    ))
                }
            };
            calm.with_wind(wind)
        };
        let profile = profile_from(site_geo.lat_deg(), site_geo.lon_deg())?;
        // Slide the start back along the track so that the run ends short of the site.
        let end = profile.geodetic_at(profile.duration_s);
        let site_frame = LocalTangentFrame::new(*site_geo);
        let run_length_m = site_frame.ned_of(&end).xy().norm();
        let dir = Vector3::new(
            track_deg.to_radians().cos(),
            track_deg.to_radians().sin(),
            0.0,
        );
        let start = site_frame.geodetic_of(&(-(run_length_m + self.end_standoff_m()) * dir));
        profile_from(start.lat_deg(), start.lon_deg())
    }

    /// Every run: sites in order, each at every heading. Odd runs start with a wing rock and
    /// even runs with a pitch rap (4.3.3).
    pub fn runs(&self, world: &World) -> Result<Vec<SuiteRun>, SimError> {
        let o = world.metadata.origin;
        let frame = LocalTangentFrame::new(Geodetic::from_degrees(o[0], o[1], o[2]));
        let wind = self.wind.map(|w| w.wind()).transpose()?.unwrap_or_default();
        let imu_errors =
            imu_grade(self.imu.as_deref().unwrap_or("hg1700")).map_err(|e| e.under("imu"))?;
        let mut runs = Vec::new();
        for site in &self.site {
            let down = world
                .terrain_down_at(site.north_m, site.east_m)
                .ok_or_else(|| {
                    SimError::Invalid(format!(
                        "site {:?} at N {} E {} is off the world's terrain",
                        site.name, site.north_m, site.east_m
                    ))
                })?;
            let site_geo = frame.geodetic_of(&Vector3::new(site.north_m, site.east_m, down));
            for heading in &self.headings_deg {
                let k = runs.len();
                let track_deg = (site.axis_deg + heading).rem_euclid(360.0);
                let mut profile = self.profile_toward(&site_geo, track_deg, wind)?;
                if self.manoeuvres {
                    open_with_a_manoeuvre(&mut profile, k);
                }
                profile.rebuild();
                let profile = profile.with_turbulence(
                    self.turbulence,
                    site_geo.h_m,
                    LIGHT_AIRCRAFT_SPAN_M,
                    self.seed + k as u64,
                );
                let lost_by_m = self
                    .handoff
                    .as_ref()
                    .and_then(|h| h.lost_by_m.get(k % h.lost_by_m.len().max(1)).copied());
                let name = match lost_by_m {
                    Some(metres) => format!("{}-{:02.0}-lost{metres:.0}", site.name, heading),
                    None => format!("{}-{:02.0}", site.name, heading),
                };
                let mut spec = RunSpec::hg1700(&name, profile, self.seed + k as u64);
                spec.imu_errors = imu_errors;
                spec.baro = self.baro;
                if let Some(h) = &self.handoff {
                    spec.handoff = h.sigmas();
                    spec.exact_handoff = h.exact;
                }
                if let Some(metres) = lost_by_m {
                    if !(metres > 0.0 && metres.is_finite()) {
                        return Err(SimError::Invalid(format!(
                            "handoff.lost_by_m holds {metres}: each must be a positive distance"
                        )));
                    }
                    spec.handoff.pos_ned_m[0] = metres / 2.0;
                    spec.handoff.pos_ned_m[1] = metres / 2.0;
                    spec.lost_by_m = Some(metres);
                }
                runs.push(SuiteRun {
                    name: name.clone(),
                    spec,
                });
            }
        }
        Ok(runs)
    }

    fn end_standoff_m(&self) -> f64 {
        match (self.approach, self.cruise) {
            (Some(a), _) => a.end_standoff_m,
            (None, Some(c)) => c.end_standoff_m,
            (None, None) => 0.0,
        }
    }

    /// The world package's path, resolved against the suite file's folder.
    pub fn world_path(&self, suite_file: &Path) -> PathBuf {
        suite_file
            .parent()
            .unwrap_or(Path::new("."))
            .join(&self.world)
    }
}

/// Simulate a run with camera frames rendered from `world`'s truth twin, and write it to
/// `out` (frames first, then the log). Deterministic per the run's seed.
///
/// The run is written whole into `<out>.partial` and then replaces `out`: a run simulated
/// again never keeps frames of the last one (their stamps differ, so they would lie unlisted
/// in `cam0/data`), and an interrupted one never leaves a half-written run under its name.
pub fn simulate_run_with_frames(
    spec: &RunSpec,
    world: &World,
    frames: &FrameSimSpec,
    out: &Path,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<(SimulatedRun, FrameRun), SimError> {
    let mut partial = out.as_os_str().to_owned();
    partial.push(".partial");
    let partial = std::path::PathBuf::from(partial);
    let io = |what: &'static str, path: &Path, source: std::io::Error| SimError::Io {
        path: path.to_path_buf(),
        what,
        source,
    };
    vanspr_runlog::may_simulate_into(out).map_err(SimError::Invalid)?;
    if partial.exists() {
        std::fs::remove_dir_all(&partial)
            .map_err(|e| io("remove a stale partial run", &partial, e))?;
    }
    let simulated = write_run_with_frames(spec, world, frames, &partial, progress)?;
    if out.exists() {
        std::fs::remove_dir_all(out).map_err(|e| io("replace the run", out, e))?;
    }
    std::fs::rename(&partial, out).map_err(|e| io("move the simulated run into place", out, e))?;
    Ok(simulated)
}

fn write_run_with_frames(
    spec: &RunSpec,
    world: &World,
    frames: &FrameSimSpec,
    out: &Path,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<(SimulatedRun, FrameRun), SimError> {
    let mut run = simulate_run(spec);
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed ^ 0x0F4A_3E55);
    let frame_run = simulate_frames(
        &spec.profile,
        spec.t0_ns,
        world,
        frames,
        &mut rng,
        &out.join("cam0/data"),
        progress,
    )?;
    run.log.camera = Some(CameraStream {
        sensor: frames
            .rig
            .sensor(-frames.latency.ground_mean_s, frames.latency.jitter_sd_s),
        frames: frame_run.frames.clone(),
        landmarks: None,
        landmark_accuracy: None,
    });
    if let Some(calibration) = run.log.truth.as_mut().and_then(|t| t.calibration.as_mut()) {
        calibration.timeshift_cam_imu_s = Some(-frame_run.flight_latency_s);
        calibration.camera_mount_rotation_deg =
            Some(frames.rig.misalignment_rad.map(f64::to_degrees).into());
        calibration.map_shift_ne_m = Some(frame_run.draw.ortho_shift_ne_m);
        calibration.dem_bias_m = Some(frame_run.draw.dem_bias_m);
    }
    run.log.write(out).map_err(SimError::Log)?;
    Ok((run, frame_run))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rig::CameraRig;

    const CRUISE: &str = "format = \"vanspr-suite/1\"\nname = \"t\"\nseed = 1\nworld = \"w.vw\"\nheadings_deg = [0.0]\n\n[cruise]\nagl_ft = 1000.0\nduration_s = 18.0\nend_standoff_m = 300.0\n\n[[site]]\nname = \"s\"\nnorth_m = 0.0\neast_m = 0.0\naxis_deg = 0.0\n";

    #[test]
    fn a_suite_mounts_its_camera_at_its_depression_and_the_thesis_one_by_default() {
        let thesis = Suite::from_toml(CRUISE).expect("valid").frame_spec();
        assert_eq!(thesis.rig.nominal_mount, CameraRig::thesis().nominal_mount);
        let text = CRUISE.replace(
            "headings_deg = [0.0]\n",
            "headings_deg = [0.0]\ncamera_depression_deg = 50.0\n",
        );
        let steep = Suite::from_toml(&text).expect("valid").frame_spec();
        // The optical axis (camera z) in body axes: 50 degrees below the nose, in the
        // body's x-z plane (z down).
        let axis = steep.rig.nominal_mount.rot_s_to_b * Vector3::z();
        let (cos, sin) = (50f64.to_radians().cos(), 50f64.to_radians().sin());
        assert!(
            (axis - Vector3::new(cos, 0.0, sin)).norm() < 1e-12,
            "{axis}"
        );
        assert_ne!(
            thesis.describe(),
            steep.describe(),
            "the mount is in the difficulty hash"
        );
        let wrong = CRUISE.replace(
            "headings_deg = [0.0]\n",
            "headings_deg = [0.0]\ncamera_depression_deg = 95.0\n",
        );
        assert!(
            matches!(Suite::from_toml(&wrong), Err(e) if e.to_string().contains("camera_depression_deg"))
        );
    }
}
