//! `make bench`: speed figures for VANSPR, each the median of interleaved repetitions so that
//! ratios come from one run on this shared machine. Writes `bench/results.json`.

use std::time::Instant;

use serde_json::json;
use vanspr_inertial::{ImuCorrections, Strapdown};
use vanspr_runlog::{ImuSample, RunLog};
use vanspr_sim::{
    simulate_run, FlightProfile, LandmarkSimSpec, RunSpec, SimulatedRun, SyntheticTerrain,
};
use vanspr_ukf::{initial_estimate, AugmentedPriors, StateLayout};

const REPETITIONS: usize = 7;
/// The suite `make bench` flies (its front ends side by side among them).
const SEED_REPLICA: &str = "scenarios/seed-replica.toml";

mod area_worlds;
mod elevation_windows;
mod faults;
mod front_ends;
mod live;
mod lost;
mod package_open;
mod scale;
mod straight_calibrated;
mod straight_points;
mod suite;
mod thesis;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn mechanize(log: &RunLog) -> f64 {
    let started = Instant::now();
    let model = log.imu.sensor.error_model();
    let (start, _) = initial_estimate(
        &log.run.init,
        &model,
        &StateLayout::core(),
        &AugmentedPriors::default(),
    )
    .expect("the simulated handoff is valid");
    let mut ins = Strapdown::new(start.nav, log.imu.sensor.t_bs, ImuCorrections::default());
    for row in &log.imu.samples {
        ins.step(row);
    }
    std::hint::black_box(ins.state());
    started.elapsed().as_secs_f64()
}

fn ukf_propagation(log: &RunLog, layout: &StateLayout, rows_per_step: usize) -> f64 {
    let mut ukf = vanspr_flight::propagator::start_filter(log, layout, &AugmentedPriors::default())
        .expect("filter");
    let started = Instant::now();
    for step in log.imu.samples.chunks(rows_per_step) {
        ukf.propagate(step);
    }
    std::hint::black_box(ukf.mean());
    started.elapsed().as_secs_f64()
}

fn simulate(spec: &RunSpec) -> (f64, SimulatedRun) {
    let started = Instant::now();
    let run = simulate_run(spec);
    (started.elapsed().as_secs_f64(), run)
}

/// Wall time of `vanspr fly` on a log, from its own summary.json (so process start-up and
/// log reading are in, as a user sees them).
fn fly_wall_s(
    vanspr: &std::path::Path,
    log: &std::path::Path,
    out: &std::path::Path,
    mode: &str,
) -> f64 {
    let status = std::process::Command::new(vanspr)
        .args([
            "fly",
            "--log",
            &log.to_string_lossy(),
            "--mode",
            mode,
            "--out",
            &out.to_string_lossy(),
            "--quiet",
        ])
        .status();
    match status {
        Ok(s) if s.success() => {
            let text = std::fs::read_to_string(out.join("summary.json")).unwrap_or_default();
            serde_json::from_str::<serde_json::Value>(&text)
                .ok()
                .and_then(|v| v["wall_time_s"].as_f64())
                .unwrap_or(f64::NAN)
        }
        _ => f64::NAN,
    }
}

/// The tight update's cost per frame against the points per frame: each log flown aided and
/// free-inertial side by side, the difference divided by the frames.
fn tight_update_costs() -> serde_json::Value {
    let vanspr = std::path::PathBuf::from("target/release/vanspr");
    if !vanspr.is_file() {
        eprintln!(
            "vanspr-bench: {} not built; skipping the tight-update timing",
            vanspr.display()
        );
        return serde_json::Value::Null;
    }
    println!();
    println!(
        "Tight landmark update, 40 s cruise at 2,000 ft, 3 fps (median of 3; vanspr fly wall time;"
    );
    println!("  per frame: aided minus ins, so the 28-state propagation is in it too)");
    println!(
        "  {:>8} {:>8} {:>14} {:>14} {:>16} {:>12}",
        "points", "frames", "aided [s]", "ins [s]", "extra [ms/frame]", "x real time"
    );
    let root = std::path::PathBuf::from("build/bench");
    let mut results = Vec::new();
    for points in [50usize, 150, 300] {
        let mut profile = FlightProfile::cruise(35.68, -120.75, 250.0, 2000.0, 60.0, 40.0);
        profile.rebuild();
        let mut spec = RunSpec::hg1700(&format!("bench-{points}"), profile, 3);
        let mut landmarks =
            LandmarkSimSpec::thesis_defaults(SyntheticTerrain::rolling(35.68, -120.75, 250.0, 3));
        landmarks.points_per_frame = points;
        spec.landmarks = Some(landmarks);
        let run = simulate_run(&spec);
        let frames = run.log.camera.as_ref().map_or(0, |c| c.frames.len());
        let log_dir = root.join(format!("run-{points}"));
        if let Err(e) = run.log.write(&log_dir) {
            eprintln!("vanspr-bench: {e}");
            continue;
        }
        let (mut aided, mut ins) = (vec![], vec![]);
        for _ in 0..3 {
            aided.push(fly_wall_s(
                &vanspr,
                &log_dir,
                &root.join(format!("out-{points}")),
                "aided",
            ));
            ins.push(fly_wall_s(
                &vanspr,
                &log_dir,
                &root.join(format!("ins-{points}")),
                "ins",
            ));
        }
        let (aided, ins) = (median(aided), median(ins));
        let per_frame_ms = (aided - ins) / frames as f64 * 1e3;
        println!(
            "  {points:>8} {frames:>8} {aided:>14.3} {ins:>14.3} {per_frame_ms:>16.2} {:>12.0}",
            40.0 / aided
        );
        results.push(json!({ "points_per_frame": points, "frames": frames, "aided_wall_s": aided, "ins_wall_s": ins, "update_ms_per_frame": per_frame_ms }));
    }
    serde_json::Value::Array(results)
}

/// Terrain meshing of the reference crop: rows and columns 176-1200 of the DTED tile at
/// three bounds, with the error verified at every post, beside hmm (pydelatin, its C++
/// triangulator built for Python) meshing the same heights in the same run.
fn meshing() -> serde_json::Value {
    let path = std::path::Path::new("tiles/dted1-n00e006/n00_e006_3arc_v2.dt1");
    let tile = match vworld::ingest::read_dted(path) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("vanspr-bench: skipping meshing: {e}");
            return serde_json::Value::Null;
        }
    };
    let Some(crop) = tile.crop(176, 176, 1025, 1025) else {
        return serde_json::Value::Null;
    };
    let bounds = [4.0, 1.0, 0.5];
    let hmm = hmm_meshing(&crop, &bounds);
    println!();
    println!("Terrain meshing, 1025 x 1025 DTED crop, beside hmm (pydelatin) in the same run (median of 3; each mesh's error checked at all 1,050,625 posts)");
    println!(
        "  {:>9} {:>10} {:>10} {:>12} {:>14} {:>12} {:>16} {:>12}",
        "bound m",
        "triangles",
        "time ms",
        "max error m",
        "hmm triangles",
        "hmm time ms",
        "hmm max error m",
        "time / hmm"
    );
    let mut out = Vec::new();
    for (k, bound) in bounds.into_iter().enumerate() {
        let mut times = Vec::new();
        let mut tin = None;
        for _ in 0..3 {
            let started = Instant::now();
            tin = Some(vworld::simplify::simplify(&crop, bound));
            times.push(started.elapsed().as_secs_f64());
        }
        let Some(tin) = tin else { continue };
        let (worst, covered) = vworld::simplify::verify_at_every_post(&crop, &tin);
        let t = median(times);
        let reference = hmm.as_ref().and_then(|h| h.get(k));
        let (hmm_triangles, hmm_s, hmm_error) = match reference {
            Some(r) => (
                r["triangles"].as_u64(),
                r["time_s"].as_f64(),
                r["verified_max_error_m"].as_f64(),
            ),
            None => (None, None, None),
        };
        println!(
            "  {bound:>9.1} {:>10} {:>10.0} {:>12.3} {:>14} {:>12} {:>16} {:>12}{}",
            tin.triangles.len(),
            t * 1e3,
            worst,
            hmm_triangles.map_or("-".into(), |n| n.to_string()),
            hmm_s.map_or("-".into(), |s| format!("{:.0}", s * 1e3)),
            hmm_error.map_or("-".into(), |e| format!("{e:.6}")),
            hmm_s.map_or("-".into(), |s| format!("{:.2}", t / s)),
            if covered { "" } else { "  (posts uncovered!)" }
        );
        out.push(json!({ "bound_m": bound, "triangles": tin.triangles.len(), "time_s": t, "max_error_m": worst, "all_posts_covered": covered, "hmm": reference }));
    }
    let manifest = std::path::Path::new("worlds/sao-tome/terrain.toml");
    let mut times = Vec::new();
    for _ in 0..3 {
        let started = Instant::now();
        if let Err(e) = vworld::build::build(manifest, &mut |_| {}) {
            eprintln!("vanspr-bench: {e}");
            break;
        }
        times.push(started.elapsed().as_secs_f64());
    }
    if !times.is_empty() {
        let t = median(times);
        println!(
            "  sample world {} (3 levels, 21 tiles, geoid): built in {:.2} s",
            manifest.display(),
            t
        );
        out.push(json!({ "world": manifest.display().to_string(), "build_s": t }));
    }
    serde_json::Value::Array(out)
}

/// hmm's meshes of `field` at `bounds` (median of 3 each), from pydelatin in the project's
/// Python (`make setup`); None, saying why, where it cannot run.
fn hmm_meshing(
    field: &vworld::ingest::Heightfield,
    bounds: &[f64],
) -> Option<Vec<serde_json::Value>> {
    let python = std::path::Path::new("build/python/bin/python");
    let heights =
        std::env::temp_dir().join(format!("vanspr-bench-crop-{}.f32", std::process::id()));
    let bytes: Vec<u8> = field
        .heights_m
        .iter()
        .flat_map(|h| h.to_le_bytes())
        .collect();
    if let Err(e) = std::fs::write(&heights, bytes) {
        eprintln!("vanspr-bench: hmm not run: {}: {e}", heights.display());
        return None;
    }
    let output = std::process::Command::new(python)
        .arg("tests/reference/hmm_mesh.py")
        .arg(&heights)
        .args([
            field.width.to_string(),
            field.height.to_string(),
            "3".into(),
        ])
        .args(bounds.iter().map(|b| b.to_string()))
        .output();
    let mut meshes = Vec::new();
    for k in 0..bounds.len() {
        let mesh =
            |part: &str| std::path::PathBuf::from(format!("{}.{k}.{part}", heights.display()));
        meshes.push((
            std::fs::read(mesh("vertices")),
            std::fs::read(mesh("triangles")),
        ));
        let _ = std::fs::remove_file(mesh("vertices"));
        let _ = std::fs::remove_file(mesh("triangles"));
    }
    let _ = std::fs::remove_file(&heights);
    match output {
        Ok(o) if o.status.success() => {
            let mut results: Vec<serde_json::Value> = serde_json::from_slice(&o.stdout).ok()?;
            // hmm's own error is measured in f32; its bound is verified here as ours is.
            for (result, mesh) in results.iter_mut().zip(meshes) {
                let (Ok(vertices), Ok(triangles)) = mesh else {
                    continue;
                };
                let floats = |b: &[u8]| -> Vec<f32> {
                    b.chunks_exact(4)
                        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                        .collect()
                };
                let tin = vworld::simplify::Tin {
                    vertices: floats(&vertices)
                        .chunks_exact(3)
                        .map(|v| [f64::from(v[0]), f64::from(v[1]), f64::from(v[2])])
                        .collect(),
                    triangles: triangles
                        .chunks_exact(12)
                        .map(|t| {
                            [0, 4, 8]
                                .map(|i| u32::from_le_bytes([t[i], t[i + 1], t[i + 2], t[i + 3]]))
                        })
                        .collect(),
                    max_error_m: f64::NAN,
                };
                let (worst, covered) = vworld::simplify::verify_at_every_post(field, &tin);
                result["verified_max_error_m"] = json!(worst);
                result["all_posts_covered"] = json!(covered);
            }
            Some(results)
        }
        Ok(o) => {
            eprintln!(
                "vanspr-bench: hmm not run: {}",
                String::from_utf8_lossy(&o.stderr)
                    .lines()
                    .last()
                    .unwrap_or("")
            );
            None
        }
        Err(e) => {
            eprintln!(
                "vanspr-bench: hmm not run: {}: {e} (make setup)",
                python.display()
            );
            None
        }
    }
}

/// The range world, built if missing, and a suite (`scenarios/seed-replica.toml` or
/// `scenarios/seed-cruise.toml`) flown over it.
/// The options every suite run of the bench flies with, after building the range world.
fn suite_options(suite_file: &str, first: Option<usize>) -> anyhow::Result<suite::SuiteOptions> {
    let world = std::path::Path::new("build/range.vw");
    let manifest = std::path::Path::new("worlds/range/range.toml");
    vworld::build::build_package(manifest, world)?;
    Ok(suite::SuiteOptions {
        suite: suite_file.into(),
        first,
        vanspr: std::env::var_os("VANSPR_BIN")
            .map_or_else(|| "target/release/vanspr".into(), Into::into),
        // Experiments: VANSPR_BENCH_MODES=ins,tight skips grid; VANSPR_BENCH_TIGHT_ARGS adds
        // fly arguments to tight. The numbers a note reports come without either. The
        // seed-replica suite flies the classic front end beside the tracking one, for
        // comparison.
        modes: std::env::var("VANSPR_BENCH_MODES")
            .unwrap_or_else(|_| match suite_file {
                SEED_REPLICA => "ins,grid,classic,tight".into(),
                _ => "ins,grid,tight".into(),
            })
            .split(',')
            .map(String::from)
            .collect(),
        tight_args: std::env::var("VANSPR_BENCH_TIGHT_ARGS")
            .map(|a| a.split_whitespace().map(String::from).collect())
            .unwrap_or_default(),
    })
}

fn run_suite(suite_file: &str, first: Option<usize>) -> anyhow::Result<serde_json::Value> {
    suite::run(&suite_options(suite_file, first)?)
}

/// The fault suite on the seed-replica suite's first `first` runs (default 3).
fn run_faults(first: Option<usize>) -> anyhow::Result<serde_json::Value> {
    faults::run(&suite_options(SEED_REPLICA, Some(first.unwrap_or(3)))?)
}

/// Merge `value` under `key` into bench/results.json, atomically.
fn write_results(key: &str, value: serde_json::Value) {
    let path = std::path::Path::new("bench/results.json");
    let mut results: serde_json::Value = std::fs::read_to_string(path)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or_else(|| json!({}));
    results[key] = value;
    let text = serde_json::to_string_pretty(&results).expect("json") + "\n";
    match vanspr_runlog::write_atomically(path, text.as_bytes()) {
        Ok(()) => println!("results written to {}", path.display()),
        Err(e) => eprintln!("vanspr-bench: cannot write results: {e}"),
    }
}

/// The vision step at the thesis camera's 800 x 533 on the sample range world: render one view
/// and a batch of 9 (the grid update), SIFT on a frame and a render, ratio matching, RANSAC PnP.
/// Null (with the reason on stderr) where it cannot run.
fn vision() -> serde_json::Value {
    match vision_timings() {
        Ok(value) => value,
        Err(e) => {
            eprintln!("vanspr-bench: skipping vision: {e:#}");
            serde_json::Value::Null
        }
    }
}

/// Medians of each stage of the vision step over `REPETITIONS`, seconds.
#[derive(Default)]
struct VisionTimes {
    render_1: Vec<f64>,
    render_9: Vec<f64>,
    sift_frame: Vec<f64>,
    sift_render: Vec<f64>,
    upsampled_frame: Vec<f64>,
    upsampled_render: Vec<f64>,
    match_pnp: Vec<f64>,
    inliers: usize,
}

/// Seconds `f` takes, beside its result.
fn timed<T>(f: impl FnOnce() -> T) -> (T, f64) {
    let started = Instant::now();
    let value = f();
    (value, started.elapsed().as_secs_f64())
}

fn vision_timings() -> anyhow::Result<serde_json::Value> {
    use nalgebra::Vector3;
    let manifest = std::path::Path::new("worlds/range/range.toml");
    let world = vworld::build::build_package(manifest, std::path::Path::new("build/range.vw"))?;
    let camera = vanspr_sim::CameraRig::thesis().camera;
    let mut renderer = vanspr_render::Renderer::new(&world, &camera.ideal(), Default::default())?;
    // An approach view of the tower site: 900 m short and 250 m above it, looking at it.
    let centre = Vector3::new(0.0, 0.0, world.terrain_down_at(0.0, 0.0).unwrap_or(0.0));
    let pose = |offset: Vector3<f64>| {
        let eye = centre + Vector3::new(-900.0, 0.0, -250.0) + offset;
        vanspr_render::ViewPose::looking_along(eye, centre - eye)
    };
    let grid: Vec<_> = (0..9)
        .map(|k| {
            pose(Vector3::new(
                (k % 3) as f64 * 5.0 - 5.0,
                (k / 3) as f64 * 5.0 - 5.0,
                0.0,
            ))
        })
        .collect();
    let mut matcher = vanspr_vision::FrameMatcher::new(Default::default())?;
    // Lowe's up-sampled first octave, timed beside the default in the same loop.
    let mut upsampled = vanspr_vision::FrameMatcher::new(vanspr_vision::MatchOptions {
        finest_octave: -1,
        ..Default::default()
    })?;
    let mut times = VisionTimes::default();
    for _ in 0..REPETITIONS {
        let (truth, t) = timed(|| renderer.render(&[pose(Vector3::zeros())]));
        times.render_1.push(t);
        let (views, t) = timed(|| renderer.render(&grid));
        times.render_9.push(t);
        let (frame, view) = (truth?.remove(0), views?.remove(8));
        let (real, t) = timed(|| matcher.frame_features(&frame.gray, &camera.ideal()));
        times.sift_frame.push(t);
        let (synthetic, t) = timed(|| matcher.render_features(&view));
        times.sift_render.push(t);
        let (real, synthetic) = (real?, synthetic?);
        let (_, t) = timed(|| upsampled.frame_features(&frame.gray, &camera.ideal()));
        times.upsampled_frame.push(t);
        let (_, t) = timed(|| upsampled.render_features(&view));
        times.upsampled_render.push(t);
        let (matched, t) =
            timed(|| matcher.match_features(&real, &camera.ideal(), &synthetic, &view, &view.pose));
        times.match_pnp.push(t);
        if let Ok(m) = matched {
            times.inliers = m.inliers.len();
        }
    }
    Ok(print_vision(manifest, renderer.adapter(), times))
}

/// Print the vision step's medians; their figures for results.json.
fn print_vision(
    manifest: &std::path::Path,
    adapter: &str,
    times: VisionTimes,
) -> serde_json::Value {
    let inliers = times.inliers;
    let (r1, r9, sf, sr, m) = (
        median(times.render_1),
        median(times.render_9),
        median(times.sift_frame),
        median(times.sift_render),
        median(times.match_pnp),
    );
    let (uf, ur) = (
        median(times.upsampled_frame),
        median(times.upsampled_render),
    );
    println!();
    println!(
        "Vision at 800 x 533 on {} ({adapter}), median of {REPETITIONS}",
        manifest.display()
    );
    let line = |name: &str, t: f64| println!("  {name:<52} {:>10.1} ms", t * 1e3);
    line("render 1 view (gray, depth, labels, read back)", r1);
    line("render 9 views in one submission", r9);
    line("SIFT on the frame", sf);
    line("SIFT on the render, support filtering", sr);
    line("  the same two, first octave up-sampled (Lowe)", uf + ur);
    println!(
        "  {:<52} {:>10.2}",
        "  ratio up-sampled / native",
        (uf + ur) / (sf + sr)
    );
    line(
        &format!("ratio matching + RANSAC PnP ({inliers} inliers)"),
        m,
    );
    let serial = r1 + sf + sr + m;
    line("total per frame, one core", serial);
    line(
        "per frame with render+render-SIFT || frame-SIFT",
        (r1 + sr).max(sf) + m,
    );
    json!({ "world": manifest.display().to_string(), "adapter": adapter, "render_1_s": r1, "render_9_s": r9, "sift_frame_s": sf, "sift_render_s": sr, "sift_upsampled_frame_s": uf, "sift_upsampled_render_s": ur, "match_pnp_s": m, "total_serial_s": serial, "inliers": inliers })
}

/// The inertial half on a 90 s HG1700 approach: mechanization, UKF propagation at 15 and 21
/// states, and the IMU synthesis, printed; their figures for results.json.
fn inertial_costs() -> serde_json::Value {
    let mut profile = FlightProfile::approach(35.68, -120.75, 250.0, 30.0, 8.0, 10.0);
    profile.duration_s = 90.0;
    profile.rebuild();
    let spec = RunSpec::hg1700("bench", profile, 1);
    let (_, run) = simulate(&spec);
    let log = run.log;
    let rows: &[ImuSample] = &log.imu.samples;
    let log_s = rows.len() as f64 / log.imu.sensor.rate_hz;
    let core = StateLayout::core();
    let with_scale = StateLayout {
        scale_factors: true,
        ..StateLayout::core()
    };

    let (mut t_mech, mut t_ukf15, mut t_ukf21, mut t_ukf21_1hz, mut t_sim) =
        (vec![], vec![], vec![], vec![], vec![]);
    for _ in 0..REPETITIONS {
        t_mech.push(mechanize(&log));
        t_ukf15.push(ukf_propagation(&log, &core, 10));
        t_ukf21.push(ukf_propagation(&log, &with_scale, 10));
        t_ukf21_1hz.push(ukf_propagation(&log, &with_scale, 100));
        t_sim.push(simulate(&spec).0);
    }
    let (mech, ukf15, ukf21, ukf21_1hz, sim) = (
        median(t_mech),
        median(t_ukf15),
        median(t_ukf21),
        median(t_ukf21_1hz),
        median(t_sim),
    );
    println!(
        "VANSPR bench: 90 s HG1700 approach at 100 Hz ({} IMU rows), median of {REPETITIONS}",
        rows.len()
    );
    println!("  {:<52} {:>10} {:>14}", "step", "wall [ms]", "x real time");
    let line = |name: &str, t: f64| println!("  {name:<52} {:>10.1} {:>14.0}", t * 1e3, log_s / t);
    line("strapdown mechanization alone", mech);
    line("UKF propagation, 15 states, 10 Hz steps (31 points)", ukf15);
    line("UKF propagation, 21 states, 10 Hz steps (43 points)", ukf21);
    line("UKF propagation, 21 states, 1 Hz steps", ukf21_1hz);
    line("IMU and truth synthesis (vanspr sim)", sim);
    println!(
        "  mechanization: {:.2} M steps/s; UKF (21 states, 10 Hz) costs {:.0}x one mechanization",
        rows.len() as f64 / mech / 1e6,
        ukf21 / mech
    );

    json!({
        "bench": "inertial",
        "log_s": log_s,
        "imu_rows": rows.len(),
        "repetitions": REPETITIONS,
        "wall_s": { "mechanization": mech, "ukf15_10hz": ukf15, "ukf21_10hz": ukf21, "ukf21_1hz": ukf21_1hz, "simulation": sim },
        "real_time_factor": { "mechanization": log_s / mech, "ukf15_10hz": log_s / ukf15, "ukf21_10hz": log_s / ukf21, "ukf21_1hz": log_s / ukf21_1hz },
    })
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    // `vanspr-bench scale`: flights over worlds held whole, within a budget, tiled and windowed.
    if args.get(1).map(String::as_str) == Some("scale") {
        match scale::run_scale() {
            Ok(v) => write_results("scale_flights", v),
            Err(e) => {
                eprintln!("vanspr-bench: {e:#}");
                std::process::exit(1);
            }
        }
        return;
    }
    // `vanspr-bench meshing`: only the terrain meshing beside hmm.
    if args.get(1).map(String::as_str) == Some("meshing") {
        write_results("meshing", meshing());
        return;
    }
    // `vanspr-bench vision`: only the vision step's timings.
    if args.get(1).map(String::as_str) == Some("vision") {
        let value = vision();
        if value.is_null() {
            std::process::exit(2);
        }
        return;
    }
    // `vanspr-bench suite [N]` / `cruise [N]` / `straight [N]`: only the seed-replica
    // (approach), the cruise or the straight-approach suite (its first N runs).
    let only = match args.get(1).map(String::as_str) {
        Some("suite") => Some((SEED_REPLICA, "suite")),
        Some("cruise") => Some(("scenarios/seed-cruise.toml", "cruise_suite")),
        Some("straight") => Some(("scenarios/straight-approach.toml", "straight_suite")),
        _ => None,
    };
    if args.get(1).map(String::as_str) == Some("straight-points") {
        match straight_points::run_suite(std::path::Path::new("target/release/vanspr")) {
            Ok(v) => write_results("straight_points", v),
            Err(e) => {
                eprintln!("vanspr-bench: straight-points: {e:#}");
                std::process::exit(2);
            }
        }
        return;
    }
    // `vanspr-bench scale-areas`: worlds of 4, 64 and 1,024 km^2 built as tile jobs and flown.
    if args.get(1).map(String::as_str) == Some("scale-areas") {
        let result = std::fs::create_dir_all("build/bench-scale")
            .map_err(anyhow::Error::from)
            .and_then(|_| {
                let footprint = live::suite_run(
                    "scenarios/footprint-cruise.toml",
                    "north-00",
                    "build/bench-scale",
                )?;
                let horizon = live::demo_run("build/bench-scale")?;
                area_worlds::run_areas(&[&footprint, &horizon])
            });
        match result {
            Ok(v) => write_results("scale_areas", v),
            Err(e) => {
                eprintln!("vanspr-bench: {e:#}");
                std::process::exit(1);
            }
        }
        return;
    }
    // `vanspr-bench package-open [N...]`: how long packages of N objects take to open.
    if args.get(1).map(String::as_str) == Some("package-open") {
        let mut counts: Vec<usize> = args[2..].iter().filter_map(|n| n.parse().ok()).collect();
        if counts.is_empty() {
            counts = vec![30_000, 1_000_000];
        }
        match package_open::run(&counts) {
            Ok(v) => write_results("package_open", v),
            Err(e) => {
                eprintln!("vanspr-bench: package-open: {e:#}");
                std::process::exit(2);
            }
        }
        return;
    }
    if args.get(1).map(String::as_str) == Some("thesis") {
        let first = args.get(2).and_then(|n| n.parse().ok());
        let flown = suite_options("scenarios/thesis.toml", first).and_then(|mut options| {
            options.modes = thesis::MODES.map(String::from).to_vec();
            suite::run(&options)
        });
        match flown {
            Ok(mut v) => {
                v["thesis_table"] = thesis::print_table(&v);
                write_results("thesis_suite", v);
            }
            Err(e) => {
                eprintln!("vanspr-bench: thesis: {e:#}");
                std::process::exit(2);
            }
        }
        return;
    }
    if args.get(1).map(String::as_str) == Some("lost") {
        let first = args.get(2).and_then(|n| n.parse().ok());
        let flown = (|| -> anyhow::Result<serde_json::Value> {
            // Every suite simulated first (the slow part, and independent of the flying).
            for (_, lost_suite, reference_suite) in lost::SUITES {
                suite::simulate_suite(&suite_options(lost_suite, first)?)?;
                suite::simulate_suite(&suite_options(reference_suite, first)?)?;
            }
            let mut all = json!({});
            for (name, lost_suite, reference_suite) in lost::SUITES {
                let lost_options = suite_options(lost_suite, first)?;
                let reference = suite_options(reference_suite, first)?;
                all[name] = lost::run(&lost_options, &reference)?;
            }
            Ok(all)
        })();
        match flown {
            Ok(v) => write_results("lost_suite", v),
            Err(e) => {
                eprintln!("vanspr-bench: lost: {e:#}");
                std::process::exit(2);
            }
        }
        return;
    }
    if args.get(1).map(String::as_str) == Some("live") {
        match live::run_live() {
            Ok(v) => write_results("live", v),
            Err(e) => {
                eprintln!("vanspr-bench: live: {e:#}");
                std::process::exit(2);
            }
        }
        return;
    }
    if args.get(1).map(String::as_str) == Some("faults") {
        match run_faults(args.get(2).and_then(|n| n.parse().ok())) {
            Ok(v) => write_results("faults", v),
            Err(e) => {
                eprintln!("vanspr-bench: faults: {e:#}");
                std::process::exit(2);
            }
        }
        return;
    }
    if let Some((suite_file, key)) = only {
        let first = args.get(2).and_then(|n| n.parse().ok());
        let flown = suite_options(suite_file, first).and_then(|options| {
            let mut v = suite::run(&options)?;
            if key == "straight_suite" {
                v["calibrated"] = straight_calibrated::run_calibrated(&options, &v)?;
            }
            Ok(v)
        });
        match flown {
            Ok(v) => write_results(key, v),
            Err(e) => {
                eprintln!("vanspr-bench: {e}");
                std::process::exit(2);
            }
        }
        return;
    }
    let inertial = inertial_costs();
    let tight = tight_update_costs();
    let mesh = meshing();
    let vision = vision();
    let suite = run_suite(SEED_REPLICA, None).unwrap_or_else(|e| {
        eprintln!("vanspr-bench: suite: {e}");
        serde_json::Value::Null
    });
    let faults = run_faults(None).unwrap_or_else(|e| {
        eprintln!("vanspr-bench: faults: {e:#}");
        serde_json::Value::Null
    });
    let straight_points = straight_points::run_suite(std::path::Path::new("target/release/vanspr"))
        .unwrap_or_else(|e| {
            eprintln!("vanspr-bench: straight-points: {e:#}");
            serde_json::Value::Null
        });
    let mut results = inertial;
    results["straight_points"] = straight_points;
    results["vision"] = vision;
    results["suite"] = suite;
    results["faults"] = faults;
    results["tight_update"] = tight;
    results["meshing"] = mesh;
    let path = std::path::Path::new("bench/results.json");
    let text = serde_json::to_string_pretty(&results).expect("json") + "\n";
    match vanspr_runlog::write_atomically(path, text.as_bytes()) {
        Ok(()) => println!("results written to {}", path.display()),
        Err(e) => eprintln!("vanspr-bench: cannot write results: {e}"),
    }
}
