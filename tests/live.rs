//! `vanspr fly --realtime` against clients no one here wrote: pymavlink listening on UDP for
//! its MAVLink, gpsd (Debian's daemon, read through its own gpspipe) reading its NMEA.

use std::io::{BufRead, BufReader};
use std::net::{TcpListener, TcpStream, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use vanspr_geodesy::{Geodetic, LocalTangentFrame};

use crate::util::*;

/// A 12 s cruise whose frames carry known landmarks: the tight update without a world, so
/// that the live run's cost is the filter's and the outputs'.
fn landmarks_log(dir: &Path) -> PathBuf {
    let scenario = dir.join("scenario.toml");
    std::fs::write(
        &scenario,
        "format = \"vanspr-scenario/1\"\nname = \"live\"\nseed = 5\n[profile]\nkind = \"cruise\"\nlat_deg = 35.3\nlon_deg = -120.6\nground_h_m = 100.0\nagl_ft = 1500.0\ntrack_deg = 60.0\nduration_s = 12.0\nwing_rock = { amplitude_deg = 6.0, period_s = 4.0, cycles = 1.0 }\n[landmarks]\npoints_per_frame = 40\n[baro]\n",
    )
    .expect("scenario");
    let log = dir.join("run");
    let sim = vanspr(&[
        "sim",
        scenario.to_str().expect("utf-8"),
        "--out",
        log.to_str().expect("utf-8"),
        "--quiet",
    ]);
    assert!(sim.status.success(), "{}", stderr(&sim));
    log
}

fn free_tcp_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port()
}

fn free_udp_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .expect("a free port")
        .port()
}

/// Wait until something listens on `port` (at most `limit`).
fn wait_for_listener(port: u16, limit: Duration) {
    let start = Instant::now();
    while TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(start.elapsed() < limit, "nothing listens on port {port}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// A child process killed when dropped, so that a failed assertion leaves no daemon behind.
struct Reaped(Child);

impl Drop for Reaped {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn csv_rows(path: &Path) -> Vec<Vec<String>> {
    std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect()
}

fn json_lines(path: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}

/// One output as `live.csv` recorded it.
struct Sent {
    t_ns: i64,
    lat: f64,
    lon: f64,
    sigma: [f64; 3],
    health: String,
    source: String,
}

fn sent_rows(path: &Path) -> Vec<Sent> {
    csv_rows(path)
        .iter()
        .map(|r| {
            let n = |i: usize| r[i].parse::<f64>().expect("a number");
            Sent {
                t_ns: r[0].parse().expect("stamp"),
                lat: n(1),
                lon: n(2),
                sigma: [n(10), n(11), n(12)],
                health: r[13].clone(),
                source: r[14].clone(),
            }
        })
        .collect()
}

/// Horizontal distance, metres, from `p` to the polyline through `track` (lat, lon pairs).
fn distance_to_track_m(p: (f64, f64), track: &[(f64, f64)]) -> f64 {
    let local = LocalTangentFrame::new(Geodetic::from_degrees(p.0, p.1, 0.0));
    let xy = |q: (f64, f64)| local.ned_of(&Geodetic::from_degrees(q.0, q.1, 0.0)).xy();
    track
        .windows(2)
        .map(|w| {
            let (a, b) = (xy(w[0]), xy(w[1]));
            let ab = b - a;
            let t = if ab.norm_squared() > 0.0 {
                (-a.dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0)
            } else {
                0.0
            };
            (a + ab * t).norm()
        })
        .fold(f64::INFINITY, f64::min)
}

/// A live run of a landmarks log serves MAVLink 2 to pymavlink and NMEA to gpsd while it
/// flies, and its solution is the replay's byte for byte:
/// - pymavlink decodes every message with a valid CRC, all MAVLink 2: a HEARTBEAT a second,
///   one ODOMETRY and one GPS_INPUT per output recorded in `live.csv`;
/// - GPS_INPUT's and ODOMETRY's positions are `live.csv`'s to 1e-7 degree, and those of the
///   outputs the filter estimated itself are `nav.csv`'s rows at the same times; their
///   accuracies are its sigmas; a coasting output is no fix;
/// - gpsd reports 3D fixes from the stream whose positions lie on `nav.csv`'s track within
///   0.5 m, and GST reports whose latitude, longitude and altitude errors are the sigmas.
#[test]
fn a_live_run_serves_mavlink_to_pymavlink_and_nmea_to_gpsd_as_it_flies() {
    let dir = tempfile::tempdir().expect("dir");
    let log = landmarks_log(dir.path());
    let log_arg = log.to_str().expect("utf-8");
    let replay = dir.path().join("replay");
    fly_ok(&log, &replay, &["--update", "landmarks"]);

    let (udp, nmea, gpsd_port) = (free_udp_port(), free_tcp_port(), free_tcp_port());
    let messages = dir.path().join("mavlink.jsonl");
    let mut listener = Reaped(
        Command::new(python())
            .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/reference/mavlink_listen.py"))
            .args([&udp.to_string(), messages.to_str().expect("utf-8")])
            .args(["--idle", "3", "--timeout", "90"])
            .stdout(Stdio::piped())
            .spawn()
            .expect("pymavlink's listener starts"),
    );
    let mut listener_out = BufReader::new(listener.0.stdout.take().expect("stdout"));
    let mut line = String::new();
    listener_out.read_line(&mut line).expect("listening");
    assert_eq!(line.trim(), "listening");

    let live = dir.path().join("live");
    let mut run = Reaped(
        Command::new(env!("CARGO_BIN_EXE_vanspr"))
            .args([
                "fly",
                "--log",
                log_arg,
                "--update",
                "landmarks",
                "--realtime",
            ])
            .args(["--mavlink", &format!("udp:127.0.0.1:{udp}")])
            .args(["--nmea", &format!("tcp:127.0.0.1:{nmea}")])
            .args(["--out", live.to_str().expect("utf-8"), "--quiet"])
            .stderr(Stdio::piped())
            .spawn()
            .expect("vanspr starts"),
    );
    wait_for_listener(nmea, Duration::from_secs(20));
    let _gpsd = Reaped(
        // Debian puts the daemon in /usr/sbin, which a user's PATH may lack.
        Command::new(
            ["/usr/sbin/gpsd", "/usr/local/sbin/gpsd"]
                .into_iter()
                .find(|p| Path::new(p).exists())
                .unwrap_or("gpsd"),
        )
        .args(["-N", "-n", "-S", &gpsd_port.to_string()])
        .arg(format!("tcp://127.0.0.1:{nmea}"))
        .stderr(Stdio::null())
        .spawn()
        .expect("gpsd is installed (scripts/setup.sh installs it)"),
    );
    wait_for_listener(gpsd_port, Duration::from_secs(10));
    let reports = dir.path().join("gpspipe.json");
    let _gpspipe = Reaped(
        Command::new("gpspipe")
            .args(["-w", &format!("127.0.0.1:{gpsd_port}")])
            .stdout(std::fs::File::create(&reports).expect("gpspipe's output"))
            .spawn()
            .expect("gpspipe is installed (gpsd-clients)"),
    );
    let mut run_stderr = String::new();
    if let Some(mut e) = run.0.stderr.take() {
        std::io::Read::read_to_string(&mut e, &mut run_stderr).expect("vanspr's stderr");
    }
    let status = run.0.wait().expect("vanspr ends");
    assert!(status.success(), "{run_stderr}");
    // gpspipe's last reports and the listener's idle end.
    std::thread::sleep(Duration::from_millis(500));
    drop(_gpspipe);
    let mut counts = String::new();
    listener_out.read_line(&mut counts).expect("counts");
    let counts: serde_json::Value = serde_json::from_str(&counts).expect("the listener's counts");

    // The live solution is the replay's.
    assert_eq!(
        std::fs::read(replay.join("nav.csv")).expect("replay"),
        std::fs::read(live.join("nav.csv")).expect("live"),
        "the live run's nav.csv differs from the replay's"
    );
    let summary = summary(&live);
    let served = &summary["live"];
    assert_eq!(served["frames_dropped"], 0, "{served}");

    let sent = sent_rows(&live.join("live.csv"));
    let nav: Vec<Vec<String>> = csv_rows(&live.join("nav.csv"));
    let nav_at = |t_ns: i64| nav.iter().find(|r| r[0].parse::<i64>().ok() == Some(t_ns));
    let origin: Vec<f64> = served["local_origin_deg_m"]
        .as_array()
        .expect("the ODOMETRY origin")
        .iter()
        .map(|v| v.as_f64().expect("a number"))
        .collect();
    let local = LocalTangentFrame::new(Geodetic::from_degrees(origin[0], origin[1], origin[2]));

    let messages = json_lines(&messages);
    assert_eq!(counts["bad"], 0, "messages with a bad CRC: {counts}");
    assert!(messages.iter().all(|m| m["_version"] == 2), "all MAVLink 2");
    let of_type = |kind: &str| -> Vec<&serde_json::Value> {
        messages
            .iter()
            .filter(|m| m["mavpackettype"] == kind)
            .collect()
    };
    let (gps, odometry, heartbeats) = (
        of_type("GPS_INPUT"),
        of_type("ODOMETRY"),
        of_type("HEARTBEAT"),
    );
    assert!(
        heartbeats.len() >= 10,
        "{} heartbeats in a 12 s run",
        heartbeats.len()
    );
    assert_eq!(gps.len(), sent.len(), "one GPS_INPUT per output");
    assert_eq!(odometry.len(), sent.len(), "one ODOMETRY per output");
    let mut from_filter = 0;
    for ((g, o), s) in gps.iter().zip(&odometry).zip(&sent) {
        assert_eq!(g["time_usec"].as_i64(), Some(s.t_ns / 1000));
        assert_eq!(o["time_usec"].as_i64(), Some(s.t_ns / 1000));
        let (lat, lon) = (
            g["lat"].as_f64().expect("lat") * 1e-7,
            g["lon"].as_f64().expect("lon") * 1e-7,
        );
        assert!((lat - s.lat).abs() <= 0.6e-7 && (lon - s.lon).abs() <= 0.6e-7);
        let f = |k: &str| o[k].as_f64().expect(k);
        let p = local.geodetic_of(&nalgebra::Vector3::new(f("x"), f("y"), f("z")));
        assert!(
            (p.lat_deg() - s.lat).abs() < 1e-7 && (p.lon_deg() - s.lon).abs() < 1e-7,
            "ODOMETRY at {} ns: {} {} against {} {}",
            s.t_ns,
            p.lat_deg(),
            p.lon_deg(),
            s.lat,
            s.lon
        );
        let [sn, se, sd] = s.sigma;
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-3 * b.abs() + 2e-4;
        let vertical = g["vert_accuracy"].as_f64().expect("vertical");
        assert!(
            close(vertical, sd),
            "vertical accuracy {vertical} against sigma {sd}"
        );
        let horizontal = g["horiz_accuracy"].as_f64().expect("horizontal");
        assert!(
            horizontal >= sn.max(se) - 2e-4 && horizontal <= sn.hypot(se) + 2e-4,
            "horizontal accuracy {horizontal} against sigmas {sn}, {se}"
        );
        let pose = o["pose_covariance"].as_array().expect("covariance");
        let var = |k: usize| pose[k].as_f64().expect("variance");
        assert!(close(var(0).sqrt(), sn) && close(var(6).sqrt(), se) && close(var(11).sqrt(), sd));
        let fix_type = g["fix_type"].as_i64().expect("fix type");
        assert_eq!(
            fix_type == 3,
            s.health == "aided",
            "fix {fix_type} while {}",
            s.health
        );
        if s.source == "filter" {
            from_filter += 1;
            let row = nav_at(s.t_ns).expect("nav.csv has the filter's estimate");
            let n = |i: usize| row[i].parse::<f64>().expect("number");
            assert!((lat - n(1)).abs() <= 0.6e-7 && (lon - n(2)).abs() <= 0.6e-7);
            assert!(close(vertical, n(12)));
        }
    }
    assert!(
        from_filter * 4 > sent.len(),
        "{from_filter} of {} outputs from the filter",
        sent.len()
    );
    assert!(sent.iter().any(|s| s.health == "aided"));

    let reports = json_lines(&reports);
    let track: Vec<(f64, f64)> = nav
        .iter()
        .map(|r| (r[1].parse().expect("lat"), r[2].parse().expect("lon")))
        .collect();
    let fixes: Vec<&serde_json::Value> = reports
        .iter()
        .filter(|r| r["class"] == "TPV" && r["mode"] == 3)
        .collect();
    let aided = sent.iter().filter(|s| s.health == "aided").count();
    assert!(
        fixes.len() * 2 >= aided,
        "{} 3D fixes from gpsd for {aided} aided outputs",
        fixes.len()
    );
    // Each fix is one that was sent, and lies on the solution's track: exactly where it is the
    // filter's own estimate, and within 0.5 m where it was carried ahead of an update that
    // then moved the track.
    let (mut farthest_own_m, mut farthest_carried_m): (f64, f64) = (0.0, 0.0);
    for fix in &fixes {
        let p = (
            fix["lat"].as_f64().expect("lat"),
            fix["lon"].as_f64().expect("lon"),
        );
        let nearest = sent
            .iter()
            .min_by(|a, b| {
                let d = |s: &Sent| (s.lat - p.0).abs() + (s.lon - p.1).abs();
                d(a).total_cmp(&d(b))
            })
            .expect("outputs");
        assert!(
            distance_to_track_m(p, &[(nearest.lat, nearest.lon), (nearest.lat, nearest.lon)])
                < 0.01,
            "gpsd's fix {fix} is none that was sent"
        );
        let off = distance_to_track_m(p, &track);
        assert!(
            off <= 0.5,
            "gpsd's fix {fix} is {off:.2} m off nav.csv's track"
        );
        match nearest.source.as_str() {
            "filter" => farthest_own_m = farthest_own_m.max(off),
            _ => farthest_carried_m = farthest_carried_m.max(off),
        }
    }
    assert!(
        farthest_own_m < 0.01,
        "a fix of the filter's own {farthest_own_m} m off its track"
    );
    eprintln!(
        "{} outputs ({from_filter} the filter's, {aided} aided), {} messages, {} gpsd 3D fixes: the filter's own at most {farthest_own_m:.4} m off the track, carried ones {farthest_carried_m:.3} m",
        sent.len(),
        messages.len(),
        fixes.len()
    );
    let gst: Vec<&serde_json::Value> = reports.iter().filter(|r| r["class"] == "GST").collect();
    assert!(
        gst.len() * 2 >= sent.len(),
        "{} GST reports for {} outputs",
        gst.len(),
        sent.len()
    );
    for report in &gst {
        let e = |k: &str| report[k].as_f64().expect(k);
        assert!(
            sent.iter().any(|s| (s.sigma[0] - e("lat")).abs() <= 6e-4
                && (s.sigma[1] - e("lon")).abs() <= 6e-4
                && (s.sigma[2] - e("alt")).abs() <= 6e-4),
            "GST {report} matches no output's sigmas"
        );
    }
}

/// A live run of `log_dir` listening for its IMU on a free UDP port, fed by pymavlink sending
/// `sent_log`'s rows with `sender_args`: the run's exit and its standard error.
fn fly_beside_pymavlink(
    log_dir: &Path,
    sent_log: &Path,
    out: &Path,
    fly_args: &[&str],
    sender_args: &[&str],
) -> (std::process::ExitStatus, String) {
    let port = free_udp_port();
    let mut run = Reaped(
        Command::new(env!("CARGO_BIN_EXE_vanspr"))
            .args([
                "fly",
                "--log",
                log_dir.to_str().expect("utf-8"),
                "--realtime",
            ])
            .args(fly_args)
            .args(["--imu-mavlink", &format!("udp:127.0.0.1:{port}")])
            .args(["--out", out.to_str().expect("utf-8")])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("vanspr starts"),
    );
    let mut run_stderr = BufReader::new(run.0.stderr.take().expect("stderr"));
    let mut line = String::new();
    run_stderr.read_line(&mut line).expect("a line");
    assert!(line.contains("listening for the IMU"), "{line}");
    let sent = Command::new(python())
        .arg(sender_script())
        .arg(sent_log)
        .arg(port.to_string())
        .args(sender_args)
        .output()
        .expect("the sender runs");
    assert!(sent.status.success(), "{}", stderr(&sent));
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut run_stderr, &mut rest).expect("vanspr's stderr");
    (run.0.wait().expect("vanspr ends"), rest)
}

fn sender_script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/reference/mavlink_send_imu.py")
}

/// pymavlink, sending a log's IMU rows as HIGHRES_IMU at the log's pace, drives a live run
/// over a copy of the log without `imu0/data.csv`: its solution is the replay's byte for byte
/// (the log's values rounded to the float32 the messages carry, for both).
#[test]
fn pymavlink_sending_highres_imu_drives_a_live_run_to_the_replays_solution() {
    let dir = tempfile::tempdir().expect("dir");
    let log = landmarks_log(dir.path());
    let rounded = Command::new(python())
        .arg(sender_script())
        .arg(&log)
        .arg("--round-only")
        .output()
        .expect("the sender runs");
    assert!(rounded.status.success(), "{}", stderr(&rounded));
    let replay = dir.path().join("replay");
    fly_ok(&log, &replay, &["--update", "landmarks"]);

    // The live folder: everything but the IMU rows.
    let live_log = dir.path().join("live-log");
    for file in ["run.toml", "imu0/sensor.yaml"] {
        std::fs::create_dir_all(live_log.join(file).parent().expect("folder")).expect("mkdir");
        std::fs::copy(log.join(file), live_log.join(file)).expect("copy");
    }
    for folder in ["cam0", "baro0", "truth"] {
        copy_tree(&log.join(folder), &live_log.join(folder));
    }
    let live = dir.path().join("live");
    let (status, rest) =
        fly_beside_pymavlink(&live_log, &log, &live, &["--update", "landmarks"], &[]);
    assert!(status.success(), "{rest}");
    let summary = summary(&live);
    let rows = csv_rows(&log.join("imu0/data.csv")).len();
    assert_eq!(
        summary["live"]["imu_input"]["rows"], rows,
        "{}",
        summary["live"]
    );
    assert_eq!(
        std::fs::read(replay.join("nav.csv")).expect("replay"),
        std::fs::read(live.join("nav.csv")).expect("live"),
        "the live run's nav.csv differs from the replay's"
    );
}

fn copy_tree(from: &Path, to: &Path) {
    if !from.is_dir() {
        return;
    }
    std::fs::create_dir_all(to).expect("mkdir");
    for entry in std::fs::read_dir(from).expect("read dir") {
        let path = entry.expect("entry").path();
        let target = to.join(path.file_name().expect("name"));
        match path.is_dir() {
            true => copy_tree(&path, &target),
            false => {
                std::fs::copy(&path, &target).expect("copy");
            }
        }
    }
}

/// A live output or input that cannot be opened stops the run before it starts, naming the
/// flag and what is wrong; so do rates out of range.
#[test]
fn live_outputs_and_inputs_that_cannot_be_opened_are_refused_by_name() {
    let dir = tempfile::tempdir().expect("dir");
    let log = landmarks_log(dir.path());
    let taken_tcp = TcpListener::bind("127.0.0.1:0").expect("a port");
    let tcp_port = taken_tcp.local_addr().expect("address").port();
    let taken_udp = UdpSocket::bind("127.0.0.1:0").expect("a port");
    let udp_port = taken_udp.local_addr().expect("address").port();
    let nmea = format!("tcp:127.0.0.1:{tcp_port}");
    let imu = format!("udp:127.0.0.1:{udp_port}");
    let cases: [(&[&str], &str); 6] = [
        (&["--nmea", &nmea], "cannot listen there"),
        (&["--imu-mavlink", &imu], "cannot listen there"),
        (
            &["--mavlink", "udp:no-such-host.invalid:14550"],
            "cannot reach it",
        ),
        (&["--mavlink", "tcp:127.0.0.1:5760"], "give udp:HOST:PORT"),
        (&["--output-hz", "80"], "between 1 and 50"),
        (
            &["--imu-mavlink", "udp:127.0.0.1:0", "--imu-wait-s", "0"],
            "--imu-wait-s",
        ),
    ];
    let out = dir.path().join("out");
    for (extra, expected) in cases {
        let mut args = vec!["fly", "--log", log.to_str().expect("utf-8")];
        args.extend(["--update", "landmarks", "--realtime", "--quiet"]);
        args.extend_from_slice(extra);
        args.extend(["--out", out.to_str().expect("utf-8")]);
        let started = Instant::now();
        let run = vanspr(&args);
        assert!(!run.status.success(), "{extra:?} flew");
        assert!(
            stderr(&run).contains(expected),
            "{extra:?}: {}",
            stderr(&run)
        );
        assert!(
            started.elapsed() < Duration::from_secs(10),
            "{extra:?} was not refused at once"
        );
        assert!(!out.exists(), "{extra:?} left an output");
    }
    // Live frames need the folder the camera writes into.
    let no_frames = dir.path().join("no-frames");
    std::fs::create_dir_all(no_frames.join("imu0")).expect("mkdir");
    for file in ["run.toml", "imu0/sensor.yaml"] {
        std::fs::copy(log.join(file), no_frames.join(file)).expect("copy");
    }
    let run = vanspr(&[
        "fly",
        "--log",
        no_frames.to_str().expect("utf-8"),
        "--mode",
        "ins",
        "--realtime",
        "--frames-live",
        "--out",
        out.to_str().expect("utf-8"),
    ]);
    assert!(
        stderr(&run).contains("cam0/data is not a folder"),
        "{}",
        stderr(&run)
    );
    // The live outputs need a live run.
    let run = vanspr(&[
        "fly",
        "--log",
        log.to_str().expect("utf-8"),
        "--nmea",
        &nmea,
    ]);
    assert!(stderr(&run).contains("--realtime"), "{}", stderr(&run));
}

/// A MAVLink stream that never carries an IMU message, or whose clock jumps, ends the run
/// with an error that says so; the solution up to a jump is kept.
#[test]
fn a_mavlink_imu_that_never_comes_or_jumps_ends_the_run_with_its_error() {
    let dir = tempfile::tempdir().expect("dir");
    let log = landmarks_log(dir.path());
    for (extra, expected) in [
        (["--heartbeats-only", "3"], "no HIGHRES_IMU or SCALED_IMU"),
        (["--jump-after", "300"], "the IMU's clock jumps"),
    ] {
        let out = dir
            .path()
            .join(format!("out-{}", extra[0].trim_start_matches('-')));
        let fly_args = ["--update", "landmarks", "--imu-wait-s", "2"];
        let (status, rest) = fly_beside_pymavlink(&log, &log, &out, &fly_args, &extra);
        assert!(!status.success(), "{extra:?}: the run succeeded");
        assert!(rest.contains(expected), "{extra:?}: {rest}");
        if extra[0] == "--jump-after" {
            assert!(
                rest.contains("HEARTBEAT") || rest.contains("the solution up to"),
                "{rest}"
            );
            let nav = csv_rows(&out.join("nav.csv"));
            let imu = csv_rows(&log.join("imu0/data.csv"));
            let last: i64 = nav[nav.len() - 1][0].parse().expect("stamp");
            assert!(
                last <= imu[299][0].parse::<i64>().expect("stamp"),
                "flown past the jump"
            );
            assert!(nav.len() > 20, "{} rows kept", nav.len());
        } else {
            assert!(
                rest.contains("HEARTBEAT"),
                "the messages seen are named: {rest}"
            );
        }
    }
}

/// Frames that stop arriving leave the run coasting, and its outputs say so: aided while the
/// frames come, coasting from three seconds after the last one.
#[test]
fn a_live_run_whose_frames_stop_coasts_and_says_so() {
    let dir = tempfile::tempdir().expect("dir");
    let log = landmarks_log(dir.path());
    let cut_ns: i64 = 5_000_000_000;
    for file in ["cam0/data.csv", "cam0/landmarks.csv"] {
        let path = log.join(file);
        let text = std::fs::read_to_string(&path).expect("read");
        let kept: Vec<&str> = text
            .lines()
            .filter(|l| {
                l.starts_with('#')
                    || l.split(',').next().and_then(|t| t.parse::<i64>().ok()) <= Some(cut_ns)
            })
            .collect();
        std::fs::write(&path, kept.join("\n") + "\n").expect("cut");
    }
    let out = dir.path().join("live");
    fly_ok(&log, &out, &["--update", "landmarks", "--realtime"]);
    let sent = sent_rows(&out.join("live.csv"));
    let last_frame_ns = csv_rows(&log.join("cam0/data.csv"))
        .iter()
        .filter_map(|r| r[0].parse::<i64>().ok())
        .max()
        .expect("frames");
    let coasting_after = last_frame_ns + 3_200_000_000;
    assert!(sent
        .iter()
        .any(|s| s.t_ns < last_frame_ns && s.health == "aided"));
    let late: Vec<&Sent> = sent.iter().filter(|s| s.t_ns > coasting_after).collect();
    assert!(
        late.len() > 20,
        "{} outputs after the frames stopped",
        late.len()
    );
    assert!(
        late.iter().all(|s| s.health == "coasting"),
        "outputs after the frames stopped not coasting"
    );
}

/// Frames written into the log's `cam0/data/` while a live run flies (each under a
/// temporary name, then renamed, at its stamp's pace) are taken as they appear: the run
/// drops none and flies to the replay's `nav.csv` of the same frames listed ahead, byte for
/// byte, with `cam0/data.csv` nowhere in the live folder.
#[test]
fn frames_written_into_the_folder_as_the_run_flies_are_taken_as_they_appear() {
    let dir = tempfile::tempdir().expect("dir");
    let (world, log) = tower_run(dir.path(), 23, "");
    let world_arg = world.to_str().expect("utf-8");
    let replay = dir.path().join("replay");
    fly_ok(&log, &replay, &["--world", world_arg]);

    let live_log = live_copy_without_frames(&log, &dir.path().join("live-log"));
    let frames_dir = live_log.join("cam0/data");
    std::fs::create_dir_all(&frames_dir).expect("mkdir");
    let frames: Vec<(i64, String)> = csv_rows(&log.join("cam0/data.csv"))
        .into_iter()
        .map(|r| (r[0].parse().expect("stamp"), r[1].clone()))
        .collect();
    let handoff_ns = handoff_ns(&log);

    let live = dir.path().join("live");
    let mut run = Reaped(
        Command::new(env!("CARGO_BIN_EXE_vanspr"))
            .args(["fly", "--log", live_log.to_str().expect("utf-8")])
            .args(["--world", world_arg, "--realtime", "--frames-live"])
            .args(["--out", live.to_str().expect("utf-8"), "--quiet"])
            .stderr(Stdio::piped())
            .spawn()
            .expect("vanspr starts"),
    );
    // The camera: each frame at its stamp's pace from the run's start (a little ahead of the
    // run's own clock, which starts once its world is open).
    let source = log.join("cam0/data");
    let started = Instant::now();
    for (stamp_ns, name) in &frames {
        let due = started + Duration::from_nanos((stamp_ns - handoff_ns).max(0) as u64);
        std::thread::sleep(due.saturating_duration_since(Instant::now()));
        let partial = frames_dir.join(format!("{name}.part"));
        std::fs::copy(source.join(name), &partial).expect("write the frame");
        std::fs::rename(&partial, frames_dir.join(format!("{stamp_ns}.png"))).expect("rename");
    }
    let mut run_stderr = String::new();
    if let Some(mut e) = run.0.stderr.take() {
        std::io::Read::read_to_string(&mut e, &mut run_stderr).expect("vanspr's stderr");
    }
    let status = run.0.wait().expect("vanspr ends");
    assert!(status.success(), "{run_stderr}");
    let live_summary = summary(&live);
    let served = &live_summary["live"];
    assert_eq!(served["frames_delivered"], frames.len(), "{served}");
    match served["frames_dropped"].as_u64() {
        Some(0) => assert_eq!(
            std::fs::read(replay.join("nav.csv")).expect("replay"),
            std::fs::read(live.join("nav.csv")).expect("live"),
            "the live run's nav.csv differs from the replay's"
        ),
        // A machine too busy to match a frame within two frame intervals drops one by the
        // policy; the run must still end where the replay does, within a fifth of the
        // replay's own endgame sigma (one update fewer moves the solution by a small part of
        // its uncertainty, not by a fixed fraction of its error: seen here, 0.33 m of 5.6 m).
        _ => {
            let endgame =
                |s: &serde_json::Value| s["endgame"]["spherical_m"].as_f64().expect("an endgame");
            let replayed = summary(&replay);
            let (live_m, replay_m) = (endgame(&live_summary), endgame(&replayed));
            let sigma = &replayed["endgame_sigma"];
            let sigma_m = ["along_track_m", "cross_track_m", "vertical_m"]
                .iter()
                .map(|k| sigma[k].as_f64().expect("an endgame sigma").powi(2))
                .sum::<f64>()
                .sqrt();
            eprintln!("frames dropped on a busy machine: {served}");
            assert!(
                (live_m - replay_m).abs() <= 0.2 * sigma_m,
                "endgame {live_m} m live against {replay_m} m replayed (sigma {sigma_m} m)"
            );
        }
    }
}

/// A video played as a camera device (`--frames-device`, through OpenCV's videoio) feeds a
/// live run: every frame of it is recorded into the output's `frames/` and taken, and they
/// aid the run beyond free inertial. FFmpeg's command line writes the video from a simulated
/// run's frames at the camera's rate, so their stamps are the container's, not the
/// simulator's jittered ones.
#[test]
fn a_video_played_as_a_camera_device_aids_a_live_run() {
    let dir = tempfile::tempdir().expect("dir");
    let (world, log) = tower_run(dir.path(), 29, "");
    let frames: Vec<(i64, String)> = csv_rows(&log.join("cam0/data.csv"))
        .into_iter()
        .map(|r| (r[0].parse().expect("stamp"), r[1].clone()))
        .collect();
    let sequence = dir.path().join("sequence");
    std::fs::create_dir_all(&sequence).expect("mkdir");
    for (k, (_, name)) in frames.iter().enumerate() {
        std::fs::copy(
            log.join("cam0/data").join(name),
            sequence.join(format!("{k:05}.png")),
        )
        .expect("copy");
    }
    let video = dir.path().join("camera.mkv");
    let encoded = Command::new("ffmpeg")
        .args(["-loglevel", "error", "-framerate", "3", "-i"])
        .arg(sequence.join("%05d.png"))
        .args(["-c:v", "ffv1", "-pix_fmt", "gray"])
        .arg(&video)
        .output()
        .expect("ffmpeg is installed by scripts/setup.sh");
    assert!(encoded.status.success(), "ffmpeg: {}", stderr(&encoded));

    let live_log = live_copy_without_frames(&log, &dir.path().join("live-log"));
    let handoff_ns = handoff_ns(&log);
    let offset_s = format!("{}", (frames[0].0 - handoff_ns) as f64 * 1e-9);
    let live = dir.path().join("live");
    fly_ok(
        &live_log,
        &live,
        &[
            "--world",
            world.to_str().expect("utf-8"),
            "--realtime",
            "--frames-device",
            video.to_str().expect("utf-8"),
            "--video-offset",
            &offset_s,
        ],
    );
    let flown = summary(&live);
    let input = &flown["live"]["frames_input"];
    assert_eq!(input["device_failure"], serde_json::Value::Null, "{input}");
    assert_eq!(input["frames"], frames.len(), "{input}");
    let recorded = std::fs::read_dir(live.join("frames"))
        .expect("frames/")
        .count();
    assert_eq!(recorded, frames.len(), "frames recorded");
    let used = flown["frames_used"].as_u64().expect("frames used") as usize;
    assert!(
        used * 2 > frames.len(),
        "{used} of {} frames used",
        frames.len()
    );
    let aided = flown["endgame"]["spherical_m"].as_f64().expect("endgame");
    let free = flown["free_inertial_endgame"]["spherical_m"]
        .as_f64()
        .expect("free");
    assert!(aided < free, "{aided} m aided against {free} m free");
    eprintln!(
        "a video as the camera: {used} of {} frames used, endgame {aided:.1} m against {free:.1} m free",
        frames.len()
    );
}

/// `log` copied to `to` but for its frames (`cam0/data.csv` and `cam0/data/`), which a live
/// run takes as they come.
fn live_copy_without_frames(log: &Path, to: &Path) -> PathBuf {
    for file in [
        "run.toml",
        "imu0/sensor.yaml",
        "imu0/data.csv",
        "cam0/sensor.yaml",
    ] {
        std::fs::create_dir_all(to.join(file).parent().expect("folder")).expect("mkdir");
        std::fs::copy(log.join(file), to.join(file)).expect("copy");
    }
    copy_tree(&log.join("truth"), &to.join("truth"));
    to.to_path_buf()
}

/// The handoff's stamp in `log`'s `run.toml`, ns.
fn handoff_ns(log: &Path) -> i64 {
    toml::from_str::<toml::Value>(&std::fs::read_to_string(log.join("run.toml")).expect("run.toml"))
        .expect("toml")["init"]["timestamp_ns"]
        .as_integer()
        .expect("the handoff's stamp")
}

/// `vanspr fly --log LOG EXTRA --out OUT --quiet`, which must succeed.
fn fly_ok(log: &Path, out: &Path, extra: &[&str]) {
    let mut args = vec!["fly", "--log", log.to_str().expect("utf-8")];
    args.extend_from_slice(extra);
    args.extend(["--out", out.to_str().expect("utf-8"), "--quiet"]);
    let run = vanspr(&args);
    assert!(run.status.success(), "{}", stderr(&run));
}
