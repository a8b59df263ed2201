//! The known-points straight suite (`vanspr-bench straight-points`): straight cruises and
//! an approach at 75-130 m/s over known points, with the thesis's stamp latency (mean 77 ms,
//! per-frame jitter 44 ms, each flight's mean drawn with 15 ms) or a fixed 50 ms, in calm air
//! and in light turbulence. Each run is flown twice, as a user would:
//! - uncalibrated: `timeshift_cam_imu` and `timestamp_jitter_s` removed from the log's
//!   `cam0/sensor.yaml`, so the offset and the jitter are learned from the flight alone;
//! - calibrated: with the file `vanspr calibrate` wrote from one manoeuvring flight of the same
//!   camera (a four-cycle wing rock), installed as the log's `cam0/sensor.yaml`; for the thesis
//!   camera with `--between-flights-sigma-s 0.015`, since another flight's mean differs.
//!
//! Everything goes through the `vanspr` binary (`sim`, `calibrate`, `fly --update landmarks`).

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::Context;
use serde_json::{json, Value};

use vanspr_campaign::job::run_command;
use vanspr_campaign::score::offset_over_sigma;

/// The stamp latency of a camera.
#[derive(Clone, Copy, PartialEq)]
enum Latency {
    /// The thesis's: 77 ms mean, 44 ms per-frame jitter, 15 ms between flights.
    Thesis,
    /// A fixed 50 ms, the same on every frame and flight.
    Fixed50,
}

impl Latency {
    fn name(self) -> &'static str {
        match self {
            Self::Thesis => "thesis",
            Self::Fixed50 => "fixed50",
        }
    }

    fn landmark_keys(self) -> &'static str {
        match self {
            Self::Thesis => "",
            Self::Fixed50 => {
                "latency_mean_s = 0.05\nlatency_jitter_s = 0.0\nlatency_flight_sigma_s = 0.0\n"
            }
        }
    }

    fn between_flights_sigma_s(self) -> Option<&'static str> {
        match self {
            Self::Thesis => Some("0.015"),
            Self::Fixed50 => None,
        }
    }
}

/// One straight flight: its profile keys.
struct Profile {
    name: &'static str,
    keys: &'static str,
}

const PROFILES: [Profile; 3] = [
    Profile {
        name: "cruise140",
        keys: "kind = \"cruise\"\nagl_ft = 2000.0\nairspeed_kt = 140.0\nduration_s = 60.0\n",
    },
    Profile {
        name: "cruise190",
        keys: "kind = \"cruise\"\nagl_ft = 500.0\nairspeed_kt = 190.0\nduration_s = 60.0\n",
    },
    Profile {
        name: "descent235",
        keys: "kind = \"approach\"\nairspeed_kt = 235.0\ndescent_deg = 8.0\nlevel_s = 5.0\n",
    },
];

fn scenario(name: &str, seed: u64, profile: &str, turbulence: &str, latency: Latency) -> String {
    let track = (seed * 67) % 360;
    format!(
        "format = \"vanspr-scenario/1\"\nname = \"{name}\"\nseed = {seed}\n[profile]\n\
         lat_deg = 35.68\nlon_deg = -120.75\nground_h_m = 250.0\ntrack_deg = {track}.0\n\
         turbulence = \"{turbulence}\"\n{profile}[imu]\ngrade = \"hg1700\"\n[landmarks]\n{}",
        latency.landmark_keys()
    )
}

/// `vanspr sim` of `text` into `root/name`; the log's folder.
fn simulate(vanspr: &Path, root: &Path, name: &str, text: &str) -> anyhow::Result<PathBuf> {
    let file = root.join(format!("{name}.toml"));
    std::fs::write(&file, text).with_context(|| file.display().to_string())?;
    let log = root.join(name);
    run_command(
        Command::new(vanspr)
            .args(["sim", "--quiet", "--out"])
            .arg(&log)
            .arg(&file),
    )?;
    Ok(log)
}

/// Remove the lines of `log/cam0/sensor.yaml` that state a time offset or a jitter.
fn forget_the_offset(log: &Path) -> anyhow::Result<()> {
    let path = log.join("cam0/sensor.yaml");
    let text = std::fs::read_to_string(&path).with_context(|| path.display().to_string())?;
    let kept: String = text
        .lines()
        .filter(|l| !l.starts_with("timeshift_cam_imu") && !l.starts_with("timestamp_jitter_s"))
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(&path, kept).with_context(|| path.display().to_string())
}

fn fly(vanspr: &Path, log: &Path, out: &Path) -> anyhow::Result<Value> {
    run_command(
        Command::new(vanspr)
            .args(["fly", "--update", "landmarks", "--quiet", "--log"])
            .arg(log)
            .arg("--out")
            .arg(out),
    )?;
    let path = out.join("summary.json");
    let text = std::fs::read_to_string(&path).with_context(|| path.display().to_string())?;
    Ok(serde_json::from_str(&text)?)
}

/// A calibration file for `latency`'s camera from one wing-rock flight.
fn calibrate(vanspr: &Path, root: &Path, latency: Latency) -> anyhow::Result<PathBuf> {
    let name = format!("calibration-{}", latency.name());
    let rock = "kind = \"cruise\"\nagl_ft = 2000.0\nairspeed_kt = 140.0\nduration_s = 60.0\n\
                wing_rock = { amplitude_deg = 10.0, period_s = 4.0, cycles = 4.0 }\n";
    let log = simulate(
        vanspr,
        root,
        &name,
        &scenario(&name, 4900, rock, "light", latency),
    )?;
    forget_the_offset(&log)?;
    let file = root.join(format!("{name}.yaml"));
    let mut cmd = Command::new(vanspr);
    cmd.args(["calibrate", "--quiet", "--log"])
        .arg(&log)
        .arg("--out")
        .arg(&file);
    if let Some(s) = latency.between_flights_sigma_s() {
        cmd.args(["--between-flights-sigma-s", s]);
    }
    run_command(&mut cmd)?;
    Ok(file)
}

/// One flown run's endgame figures.
struct Flown {
    along: f64,
    cross: f64,
    vertical: f64,
    spherical: f64,
    sigma_along: f64,
    sigma_cross: f64,
    sigma_vertical: f64,
    floor_along: f64,
    offset_over_sigma: f64,
    map_floor: f64,
    speed: f64,
}

fn figures(s: &Value) -> Flown {
    let num = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
    let floor = &s["endgame_floor"];
    Flown {
        along: num(&s["endgame"]["along_track_m"]),
        cross: num(&s["endgame"]["cross_track_m"]),
        vertical: num(&s["endgame"]["vertical_m"]),
        spherical: num(&s["endgame"]["spherical_m"]),
        sigma_along: num(&s["endgame_sigma"]["along_track_m"]),
        sigma_cross: num(&s["endgame_sigma"]["cross_track_m"]),
        sigma_vertical: num(&s["endgame_sigma"]["vertical_m"]),
        floor_along: num(&floor["along_track_m"]),
        offset_over_sigma: offset_over_sigma(s).unwrap_or(f64::NAN),
        // What no camera can see: the map's true shift and the terrain's vertical bias.
        map_floor: num(&floor["map_shift_along_track_m"])
            .hypot(num(&floor["cross_track_m"]))
            .hypot(num(&floor["vertical_m"])),
        speed: num(&floor["speed_mps"]),
    }
}

impl Flown {
    /// The endgame's squared error over the filter's own endgame sigmas, along track, across
    /// it and down (their correlation left out).
    fn position_nees(&self) -> f64 {
        (self.along / self.sigma_along).powi(2)
            + (self.cross / self.sigma_cross).powi(2)
            + (self.vertical / self.sigma_vertical).powi(2)
    }

    /// The spherical error the filter's own sigmas expect: E|e| for e ~ N(0, diag(σ²)).
    fn expected_spherical(&self) -> f64 {
        expected_length([self.sigma_along, self.sigma_cross, self.sigma_vertical])
    }
}

/// E|e| for a zero-mean Gaussian e with independent axes of these sigmas, by a product rule
/// over ±6 sigma (81 nodes an axis, weights the normal density's, normalized), within 0.5 %.
fn expected_length(sigmas: [f64; 3]) -> f64 {
    const NODES: usize = 81;
    let x: Vec<f64> = (0..NODES)
        .map(|i| -6.0 + 12.0 * i as f64 / (NODES - 1) as f64)
        .collect();
    let w: Vec<f64> = x.iter().map(|x| (-0.5 * x * x).exp()).collect();
    let total: f64 = w.iter().sum();
    let w: Vec<f64> = w.iter().map(|w| w / total).collect();
    let mut mean = 0.0;
    for (xa, wa) in x.iter().zip(&w) {
        for (xb, wb) in x.iter().zip(&w) {
            for (xc, wc) in x.iter().zip(&w) {
                let e = ((xa * sigmas[0]).powi(2)
                    + (xb * sigmas[1]).powi(2)
                    + (xc * sigmas[2]).powi(2))
                .sqrt();
                mean += wa * wb * wc * e;
            }
        }
    }
    mean
}

struct Case {
    name: String,
    latency: Latency,
    log: PathBuf,
}

/// Fly the suite and print its tables; the results for `bench/results.json`.
pub fn run_suite(vanspr: &Path) -> anyhow::Result<Value> {
    let root = PathBuf::from("build/bench/straight-points");
    std::fs::create_dir_all(&root)?;
    let calibrations = [
        (Latency::Thesis, calibrate(vanspr, &root, Latency::Thesis)?),
        (
            Latency::Fixed50,
            calibrate(vanspr, &root, Latency::Fixed50)?,
        ),
    ];
    let mut cases = Vec::new();
    for (p, profile) in PROFILES.iter().enumerate() {
        for (l, latency) in [Latency::Thesis, Latency::Fixed50].into_iter().enumerate() {
            for (t, turbulence) in ["none", "light"].into_iter().enumerate() {
                let seed = 5000 + (p * 4 + l * 2 + t) as u64;
                let name = format!("{}-{}-{}", profile.name, latency.name(), turbulence);
                let text = scenario(&name, seed, profile.keys, turbulence, latency);
                let log = simulate(vanspr, &root, &name, &text)?;
                forget_the_offset(&log)?;
                cases.push(Case { name, latency, log });
            }
        }
    }
    let flown = two_at_a_time(&cases, |case| {
        let plain = fly(vanspr, &case.log, &case.log.with_extension("out"))?;
        let file = &calibrations
            .iter()
            .find(|(l, _)| *l == case.latency)
            .expect("a calibration per latency")
            .1;
        let calibrated_log = case.log.with_extension("calibrated");
        crate::faults::copy_log(&case.log, &calibrated_log)?;
        std::fs::copy(file, calibrated_log.join("cam0/sensor.yaml"))?;
        let calibrated = fly(
            vanspr,
            &calibrated_log,
            &calibrated_log.with_extension("calibrated-out"),
        )?;
        Ok((figures(&plain), figures(&calibrated)))
    });
    let flown: Vec<(Flown, Flown)> = flown.into_iter().collect::<anyhow::Result<_>>()?;
    let mut results = print_tables(&cases, &flown);
    results["monte_carlo"] = json!([
        monte_carlo(vanspr, &root, "none")?,
        monte_carlo(vanspr, &root, "light")?
    ]);
    Ok(results)
}

/// `work` on each of `items`, in order, two at a time (this machine's two cores; each flight
/// is single-threaded).
fn two_at_a_time<T: Sync, R: Send>(
    items: &[T],
    work: impl Fn(&T) -> anyhow::Result<R> + Sync,
) -> Vec<anyhow::Result<R>> {
    std::thread::scope(|scope| {
        let work = &work;
        let handles: Vec<_> = items
            .chunks(items.len().div_ceil(2).max(1))
            .map(|chunk| scope.spawn(move || chunk.iter().map(work).collect::<Vec<_>>()))
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().expect("a flying thread"))
            .collect()
    })
}

/// One state's NEES over runs: the mean of its squared normalized errors.
fn nees(normalized: &[f64]) -> f64 {
    normalized.iter().map(|z| z * z).sum::<f64>() / normalized.len().max(1) as f64
}

/// Seeds of the Monte Carlo of the suite's weakest case.
const MONTE_CARLO_RUNS: u64 = 20;

/// The fast, low cruise with the thesis's jittered latency, uncalibrated, flown over
/// `MONTE_CARLO_RUNS` seeds in `turbulence` ("none" or "light"). In calm air it is the suite's
/// weakest case: the offset is seen only through the along-track error it shares with the
/// handoff's position and the map's shift. In light turbulence the rotations show it. Whether
/// the offset is consistent is a property of the distribution, so it is judged by NEES over
/// the seeds and by the count of runs beyond 3 sigma against the count an honest filter gives.
fn monte_carlo(vanspr: &Path, root: &Path, turbulence: &str) -> anyhow::Result<Value> {
    let root = root.join("monte-carlo");
    std::fs::create_dir_all(&root)?;
    let profile = &PROFILES[1];
    let logs: Vec<PathBuf> = (0..MONTE_CARLO_RUNS)
        .map(|k| {
            let name = format!("{}-thesis-{turbulence}-{k:02}", profile.name);
            let text = scenario(&name, 6000 + k, profile.keys, turbulence, Latency::Thesis);
            let log = simulate(vanspr, &root, &name, &text)?;
            forget_the_offset(&log)?;
            Ok(log)
        })
        .collect::<anyhow::Result<_>>()?;
    let flown = two_at_a_time(&logs, |log| {
        Ok(figures(&fly(vanspr, log, &log.with_extension("out"))?))
    });
    let flown: Vec<Flown> = flown.into_iter().collect::<anyhow::Result<_>>()?;
    let n = flown.len();
    let offset: Vec<f64> = flown.iter().map(|f| f.offset_over_sigma).collect();
    let along: Vec<f64> = flown.iter().map(|f| f.along / f.sigma_along).collect();
    let band = vanspr_ukf::anees_band_95(1, n.max(1));
    let beyond = offset.iter().filter(|z| z.abs() >= 3.0).count();
    let worst = offset.iter().fold(0.0f64, |w, z| w.max(z.abs()));
    let mean_offset = offset.iter().sum::<f64>() / n as f64;
    println!();
    println!(
        "Monte Carlo of {} uncalibrated over {n} seeds (thesis latency, turbulence {turbulence})",
        profile.name
    );
    println!(
        "  offset NEES {:.2} (95 % band [{:.2}, {:.2}]), mean error {mean_offset:+.2} σ, \
         worst {worst:.2} σ, {beyond}/{n} runs beyond 3 σ (an honest filter: {:.2} expected); \
         along-track NEES {:.2}",
        nees(&offset),
        band.0,
        band.1,
        n as f64 * 0.0027,
        nees(&along)
    );
    Ok(json!({
        "profile": profile.name,
        "turbulence": turbulence,
        "runs": n,
        "offset_error_over_sigma": offset,
        "offset_nees": nees(&offset),
        "band": [band.0, band.1],
        "beyond_3_sigma": beyond,
        "along_track_nees": nees(&along),
    }))
}

fn print_tables(cases: &[Case], flown: &[(Flown, Flown)]) -> Value {
    println!();
    println!("Known-points straight suite: no manoeuvre, HG1700, 3 fps, endgame metres");
    println!(
        "  uncalibrated: no timeshift_cam_imu or jitter stated; calibrated: the file of one \
         wing-rock flight"
    );
    println!(
        "  {:<26} {:>5} | {:>7} {:>7} {:>6} {:>7} {:>7} {:>6} | {:>7} {:>7} {:>7}",
        "run",
        "v m/s",
        "along",
        "σ along",
        "a/σ",
        "cross",
        "vert",
        "τ/σ",
        "cal a",
        "floor",
        "a/floor"
    );
    let mut rows = Vec::new();
    let (mut within_sigma, mut offset_ok, mut within_floor) = (0, 0, 0);
    for (case, (plain, cal)) in cases.iter().zip(flown) {
        let along_over_sigma = plain.along.abs() / plain.sigma_along;
        let cal_limit = (1.2 * cal.floor_along).max(1.0);
        within_sigma += usize::from(along_over_sigma <= 3.0);
        offset_ok += usize::from(plain.offset_over_sigma.abs() < 3.0);
        within_floor += usize::from(cal.along.abs() <= cal_limit);
        println!(
            "  {:<26} {:>5.0} | {:>7.2} {:>7.2} {:>6.2} {:>7.2} {:>7.2} {:>+6.2} | {:>7.2} {:>7.2} {:>7.2}",
            case.name,
            plain.speed,
            plain.along,
            plain.sigma_along,
            along_over_sigma,
            plain.cross,
            plain.vertical,
            plain.offset_over_sigma,
            cal.along,
            cal.floor_along,
            cal.along.abs() / cal.floor_along.max(1.0 / 1.2),
        );
        rows.push(json!({
            "run": case.name,
            "speed_mps": plain.speed,
            "uncalibrated": { "along_track_m": plain.along, "along_track_sigma_m": plain.sigma_along, "cross_track_m": plain.cross, "vertical_m": plain.vertical, "spherical_m": plain.spherical, "time_offset_error_over_sigma": plain.offset_over_sigma },
            "calibrated": { "along_track_m": cal.along, "floor_along_track_m": cal.floor_along, "cross_track_m": cal.cross, "vertical_m": cal.vertical, "spherical_m": cal.spherical, "time_offset_error_over_sigma": cal.offset_over_sigma },
        }));
    }
    let n = cases.len();
    let mean = |f: &dyn Fn(&(Flown, Flown)) -> f64| flown.iter().map(f).sum::<f64>() / n as f64;
    let (plain_sph, cal_sph, map_floor) = (
        mean(&|r| r.0.spherical),
        mean(&|r| r.1.spherical),
        mean(&|r| r.0.map_floor),
    );
    println!(
        "  uncalibrated: |along| within 3 σ on {within_sigma}/{n}, |τ error| under 3 σ on \
         {offset_ok}/{n}; calibrated: |along| within max(1.2 floor, 1 m) on {within_floor}/{n}"
    );
    let offset_consistency = offset_consistency(cases, flown);
    println!(
        "  mean spherical: uncalibrated {plain_sph:.2} m, calibrated {cal_sph:.2} m, against \
         {map_floor:.2} m of map shift and vertical bias (ratios {:.2}, {:.2}; criterion 1.15)",
        plain_sph / map_floor,
        cal_sph / map_floor
    );
    // What an honest filter's own sigmas expect of the same mean: the criterion can only be
    // met where they allow it.
    let (plain_expected, cal_expected) = (
        mean(&|r| r.0.expected_spherical()),
        mean(&|r| r.1.expected_spherical()),
    );
    let (plain_nees, cal_nees) = (
        mean(&|r| r.0.position_nees()),
        mean(&|r| r.1.position_nees()),
    );
    let band = vanspr_ukf::anees_band_95(3, n.max(1));
    println!(
        "  the filter's own endgame sigmas expect {plain_expected:.2} m uncalibrated and \
         {cal_expected:.2} m calibrated; position NEES over the runs {plain_nees:.2} and \
         {cal_nees:.2} (3 states, 95 % band [{:.2}, {:.2}])",
        band.0, band.1
    );
    json!({
        "runs": rows,
        "uncalibrated_along_within_3_sigma": within_sigma,
        "uncalibrated_offset_within_3_sigma": offset_ok,
        "calibrated_along_within_floor": within_floor,
        "count": n,
        "offset_nees": offset_consistency,
        "mean_spherical_m": { "uncalibrated": plain_sph, "calibrated": cal_sph, "map_shift_and_vertical_bias": map_floor },
        "expected_by_own_sigmas_m": { "uncalibrated": plain_expected, "calibrated": cal_expected },
        "position_nees": { "uncalibrated": plain_nees, "calibrated": cal_nees, "band": [band.0, band.1] },
    })
}

/// The uncalibrated offset's NEES over the runs (one state), by latency model and over all:
/// the mean (error / sigma)² against its 95 % band, printed.
fn offset_consistency(cases: &[Case], flown: &[(Flown, Flown)]) -> Vec<Value> {
    let offset_nees = |keep: &dyn Fn(&Case) -> bool| {
        let z: Vec<f64> = cases
            .iter()
            .zip(flown)
            .filter(|(c, _)| keep(c))
            .map(|(_, (plain, _))| plain.offset_over_sigma)
            .collect();
        (nees(&z), vanspr_ukf::anees_band_95(1, z.len().max(1)))
    };
    let mut out = Vec::new();
    for (label, latency) in [
        ("thesis", Some(Latency::Thesis)),
        ("fixed50", Some(Latency::Fixed50)),
        ("all", None),
    ] {
        let (nees, band) = offset_nees(&|c| latency.is_none_or(|l| c.latency == l));
        println!(
            "  uncalibrated offset NEES, {label} latency: {nees:.2} (95 % band [{:.2}, {:.2}])",
            band.0, band.1
        );
        out.push(json!({ "latency": label, "nees": nees, "band": [band.0, band.1] }));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::expected_length;

    /// Known answers, to the rule's 0.5 %: one axis, E|x| = σ sqrt(2/π); three equal axes,
    /// 2σ sqrt(2/π).
    #[test]
    fn the_expected_length_of_a_gaussian_error() {
        let one = expected_length([2.0, 0.0, 0.0]);
        let exact_one = 2.0 * (2.0 / std::f64::consts::PI).sqrt();
        assert!(
            (one / exact_one - 1.0).abs() < 5e-3,
            "{one} against {exact_one}"
        );
        let three = expected_length([1.5, 1.5, 1.5]);
        let exact = 2.0 * 1.5 * (2.0 / std::f64::consts::PI).sqrt();
        assert!(
            (three / exact - 1.0).abs() < 5e-3,
            "{three} against {exact}"
        );
    }
}
