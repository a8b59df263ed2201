//! VANSPR end to end through its files: the range world compiled, one approach simulated with
//! rendered frames, and flown with the vision loop; then the same run with damaged frames.

use std::path::{Path, PathBuf};

use crate::util::*;

/// `vanspr fly --log LOG --world WORLD --out OUT --quiet`, which must be refused with exit 2;
/// what it said.
fn fly_refused(log: &Path, world: &Path, out: &Path) -> String {
    let output = vanspr(&[
        "fly",
        "--log",
        log.to_str().expect("utf-8"),
        "--world",
        world.to_str().expect("utf-8"),
        "--out",
        out.to_str().expect("utf-8"),
        "--quiet",
    ]);
    assert_eq!(output.status.code(), Some(2), "{}", stderr(&output));
    stderr(&output)
}

/// `vanspr fly --log LOG --world WORLD --out OUT --quiet EXTRA...`, which must succeed.
fn fly(log: &Path, world: &Path, out: &Path, extra: &[&str]) {
    let mut args = vec![
        "fly",
        "--log",
        log.to_str().expect("utf-8"),
        "--world",
        world.to_str().expect("utf-8"),
        "--out",
        out.to_str().expect("utf-8"),
        "--quiet",
    ];
    args.extend_from_slice(extra);
    let output = vanspr(&args);
    assert!(output.status.success(), "{}", stderr(&output));
}

#[test]
fn the_vision_loop_beats_free_inertial_and_coasts_through_damaged_frames() {
    let dir = tempfile::tempdir().expect("dir");
    let (world, suite) = range_world_and_tower_suite(dir.path(), 5, "");
    let log = simulate_over_a_stale_run(dir.path(), &suite);
    let out = dir.path().join("tight");
    let s = tight_beats_free_inertial(&log, &world, &out);
    repeats_and_the_classic_front_end_agrees(&log, &world, dir.path(), &out, &s);
    the_grid_update_keeps_the_free_altitude(&log, &world, dir.path(), &s);
    an_interrupted_rerun_leaves_the_last_run_whole(&log, &world, &out, &s);
    let names = damaged_frames_are_named_and_the_run_goes_on(&log, &world, dir.path(), &s);
    let names: Vec<&str> = names.iter().map(String::as_str).collect();
    frozen_frames_transposed_sizes_and_a_far_world_are_named(&log, &world, dir.path(), &names);
}

/// The suite's tower-00 simulated into a folder where an earlier simulation left a frame of
/// another draw and an interrupted run's partial folder: neither survives, and the log
/// passes `check-log --strict`. The log's folder.
fn simulate_over_a_stale_run(dir: &Path, suite: &Path) -> PathBuf {
    let runs = dir.join("runs");
    let log = runs.join("tower-00");
    std::fs::create_dir_all(log.join("cam0/data")).expect("dir");
    std::fs::write(log.join("cam0/data/123.png"), b"an older frame").expect("stale frame");
    // The mark of a log the simulator wrote: only such a folder is replaced.
    std::fs::create_dir_all(log.join("truth")).expect("truth");
    std::fs::write(log.join("truth/calibration.toml"), "").expect("an earlier simulation's mark");
    std::fs::create_dir_all(runs.join("tower-00.partial/imu0")).expect("partial");
    let sim = vanspr(&[
        "sim",
        suite.to_str().expect("utf-8"),
        "--out",
        runs.to_str().expect("utf-8"),
        "--quiet",
    ]);
    assert!(sim.status.success(), "{}", stderr(&sim));
    assert!(
        !runs.join("tower-00.partial").exists(),
        "the partial run is left behind"
    );
    let listed = std::fs::read_to_string(log.join("cam0/data.csv"))
        .expect("frames")
        .lines()
        .filter(|l| !l.starts_with('#'))
        .count();
    let on_disk = std::fs::read_dir(log.join("cam0/data"))
        .expect("frames")
        .count();
    assert_eq!(
        on_disk, listed,
        "frames on disk that cam0/data.csv does not list"
    );
    let check = vanspr(&["check-log", log.to_str().expect("utf-8"), "--strict"]);
    assert!(check.status.success(), "{}", stderr(&check));

    log
}

/// The tight run beats free inertial: horizontally within the map's floor and its sigma,
/// vertically within its sigma, most frames used. Its summary.
fn tight_beats_free_inertial(log: &Path, world: &Path, out: &Path) -> serde_json::Value {
    fly(log, world, out, &[]);
    let s = summary(out);
    let (tight, free) = (
        s["endgame"]["spherical_m"].as_f64().expect("endgame"),
        s["free_inertial_endgame"]["spherical_m"]
            .as_f64()
            .expect("free"),
    );
    let (used, offered) = (
        s["frames_used"].as_u64().expect("used"),
        s["frames_offered"].as_u64().expect("offered"),
    );
    eprintln!(
        "tight {tight:.2} m against free inertial {free:.2} m; {used}/{offered} frames used; {}",
        s["endgame"]
    );
    // Horizontally the vision loop is bounded by the map; vertically by the elevation's bias
    // (the truth world's terrain is 2-5 m off the model's), which the filter must cover.
    let (h, free_h) = (
        s["endgame"]["horizontal_m"].as_f64().expect("h"),
        s["free_inertial_endgame"]["horizontal_m"]
            .as_f64()
            .expect("free h"),
    );
    // The map's own horizontal error (its orthoimage shifted by sigma 2 m per axis) is the
    // floor, so the bound is 3 m, better than free inertial, and covered by the filter's sigma.
    let last = vanspr_runlog::solution::read_nav(&out.join("nav.csv"))
        .expect("nav")
        .pop()
        .expect("rows");
    let sigma_h = last.sigma_ned_m.x.hypot(last.sigma_ned_m.y);
    assert!(
        h < free_h && h < 3.0 && h < 3.0 * sigma_h,
        "horizontal {h:.2} m, free inertial {free_h:.2} m, sigma {sigma_h:.2} m"
    );
    let v = s["endgame"]["vertical_m"].as_f64().expect("v");
    assert!(
        v < 3.0 * last.sigma_ned_m.z,
        "vertical {v:.2} m against sigma {:.2} m",
        last.sigma_ned_m.z
    );
    assert!(tight.is_finite() && free.is_finite());
    assert!(used as f64 >= 0.8 * offered as f64, "{used}/{offered}");
    let updates = std::fs::read_to_string(out.join("updates.csv")).expect("updates");
    assert_eq!(updates.lines().count() as u64, offered + 1);

    s
}

/// The frame reader's timing does not change the solution; the classic front end meets the
/// same bounds; tracking describes only the keyframes and the frames with nothing to track.
fn repeats_and_the_classic_front_end_agrees(
    log: &Path,
    world: &Path,
    dir: &Path,
    out: &Path,
    s: &serde_json::Value,
) {
    let offered = s["frames_offered"].as_u64().expect("offered");
    let free_h = s["free_inertial_endgame"]["horizontal_m"]
        .as_f64()
        .expect("free h");
    // The frame reader runs ahead on its own thread; how its timing falls must not change the
    // solution.
    let again = dir.join("tight-again");
    fly(log, world, &again, &[]);
    assert!(
        std::fs::read(out.join("nav.csv")).expect("nav")
            == std::fs::read(again.join("nav.csv")).expect("nav again"),
        "a second run of the same log wrote another nav.csv"
    );
    // The classic front end (SIFT on every frame, no tracking) meets the same bounds.
    let classic = dir.join("classic");
    fly(log, world, &classic, &["--front-end", "classic"]);
    let c = summary(&classic);
    let classic_h = c["endgame"]["horizontal_m"].as_f64().expect("classic h");
    eprintln!(
        "classic front end: {}; {}/{} frames used",
        c["endgame"], c["frames_used"], c["frames_offered"]
    );
    assert!(
        classic_h < free_h && classic_h < 3.0,
        "classic horizontal {classic_h:.2} m"
    );
    assert!(
        c["stages"]["track"].is_null()
            && c["stages"]["describe frame"]["calls"] == c["frames_offered"]
    );
    // Tracking describes the keyframes (one frame in three) and the frames with nothing to
    // track from; the rest are tracked.
    let calls = |stage: &str| s["stages"][stage]["calls"].as_u64().unwrap_or(0);
    let (described, tracked) = (
        calls("describe frame") + calls("describe frame (main thread)"),
        calls("track"),
    );
    assert!(
        described * 10 < offered * 6 && tracked * 2 >= offered,
        "{described} of {offered} frames described, {tracked} tracked"
    );
}

/// The thesis's grid update on its schedule.
fn the_grid_update_keeps_the_free_altitude(
    log: &Path,
    world: &Path,
    dir: &Path,
    s: &serde_json::Value,
) {
    // The thesis's grid update on its schedule: horizontal only, so the altitude stays the
    // free-inertial one; one updates.csv row per scheduled frame.
    let grid = dir.join("grid");
    fly(
        log,
        world,
        &grid,
        &["--update", "grid", "--schedule", "thesis"],
    );
    let g = summary(&grid);
    let grid_rows: Vec<String> = std::fs::read_to_string(grid.join("updates.csv"))
        .expect("grid updates")
        .lines()
        .skip(1)
        .map(String::from)
        .collect();
    eprintln!(
        "grid: {}; {} scheduled frames",
        g["endgame"],
        grid_rows.len()
    );
    assert!(
        (9..=13).contains(&grid_rows.len()),
        "{} rows",
        grid_rows.len()
    );
    assert!(grid_rows
        .iter()
        .all(|r| r.split(',').nth(1) == Some("grid")));
    assert!(g["frames_used"].as_u64().expect("used") * 2 >= grid_rows.len() as u64);
    let grid_v = g["endgame"]["vertical_m"].as_f64().expect("grid v");
    let free_v = s["free_inertial_endgame"]["vertical_m"]
        .as_f64()
        .expect("free v");
    assert!(
        (grid_v - free_v).abs() < 0.5,
        "grid vertical {grid_v:.2} m, free {free_v:.2} m"
    );
}

/// A re-run killed mid-flight, and a second run refused while it lives.
fn an_interrupted_rerun_leaves_the_last_run_whole(
    log: &Path,
    world: &Path,
    out: &Path,
    s: &serde_json::Value,
) {
    // Interrupted: a re-run into the same folder, killed once it has written a partial
    // solution, leaves the previous run whole and its own valid files, which say how far it
    // got, in the staging folder beside it.
    let killed = out.with_file_name("tight.partial");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_vanspr"))
        .args(["fly", "--quiet", "--log"])
        .arg(log)
        .arg("--world")
        .arg(world)
        .arg("--out")
        .arg(out)
        .spawn()
        .expect("start vanspr");
    let partial = (0..600).find_map(|_| {
        std::thread::sleep(std::time::Duration::from_millis(100));
        std::fs::read_to_string(killed.join("summary.json"))
            .ok()
            .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
    });
    // A second run on the same folder while the first lives is refused.
    let second = vanspr(&[
        "fly",
        "--quiet",
        "--log",
        log.to_str().expect("utf-8"),
        "--mode",
        "ins",
        "--out",
        out.to_str().expect("utf-8"),
    ]);
    let _ = child.kill();
    let _ = child.wait();
    assert_eq!(second.status.code(), Some(2));
    assert!(
        stderr(&second).contains("is writing this output folder"),
        "{}",
        stderr(&second)
    );
    let partial = partial.expect("a partial summary within 60 s");
    // The first summary written is a checkpoint's: the finished run's comes 20 s of log later.
    assert_eq!(partial["partial"], serde_json::json!(true), "{partial}");
    let through_s = partial["through_s"].as_f64().expect("through_s");
    let rows = vanspr_runlog::solution::read_nav(&killed.join("nav.csv")).expect("valid nav.csv");
    let last_s = (rows.last().expect("rows").pose.t_ns - rows[0].pose.t_ns) as f64 * 1e-9;
    assert!(
        through_s >= 10.0 && last_s >= through_s - 0.2,
        "{last_s} vs {through_s}"
    );
    std::fs::read_to_string(killed.join("updates.csv")).expect("valid updates.csv");
    assert_eq!(&summary(out), s, "the previous run is whole");
    assert!(out.join("report.html").is_file() && out.join("free/nav.csv").is_file());
}

/// Three damaged frames (one deleted, one not a PNG, one all white), each a rejected frame
/// with its reason while the run goes on. The frames' names.
fn damaged_frames_are_named_and_the_run_goes_on(
    log: &Path,
    world: &Path,
    dir: &Path,
    s: &serde_json::Value,
) -> Vec<String> {
    let free_h = s["free_inertial_endgame"]["horizontal_m"]
        .as_f64()
        .expect("free h");
    let frames = std::fs::read_to_string(log.join("cam0/data.csv")).expect("frames");
    let names: Vec<&str> = frames
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(1).expect("name"))
        .collect();
    let data = log.join("cam0/data");
    std::fs::remove_file(data.join(names[20])).expect("remove");
    std::fs::write(data.join(names[30]), b"not a png").expect("corrupt");
    image::GrayImage::from_pixel(800, 533, image::Luma([255u8]))
        .save(data.join(names[40]))
        .expect("white");
    let damaged = dir.join("damaged");
    fly(log, world, &damaged, &[]);
    let rows: Vec<String> = std::fs::read_to_string(damaged.join("updates.csv"))
        .expect("updates")
        .lines()
        .skip(1)
        .map(String::from)
        .collect();
    for (k, needle) in [(20, names[20]), (30, "decode"), (40, "no contrast")] {
        assert!(
            rows[k].contains(",0,") && rows[k].contains(needle),
            "frame {k}: {}",
            rows[k]
        );
    }
    let again = summary(&damaged)["endgame"]["horizontal_m"]
        .as_f64()
        .expect("endgame");
    assert!(
        again < free_h && again < 3.0,
        "with damaged frames {again:.2} m"
    );
    names.iter().map(|n| n.to_string()).collect()
}

/// Twenty copies of one frame gave 57 m corrections and a 554 m endgame; a
/// transposed `resolution` went unseen by check-log, which never opened a frame; a world
/// that does not overlap the log flew the whole run "starved".
fn frozen_frames_transposed_sizes_and_a_far_world_are_named(
    log: &Path,
    world: &Path,
    dir: &Path,
    names: &[&str],
) {
    let data = log.join("cam0/data");
    for name in &names[51..71] {
        std::fs::copy(data.join(names[50]), data.join(name)).expect("freeze");
    }
    let check = vanspr(&["check-log", log.to_str().expect("utf-8")]);
    let report = stdout(&check);
    assert_eq!(
        report.matches("frozen, the same pixels as").count(),
        20,
        "{report}"
    );
    let frozen = dir.join("frozen");
    fly(log, world, &frozen, &[]);
    let rows: Vec<String> = std::fs::read_to_string(frozen.join("updates.csv"))
        .expect("updates")
        .lines()
        .skip(1)
        .map(String::from)
        .collect();
    for row in &rows[51..71] {
        assert!(row.contains(",0,") && row.contains("frozen"), "{row}");
    }
    let endgame = summary(&frozen)["endgame"]["horizontal_m"]
        .as_f64()
        .expect("endgame");
    assert!(endgame < 3.0, "with frozen frames {endgame:.2} m");

    let sensor = log.join("cam0/sensor.yaml");
    let yaml = std::fs::read_to_string(&sensor).expect("sensor");
    std::fs::write(
        &sensor,
        yaml.replace("resolution: [800, 533]", "resolution: [533, 800]"),
    )
    .expect("transpose");
    let report = stdout(&vanspr(&["check-log", log.to_str().expect("utf-8")]));
    assert!(report.contains("transposed"), "{report}");
    std::fs::write(&sensor, yaml).expect("restore");

    // The same log 3 degrees of latitude (333 km) north of the world.
    let run_toml = log.join("run.toml");
    let text = std::fs::read_to_string(&run_toml).expect("run.toml");
    let lat_line = text
        .lines()
        .find(|l| l.starts_with("lat_deg"))
        .expect("lat_deg");
    let lat: f64 = lat_line
        .split('=')
        .nth(1)
        .expect("value")
        .trim()
        .parse()
        .expect("lat");
    std::fs::write(
        &run_toml,
        text.replace(lat_line, &format!("lat_deg = {}", lat + 3.0)),
    )
    .expect("move");
    let far = fly_refused(log, world, &dir.join("far"));
    assert!(
        far.contains("cannot be flown with vision: the handoff is 321.8 km outside"),
        "{far}"
    );
    std::fs::write(&run_toml, text).expect("restore");

    // The range world without its imagery renders blank views: refused before the flight.
    let repo = Path::new(env!("CARGO_MANIFEST_DIR"));
    let manifest = std::fs::read_to_string(repo.join("worlds/range/range.toml")).expect("manifest");
    let bare: String = manifest
        .split("\n[")
        .filter(|block| !block.starts_with("[imagery]]"))
        .collect::<Vec<_>>()
        .join("\n[")
        .replace("../../tiles", repo.join("tiles").to_str().expect("utf-8"));
    let bare_manifest = dir.join("bare.toml");
    std::fs::write(&bare_manifest, bare).expect("bare manifest");
    let bare_world = dir.join("bare.vw");
    vworld::build::build_package(&bare_manifest, &bare_world).expect("the bare world builds");
    let blank = fly_refused(log, &bare_world, &dir.join("blank"));
    assert!(blank.contains("it has no imagery"), "{blank}");
}
