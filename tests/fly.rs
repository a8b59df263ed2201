//! `vanspr sim` and `vanspr fly --mode ins` through their files.

use crate::util::*;

fn scenario(dir: &std::path::Path, extra: &str) -> std::path::PathBuf {
    let path = dir.join("scenario.toml");
    let text = format!(
        "format = \"vanspr-scenario/1\"\nname = \"cli\"\nseed = 11\n[profile]\nkind = \"cruise\"\nlat_deg = -33.9\nlon_deg = 151.2\nground_h_m = 20.0\nagl_ft = 2000.0\ntrack_deg = 300.0\nduration_s = 40.0\nwing_rock = {{ amplitude_deg = 8.0, period_s = 4.0, cycles = 2.0 }}\n{extra}"
    );
    std::fs::write(&path, text).expect("scenario");
    path
}

/// Simulate the scenario with `extra` into `dir/run`; the log's folder.
fn simulate(dir: &std::path::Path, extra: &str) -> std::path::PathBuf {
    let log = dir.join("run");
    let sim = vanspr(&[
        "sim",
        scenario(dir, extra).to_str().expect("utf-8"),
        "--out",
        log.to_str().expect("utf-8"),
        "--quiet",
    ]);
    assert!(sim.status.success(), "{}", stderr(&sim));
    log
}

fn sim_and_fly(extra: &str) -> (tempfile::TempDir, serde_json::Value) {
    let dir = tempfile::tempdir().expect("dir");
    let log = simulate(dir.path(), extra);
    let out = dir.path().join("out");
    let fly = vanspr(&[
        "fly",
        "--log",
        log.to_str().expect("utf-8"),
        "--mode",
        "ins",
        "--out",
        out.to_str().expect("utf-8"),
        "--quiet",
    ]);
    assert!(fly.status.success(), "{}", stderr(&fly));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).expect("summary"))
            .expect("json");
    (dir, summary)
}

// The simulator writes the files, the runtime reads them, and the conventions of both
// (frames, units, time, T_BS, heights) must agree for a perfect IMU to replay onto truth.
#[test]
fn a_perfect_imu_with_an_exact_handoff_replays_to_truth_through_the_files() {
    let (_dir, summary) = sim_and_fly("[imu]\ngrade = \"perfect\"\n[handoff]\nexact = true\n");
    let spherical = summary["endgame"]["spherical_m"].as_f64().expect("endgame");
    assert!(spherical < 0.05, "{spherical} m after 40 s");
}

#[test]
fn hg1700_free_inertial_writes_every_output_and_is_deterministic() {
    let (dir, summary) = sim_and_fly("");
    let out = dir.path().join("out");
    for file in [
        "nav.csv",
        "states.csv",
        "summary.json",
        "trajectory.tum",
        "track.kml",
        "track.geojson",
    ] {
        assert!(out.join(file).is_file(), "{file} missing");
    }
    // The GeoJSON track has one position per nav.csv row, longitude first.
    let track: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("track.geojson")).expect("geojson"))
            .expect("json");
    let positions = track["geometry"]["coordinates"]
        .as_array()
        .expect("coordinates");
    assert_eq!(positions.len(), 401);
    assert!(
        (positions[0][0].as_f64().expect("lon") - 151.2).abs() < 0.01
            && (positions[0][1].as_f64().expect("lat") + 33.9).abs() < 0.01
    );
    let kml = std::fs::read_to_string(out.join("track.kml")).expect("kml");
    assert_eq!(kml.matches('\n').count(), 401 + 3);
    // The report draws each of its plots, with its title, and no point that is not a number.
    let report = std::fs::read_to_string(out.join("report.html")).expect("report.html");
    for title in [
        "north error",
        "east error",
        "down error",
        "spherical error",
        "overhead track",
        "NEES at the 1 Hz covariance epochs",
    ] {
        assert!(report.contains(title), "report.html has no {title:?} plot");
    }
    assert_eq!(report.matches("<svg").count(), 6, "one SVG a plot");
    // The endgame table carries the filter's own final sigmas beside the errors.
    let along_sigma = summary["endgame_sigma"]["along_track_m"]
        .as_f64()
        .expect("endgame_sigma");
    assert!(along_sigma > 0.0 && report.contains("the filter's own 1&sigma;"));
    assert!(!report.contains("NaN"));
    assert_eq!(summary["options"]["mode"], "ins");
    // The options are carried whole: the filter's own sigma-point weights, not a copy of them.
    assert_eq!(summary["options"]["sigma_points"]["alpha"], 1.0);
    assert_eq!(summary["options"]["filter_hz"], 10.0);
    assert!(
        summary["options"]["update"].is_null(),
        "free inertial has no update"
    );
    let rows = vanspr_runlog::solution::read_nav(&out.join("nav.csv")).expect("nav.csv reads back");
    assert_eq!(rows.len(), 401, "10 Hz over 40 s plus the handoff");
    // The filter's sigma grows from the handoff's 3 m.
    assert!(rows.last().expect("rows").sigma_ned_m.x > 3.0);
    let first = std::fs::read(out.join("nav.csv")).expect("nav");
    let again = dir.path().join("again");
    let fly = vanspr(&[
        "fly",
        "--log",
        dir.path().join("run").to_str().expect("utf-8"),
        "--mode",
        "ins",
        "--out",
        again.to_str().expect("utf-8"),
        "--quiet",
    ]);
    assert!(fly.status.success());
    assert_eq!(
        first,
        std::fs::read(again.join("nav.csv")).expect("nav"),
        "same inputs, same nav.csv"
    );
}

#[test]
fn fly_refuses_a_broken_log_with_the_file_named() {
    let dir = tempfile::tempdir().expect("dir");
    let out = vanspr(&["fly", "--log", dir.path().to_str().expect("utf-8")]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("run.toml: file not found"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn aided_flight_without_landmarks_says_what_is_missing() {
    let dir = tempfile::tempdir().expect("dir");
    let log = simulate(dir.path(), "");
    let fly = vanspr(&[
        "fly",
        "--log",
        log.to_str().expect("utf-8"),
        "--out",
        dir.path().join("out").to_str().expect("utf-8"),
        "--quiet",
    ]);
    assert_eq!(fly.status.code(), Some(2));
    assert!(
        stderr(&fly).contains("the log has no cam0/"),
        "{}",
        stderr(&fly)
    );
}

// Frames after the IMU stream's end were "accepted" with no warning. check-log
// names them, and the flight gives each one a row saying why it gave no update.
#[test]
fn frames_after_the_last_imu_row_give_no_update_and_say_why() {
    let dir = tempfile::tempdir().expect("dir");
    let log = simulate(dir.path(), "[landmarks]\npoints_per_frame = 40\n");
    // Keep the header and the first 20 s of rows (100 Hz).
    let imu = log.join("imu0/data.csv");
    let text = std::fs::read_to_string(&imu).expect("imu");
    let kept: Vec<&str> = text.lines().take(1 + 2000).collect();
    let last_ns: i64 = kept[kept.len() - 1]
        .split(',')
        .next()
        .and_then(|t| t.trim().parse().ok())
        .expect("stamp");
    std::fs::write(&imu, kept.join("\n") + "\n").expect("cut");

    let check = vanspr(&["check-log", log.to_str().expect("utf-8")]);
    let report = String::from_utf8_lossy(&check.stdout).into_owned() + &stderr(&check);
    assert!(
        report.contains("stamped after the IMU stream's last row"),
        "{report}"
    );

    let out = dir.path().join("out");
    let fly = vanspr(&[
        "fly",
        "--log",
        log.to_str().expect("utf-8"),
        "--update",
        "landmarks",
        "--out",
        out.to_str().expect("utf-8"),
        "--quiet",
    ]);
    assert!(fly.status.success(), "{}", stderr(&fly));
    let updates = std::fs::read_to_string(out.join("updates.csv")).expect("updates.csv");
    let rows: Vec<Vec<&str>> = updates
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    let stamp = |r: &Vec<&str>| r[0].parse::<i64>().expect("stamp");
    let late: Vec<&Vec<&str>> = rows
        .iter()
        .filter(|r| stamp(r) > last_ns + 200_000_000)
        .collect();
    assert!(late.len() > 30, "{} frames past the cut", late.len());
    assert!(
        late.iter()
            .all(|r| r[6] == "0" && r.join(",").contains("after the IMU stream's last row")),
        "a frame past the IMU's end was used or gave no reason"
    );
    // The frames before the cut still update.
    assert!(rows
        .iter()
        .filter(|r| stamp(r) < last_ns - 1_000_000_000)
        .any(|r| r[6] == "1"));
}

/// Special files in a log or as a world are refused by name before they are opened (a FIFO
/// would block the run forever), and a run's output never replaces its log, even where an
/// earlier run left a summary.json in it.
#[test]
fn fifos_are_refused_and_the_output_never_replaces_the_log() {
    let dir = tempfile::tempdir().expect("dir");
    let log = simulate(dir.path(), "");
    let mkfifo = |path: &std::path::Path| {
        let made = std::process::Command::new("mkfifo").arg(path).status();
        assert!(made.is_ok_and(|s| s.success()), "mkfifo {}", path.display());
    };
    let fly = |args: &[&str]| {
        let mut all = vec!["fly", "--quiet", "--log", log.to_str().expect("utf-8")];
        all.extend_from_slice(args);
        vanspr(&all)
    };
    let out = dir.path().join("out");
    let out = out.to_str().expect("utf-8");
    let world = dir.path().join("world.vw");
    mkfifo(&world);
    let refused = fly(&["--world", world.to_str().expect("utf-8"), "--out", out]);
    assert_eq!(refused.status.code(), Some(2));
    assert!(
        stderr(&refused).contains("a FIFO, not a regular file"),
        "{}",
        stderr(&refused)
    );

    std::fs::write(log.join("summary.json"), "{}").expect("an earlier run's summary");
    let over = fly(&["--mode", "ins", "--out", log.to_str().expect("utf-8")]);
    assert_eq!(over.status.code(), Some(2));
    assert!(stderr(&over).contains("is the input"), "{}", stderr(&over));
    assert!(log.join("imu0/data.csv").is_file() && log.join("run.toml").is_file());

    let imu = log.join("imu0/data.csv");
    std::fs::remove_file(&imu).expect("remove");
    mkfifo(&imu);
    let refused = fly(&["--mode", "ins", "--out", out]);
    assert_eq!(refused.status.code(), Some(2));
    let err = stderr(&refused);
    assert!(
        err.contains("imu0/data.csv") && err.contains("a FIFO"),
        "{err}"
    );
    assert!(
        !dir.path().join("out.partial").exists(),
        "no empty staging left behind"
    );
}
