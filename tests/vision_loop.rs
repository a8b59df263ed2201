//! VANSPR end to end through its files: the range world compiled, one approach simulated with
//! rendered frames, and flown with the vision loop; then the same run with damaged frames.

use std::path::Path;

use crate::util::*;

/// The range world and a one-run suite (the tower site, run in along its axis from 1,200 ft).
fn world_and_suite(dir: &Path) -> (std::path::PathBuf, std::path::PathBuf) {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR")).join("worlds/range/range.toml");
    let world = dir.join("range.vw");
    vworld::build::build_package(&manifest, &world).expect("the range world builds");
    let suite = dir.join("suite.toml");
    std::fs::write(
        &suite,
        "format = \"vanspr-suite/1\"\nname = \"t\"\nseed = 5\nworld = \"range.vw\"\nheadings_deg = [0.0]\n[approach]\nstart_agl_ft = 1200.0\ndescent_deg = 8.0\nlevel_s = 2.0\nend_standoff_m = 700.0\n[[site]]\nname = \"tower\"\nnorth_m = 0.0\neast_m = 0.0\naxis_deg = 0.0\n",
    )
    .expect("suite");
    (world, suite)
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

fn summary(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).expect("summary"))
        .expect("json")
}

#[test]
fn the_vision_loop_beats_free_inertial_and_coasts_through_damaged_frames() {
    let dir = tempfile::tempdir().expect("dir");
    let (world, suite) = world_and_suite(dir.path());
    let runs = dir.path().join("runs");
    // What an earlier simulation into the same folder left: a frame of another draw, and an
    // interrupted run's partial folder. Neither may survive this one.
    let log = runs.join("tower-00");
    std::fs::create_dir_all(log.join("cam0/data")).expect("dir");
    std::fs::write(log.join("cam0/data/123.png"), b"an older frame").expect("stale frame");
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

    let out = dir.path().join("tight");
    fly(&log, &world, &out, &[]);
    let s = summary(&out);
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

    // The thesis's grid update on its schedule: horizontal only, so the altitude stays the
    // free-inertial one; one updates.csv row per scheduled frame.
    let grid = dir.path().join("grid");
    fly(
        &log,
        &world,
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

    // Interrupted: a run killed once it has written a partial solution leaves valid files
    // that say how far it got.
    let killed = dir.path().join("killed");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_vanspr"))
        .args(["fly", "--quiet", "--log"])
        .arg(&log)
        .arg("--world")
        .arg(&world)
        .arg("--out")
        .arg(&killed)
        .spawn()
        .expect("start vanspr");
    let partial = (0..600).find_map(|_| {
        std::thread::sleep(std::time::Duration::from_millis(100));
        std::fs::read_to_string(killed.join("summary.json"))
            .ok()
            .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
    });
    let _ = child.kill();
    let _ = child.wait();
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

    // Damage three frames: one deleted, one not a PNG, one all white. Each is a rejected
    // frame with its reason, and the run goes on.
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
    let damaged = dir.path().join("damaged");
    fly(&log, &world, &damaged, &[]);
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
}
