//! Hostile inputs, as a user handed a malicious or broken log or world would meet them: each
//! case is one change to a valid log or world folder, and the outcome it must have (refused by
//! name, or warned and summarized), within a bounded time and a bounded output, with nothing
//! overwritten and nothing outside the inputs opened (`strace`, where installed).

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::util::*;

/// `vworld`, built beside `vanspr` (by `make build`, and by `cargo test --workspace`).
fn vworld_program() -> PathBuf {
    let path = Path::new(env!("CARGO_BIN_EXE_vanspr")).with_file_name("vworld");
    assert!(path.is_file(), "{} is built (make build)", path.display());
    path
}

/// The longest any case may take before it counts as a hang.
const HANG_S: u64 = 60;
/// The most output a refusal or a warning may print, bytes.
const MOST_OUTPUT_BYTES: usize = 8_000;

/// How a case must end.
enum Outcome {
    /// Exit status 2, the message on stderr.
    Refused(&'static str),
    /// Success, the message in the output.
    Warned(&'static str),
}

/// What ran: exit status (None when killed as hung), stdout and stderr, seconds.
struct Ran {
    code: Option<i32>,
    out: String,
    err: String,
    seconds: f64,
}

/// Run `program args` with stdin closed, killed after [`HANG_S`].
fn run_bounded(program: &Path, args: &[String]) -> Ran {
    let started = Instant::now();
    let mut child = Command::new(program)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn");
    // Read the pipes on their own threads, so a chatty child never blocks on a full pipe.
    let take = |mut pipe: Box<dyn std::io::Read + Send>| {
        std::thread::spawn(move || {
            let mut text = Vec::new();
            let _ = pipe.read_to_end(&mut text);
            String::from_utf8_lossy(&text).into_owned()
        })
    };
    let out = take(Box::new(child.stdout.take().expect("stdout")));
    let err = take(Box::new(child.stderr.take().expect("stderr")));
    let code = loop {
        if let Some(status) = child.try_wait().expect("wait") {
            break status.code();
        }
        if started.elapsed() > Duration::from_secs(HANG_S) {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    Ran {
        code,
        out: out.join().unwrap_or_default(),
        err: err.join().unwrap_or_default(),
        seconds: started.elapsed().as_secs_f64(),
    }
}

fn edit(path: &Path, from: &str, to: &str) {
    let text = std::fs::read_to_string(path).expect("read");
    assert!(text.contains(from), "{} holds {from:?}", path.display());
    std::fs::write(path, text.replacen(from, to, 1)).expect("write");
}

fn mkfifo(path: &Path) {
    let _ = std::fs::remove_file(path);
    let made = Command::new("mkfifo").arg(path).status();
    assert!(made.is_ok_and(|s| s.success()), "mkfifo {}", path.display());
}

fn link_to(path: &Path, target: &str) {
    let _ = std::fs::remove_file(path);
    std::os::unix::fs::symlink(target, path).expect("symlink");
}

/// A valid camera beside the fixture's IMU: the thesis's lens, looking forward, and two frames
/// (not on disk: a dropped frame is a warning).
const CAMERA_YAML: &str = "sensor_type: camera
rate_hz: 2.0
resolution: [800, 533]
camera_model: pinhole
intrinsics: [1110.0, 1110.0, 400.0, 266.5]
distortion_model: radtan
distortion_coefficients: [-0.17362, 0.20613, 0.0, 0.0]
T_BS:
  cols: 4
  rows: 4
  data: [0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
";
const FRAMES_CSV: &str = "#timestamp [ns],filename\n1500000000,1500000000.png\n2500000000,2500000000.png\n";

fn add_camera(log: &Path) {
    std::fs::create_dir_all(log.join("cam0/data")).expect("cam0");
    std::fs::write(log.join("cam0/sensor.yaml"), CAMERA_YAML).expect("camera");
    std::fs::write(log.join("cam0/data.csv"), FRAMES_CSV).expect("frames");
}

/// A short cruise to simulate.
const SCENARIO: &str = "format = \"vanspr-scenario/1\"\nname = \"hostile\"\nseed = 11\n[profile]\nkind = \"cruise\"\nlat_deg = -33.9\nlon_deg = 151.2\nground_h_m = 20.0\nagl_ft = 2000.0\ntrack_deg = 300.0\nduration_s = 5.0\n";

type Prepare = fn(&Path);

/// The log cases: a name, the change to the fixture log (a writable copy), the command (`LOG`
/// and `OUT` stand for the log and an output folder beside it), and the outcome.
fn log_cases() -> Vec<(&'static str, Prepare, &'static [&'static str], Outcome)> {
    use Outcome::*;
    const CHECK: &[&str] = &["check-log", "LOG"];
    const FLY: &[&str] = &["fly", "--quiet", "--mode", "ins", "--log", "LOG", "--out", "OUT"];
    vec![
        ("frame listed as /etc/passwd", |log| {
            add_camera(log);
            edit(&log.join("cam0/data.csv"), "1500000000.png", "/etc/passwd");
        }, CHECK, Refused("is not a file name inside cam0/data/")),
        ("frame listed through ..", |log| {
            add_camera(log);
            edit(&log.join("cam0/data.csv"), "1500000000.png", concat!("..", "/..", "/x.png"));
        }, CHECK, Refused("is not a file name inside cam0/data/")),
        ("frame name of 10 MB", |log| {
            add_camera(log);
            edit(&log.join("cam0/data.csv"), "1500000000.png", &"/x".repeat(5_000_000));
        }, CHECK, Refused("(10000000 bytes)")),
        ("imu0/data.csv a FIFO", |log| mkfifo(&log.join("imu0/data.csv")), CHECK, Refused("a FIFO, not a regular file")),
        ("run.toml a FIFO", |log| mkfifo(&log.join("run.toml")), CHECK, Refused("a FIFO, not a regular file")),
        ("imu0/sensor.yaml a link to /dev/zero", |log| link_to(&log.join("imu0/sensor.yaml"), "/dev/zero"), CHECK, Refused("a device, not a regular file")),
        ("cam0/data.csv a link to /dev/zero", |log| {
            add_camera(log);
            link_to(&log.join("cam0/data.csv"), "/dev/zero");
        }, CHECK, Refused("a device, not a regular file")),
        ("frames a FIFO and a link to /dev/zero", |log| {
            add_camera(log);
            mkfifo(&log.join("cam0/data/1500000000.png"));
            link_to(&log.join("cam0/data/2500000000.png"), "/dev/zero");
        }, CHECK, Warned("2 listed frames are not regular files (first: 1500000000.png: a FIFO, not a regular file")),
        ("a million duplicate IMU rows", |log| {
            let path = log.join("imu0/data.csv");
            let text = std::fs::read_to_string(&path).expect("imu");
            let row = text.lines().nth(1).expect("a row").to_string() + "\n";
            let mut all = String::with_capacity(text.len() + row.len() * 1_000_000);
            let (header, rest) = text.split_at(text.find('\n').expect("header") + 1);
            all.push_str(header);
            all.push_str(&row.repeat(1_000_000));
            all.push_str(rest.split_once('\n').expect("rows").1);
            std::fs::write(&path, all).expect("write");
        }, CHECK, Warned("... and 999994 more like the 5 above")),
        ("an IMU field of 10 MB", |log| {
            edit(&log.join("imu0/data.csv"), "5.973350909440421e-05", &"7".repeat(10_000_000));
        }, CHECK, Refused("is \"7777777777")),
        ("100,000 nested brackets in imu0/sensor.yaml", |log| {
            let path = log.join("imu0/sensor.yaml");
            let text = std::fs::read_to_string(&path).expect("yaml");
            let deep = format!("{}{}", "[".repeat(100_000), "]".repeat(100_000));
            std::fs::write(&path, format!("{text}comment: {deep}\n")).expect("write");
        }, CHECK, Refused("brackets nested deeper than 16")),
        ("a 2 MB run.toml", |log| {
            let path = log.join("run.toml");
            let text = std::fs::read_to_string(&path).expect("toml");
            std::fs::write(&path, format!("{text}{}", "#".repeat(2 << 20))).expect("write");
        }, CHECK, Refused("more than the 1048576 such a file can hold")),
        ("handoff position sigma 1e300", |log| edit(&log.join("run.toml"), "sigma_pos_ned_m = [1.0, 1.0, 1.0]", "sigma_pos_ned_m = [1e300, 1.0, 1.0]"), CHECK, Refused("sigma_pos_ned_m 1e300 m is wider than")),
        ("attitude sigma over 180 deg", |log| edit(&log.join("run.toml"), "sigma_rpy_deg = [0.01, 0.01, 0.01]", "sigma_rpy_deg = [0.01, 0.01, 200.0]"), CHECK, Refused("sigma_rpy_deg 200 deg is wider than 180")),
        ("handoff at the pole", |log| edit(&log.join("run.toml"), "lat_deg = 35.0", "lat_deg = 90.0"), CHECK, Refused("of a pole")),
        ("handoff 5,000 km up", |log| edit(&log.join("run.toml"), "h_m = 0.0", "h_m = 5.0e6"), CHECK, Refused("is not an aircraft's height")),
        ("handoff at 100 km/s", |log| edit(&log.join("run.toml"), "vel_ned_mps = [0.0, 0.0, 0.0]", "vel_ned_mps = [100000.0, 0.0, 0.0]"), CHECK, Refused("faster than the 1000 m/s")),
        ("unknown key atop run.toml", |log| edit(&log.join("run.toml"), "epoch = ", "epoc = \"gps\"\nepoch = "), CHECK, Refused("unknown field `epoc`")),
        ("an IMU lever arm of 1,000 m", |log| edit(&log.join("imu0/sensor.yaml"), "1.0, 0.0, 0.0, 0.0,", "1.0, 0.0, 0.0, 1000.0,"), CHECK, Refused("1000 m from the body origin")),
        ("accelerometer range below gravity", |log| {
            let path = log.join("imu0/sensor.yaml");
            let text = std::fs::read_to_string(&path).expect("yaml");
            std::fs::write(&path, format!("{text}accelerometer_range: 5.0\n")).expect("write");
        }, CHECK, Refused("is below gravity")),
        ("a misspelt IMU key", |log| edit(&log.join("imu0/sensor.yaml"), "gyroscope_bias_tau:", "gyroscope_bias_taus:"), CHECK, Refused("unknown field `gyroscope_bias_taus`")),
        ("principal point outside the image", |log| {
            add_camera(log);
            edit(&log.join("cam0/sensor.yaml"), "400.0, 266.5", "4000.0, 266.5");
        }, CHECK, Refused("lies outside the 800x533 image")),
        ("distortion coefficients of 1e12", |log| {
            add_camera(log);
            edit(&log.join("cam0/sensor.yaml"), "-0.17362, 0.20613", "1e12, 1e12");
        }, CHECK, Refused("do not describe a lens")),
        ("camera rate_hz NaN", |log| {
            add_camera(log);
            edit(&log.join("cam0/sensor.yaml"), "rate_hz: 2.0", "rate_hz: .nan");
        }, CHECK, Refused("rate_hz must be finite and positive")),
        ("timeshift_cam_imu NaN", |log| {
            add_camera(log);
            std::fs::write(log.join("cam0/sensor.yaml"), format!("{CAMERA_YAML}timeshift_cam_imu: .nan\ntimeshift_cam_imu_sigma_s: 0.01\n")).expect("write");
        }, CHECK, Refused("timeshift_cam_imu NaN s is not a time shift")),
        ("a misspelt camera key", |log| {
            add_camera(log);
            std::fs::write(log.join("cam0/sensor.yaml"), format!("{CAMERA_YAML}timeshift_cam_imu_s: 0.01\n")).expect("write");
        }, CHECK, Refused("unknown field `timeshift_cam_imu_s`")),
        ("a camera lever arm of 1,000 m", |log| {
            add_camera(log);
            edit(&log.join("cam0/sensor.yaml"), "data: [0.0, 0.0, 1.0, 0.0,", "data: [0.0, 0.0, 1.0, 1000.0,");
        }, CHECK, Refused("1000 m from the body origin")),
        ("a 10 s timeshift puts frames past the IMU", |log| {
            add_camera(log);
            // Stamped inside the IMU's span, but 10 s late in the IMU's clock.
            std::fs::write(log.join("cam0/sensor.yaml"), format!("{CAMERA_YAML}timeshift_cam_imu: 10.0\n")).expect("write");
        }, CHECK, Warned("2 frames are stamped after the IMU stream's last row (3000000000 ns), the stated timeshift_cam_imu of 10 s applied")),
        ("--out is the log folder", |log| {
            std::fs::write(log.join("summary.json"), "{}").expect("an earlier run's summary");
        }, &["fly", "--quiet", "--mode", "ins", "--log", "LOG", "--out", "LOG"], Refused("is the input")),
        ("--out holds the log folder", |_| {}, &["fly", "--quiet", "--mode", "ins", "--log", "LOG", "--out", "LOG/.."], Refused("holds the input")),
        ("--world a FIFO", |log| mkfifo(&log.join("world.vw")), &["fly", "--quiet", "--log", "LOG", "--world", "LOG/world.vw", "--out", "OUT"], Refused("a FIFO, not a regular file")),
        ("sim --out onto a flight's log", |log| {
            std::fs::write(log.join("scenario.toml"), SCENARIO).expect("scenario");
        }, &["sim", "LOG/scenario.toml", "--out", "LOG", "--quiet"], Refused("is not a log the simulator wrote")),
        ("calibrate --out onto the log's cam0/sensor.yaml", add_camera, &["calibrate", "--log", "LOG", "--out", "LOG/cam0/sensor.yaml", "--quiet"], Refused("lies inside the input")),
        ("a clean log flies", |_| {}, FLY, Warned("")),
    ]
}

/// Every log case ends as it must, bounded in time and output, and the log's files are as
/// they were but for the case's own change.
#[test]
fn hostile_logs_end_in_a_clear_refusal_or_a_stated_warning() {
    let vanspr = PathBuf::from(env!("CARGO_BIN_EXE_vanspr"));
    let mut failures = Vec::new();
    for (name, prepare, command, outcome) in log_cases() {
        let dir = tempfile::tempdir().expect("dir");
        let log = dir.path().join("log");
        let fixture = copy_fixture("stationary-2s");
        std::fs::rename(fixture.path(), &log).expect("the log in place");
        prepare(&log);
        let before = snapshot(&log);
        let args: Vec<String> = command
            .iter()
            .map(|a| {
                a.replace("LOG", &log.display().to_string())
                    .replace("OUT", &dir.path().join("out").display().to_string())
            })
            .collect();
        let ran = run_bounded(&vanspr, &args);
        let printed = ran.out.len() + ran.err.len();
        let verdict = match (&outcome, ran.code) {
            (_, None) => Some(format!("hung (killed after {HANG_S} s)")),
            (Outcome::Refused(said), Some(2)) if ran.err.contains(said) => None,
            (Outcome::Warned(said), Some(0)) if (ran.out.contains(said) || ran.err.contains(said)) => None,
            (_, Some(code)) => Some(format!("exit {code}")),
        };
        let verdict = verdict.or_else(|| {
            (printed > MOST_OUTPUT_BYTES).then(|| format!("printed {printed} bytes"))
        });
        let verdict = verdict.or_else(|| {
            (snapshot(&log) != before).then(|| "changed the log's files".to_string())
        });
        println!(
            "{name:<50} {:>6.2} s  {}: {}",
            ran.seconds,
            verdict.as_deref().unwrap_or("as it must"),
            said(&ran, &outcome)
        );
        if let Some(why) = verdict {
            let tail: String = ran.err.chars().take(600).collect();
            failures.push(format!("{name}: {why}\n  stderr: {tail}"));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// What a command said, for the table: the line holding what the case expects, else the
/// last line it printed.
fn said(ran: &Ran, outcome: &Outcome) -> String {
    let expected = match outcome {
        Outcome::Refused(text) | Outcome::Warned(text) => *text,
    };
    let mut lines = ran.out.lines().chain(ran.err.lines()).filter(|l| !l.trim().is_empty());
    let line = match expected.is_empty() {
        true => lines.next_back(),
        false => lines.find(|l| l.contains(expected)),
    };
    line.unwrap_or("").trim().chars().take(160).collect()
}

/// Each regular file under `dir` (links not followed) with its bytes' CRC-32, and every other
/// entry by kind.
fn snapshot(dir: &Path) -> Vec<(PathBuf, String)> {
    let mut all = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(folder) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&folder) else {
            continue;
        };
        for entry in entries.flatten() {
            let path = entry.path();
            let Ok(kind) = entry.file_type() else { continue };
            let what = if kind.is_dir() {
                stack.push(path.clone());
                "folder".to_string()
            } else if kind.is_file() {
                let bytes = std::fs::read(&path).unwrap_or_default();
                format!("{:08x}", crc32fast::hash(&bytes))
            } else {
                "special".to_string()
            };
            all.push((path, what));
        }
    }
    all.sort();
    all
}

/// A world folder: a small manifest over a copy of the range world's DTED tile, and a box
/// measured as a glTF with its buffer beside it.
fn world_folder(dir: &Path) -> PathBuf {
    let root = vanspr_fixtures::repo_root();
    let dted = dir.join("n00_e006_3arc_v2.dt1");
    std::fs::copy(root.join("tiles/dted1-n00e006/n00_e006_3arc_v2.dt1"), &dted).expect("dted");
    let manifest = dir.join("hostile.toml");
    std::fs::write(
        &manifest,
        r#"format = "vworld-manifest/2"
name = "hostile"

[[elevation]]
path = "n00_e006_3arc_v2.dt1"
kind = "dted"
vertical_datum = "egm96"
crop = [813, 834, 41, 41]
le90_m = 6.0
ce90_m = 20.0

[terrain]
lod_max_error_m = [4.0]

[[object]]
name = "box"
shape = "mesh"
mesh = "box/box.gltf"
lat_deg = 0.3059303
lon_deg = 6.7114064
"#,
    )
    .expect("manifest");
    std::fs::create_dir(dir.join("box")).expect("box");
    write_box_gltf(&dir.join("box"), "box.bin");
    manifest
}

/// A 2 x 3 x 1 m box as a glTF whose buffer is at `uri`; its buffer written as `box.bin`.
fn write_box_gltf(dir: &Path, uri: &str) {
    let vertices: Vec<[f32; 3]> = (0..8)
        .map(|i| {
            [
                if i & 1 == 0 { -1.0 } else { 1.0 },
                if i & 2 == 0 { 0.0 } else { 3.0 },
                if i & 4 == 0 { -0.5 } else { 0.5 },
            ]
        })
        .collect();
    let quads = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]];
    let indices: Vec<u32> = quads
        .iter()
        .flat_map(|[a, b, c, d]| [*a, *b, *c, *a, *c, *d])
        .collect();
    let mut bin: Vec<u8> = vertices.iter().flatten().flat_map(|x| x.to_le_bytes()).collect();
    let index_offset = bin.len();
    bin.extend(indices.iter().flat_map(|i| i.to_le_bytes()));
    std::fs::write(dir.join("box.bin"), &bin).expect("bin");
    let json = format!(
        r#"{{"asset":{{"version":"2.0"}},"scene":0,"scenes":[{{"nodes":[0]}}],"nodes":[{{"mesh":0}}],
        "meshes":[{{"primitives":[{{"attributes":{{"POSITION":0}},"indices":1}}]}}],
        "buffers":[{{"uri":{uri:?},"byteLength":{}}}],
        "bufferViews":[{{"buffer":0,"byteOffset":0,"byteLength":{index_offset}}},{{"buffer":0,"byteOffset":{index_offset},"byteLength":{}}}],
        "accessors":[{{"bufferView":0,"componentType":5126,"count":8,"type":"VEC3","min":[-1,0,-0.5],"max":[1,3,0.5]}},
                     {{"bufferView":1,"componentType":5125,"count":36,"type":"SCALAR"}}]}}"#,
        bin.len(),
        bin.len() - index_offset
    );
    std::fs::write(dir.join("box.gltf"), json).expect("gltf");
}

/// A raw raster outside the world folder that a VRT, a glTF or a tile index might point at.
const SECRET: &str = "a secret outside the world folder";

type PrepareWorld = fn(&Path, &Path);

/// The world cases: the change to a valid world folder (given the folder and a secret file
/// outside it), the `vworld` command (`MANIFEST`, `DIR` and `SECRET` stand for the manifest,
/// the folder and the secret), and the outcome.
fn world_cases() -> Vec<(&'static str, PrepareWorld, &'static [&'static str], Outcome)> {
    use Outcome::*;
    const BUILD: &[&str] = &["build", "MANIFEST", "-o", "DIR/out.vw", "--quiet"];
    vec![
        ("-o onto the manifest", |_, _| {}, &["build", "MANIFEST", "-o", "MANIFEST", "--quiet"], Refused("exists and is not a world package")),
        ("-o onto the elevation source", |_, _| {}, &["build", "MANIFEST", "-o", "DIR/n00_e006_3arc_v2.dt1", "--quiet"], Refused("exists and is not a world package")),
        ("-o onto a folder", |dir, _| std::fs::create_dir(dir.join("out.vw")).expect("folder"), BUILD, Refused("exists and is not a world package")),
        ("glTF buffer at an absolute path", |dir, secret| write_box_gltf(&dir.join("box"), &secret.display().to_string()), BUILD, Refused("leaves the glTF's folder")),
        ("glTF buffer through ..", |dir, _| write_box_gltf(&dir.join("box"), concat!("..", "/..", "/secret.bin")), BUILD, Refused("leaves the glTF's folder")),
        ("glTF buffer as file://", |dir, secret| write_box_gltf(&dir.join("box"), &format!("file://{}", secret.display())), BUILD, Refused("not a file beside the glTF")),
        ("glTF buffer a link out", |dir, secret| {
            link_to(&dir.join("box/out.bin"), &secret.display().to_string());
            write_box_gltf(&dir.join("box"), "out.bin");
        }, BUILD, Refused("a link out of the glTF's folder")),
        ("glTF buffer a FIFO", |dir, _| {
            mkfifo(&dir.join("box/fifo.bin"));
            write_box_gltf(&dir.join("box"), "fifo.bin");
        }, BUILD, Refused("a FIFO")),
        ("the manifest a FIFO", |dir, _| mkfifo(&dir.join("hostile.toml")), BUILD, Refused("a FIFO")),
        ("the elevation a FIFO", |dir, _| mkfifo(&dir.join("n00_e006_3arc_v2.dt1")), BUILD, Refused("a FIFO")),
        ("imagery a VRT reading raw bytes outside", |dir, secret| {
            std::fs::write(dir.join("raw.vrt"), format!(
                r#"<VRTDataset rasterXSize="8" rasterYSize="4"><SRS>EPSG:4326</SRS><GeoTransform>6.71, 0.0001, 0, 0.31, 0, -0.0001</GeoTransform><VRTRasterBand dataType="Byte" band="1" subClass="VRTRawRasterBand"><SourceFilename relativetoVRT="0">{}</SourceFilename><ImageOffset>0</ImageOffset><PixelOffset>1</PixelOffset><LineOffset>8</LineOffset></VRTRasterBand></VRTDataset>"#,
                secret.display()
            )).expect("vrt");
            let manifest = dir.join("hostile.toml");
            let text = std::fs::read_to_string(&manifest).expect("manifest");
            std::fs::write(&manifest, text.replace("[terrain]", "[[imagery]]\npath = \"raw.vrt\"\ngsd_m = 10.0\nce90_m = 6.0\n\n[terrain]")).expect("write");
        }, BUILD, Refused("an XML raster")),
        ("a tile index naming /etc/passwd", |dir, _| {
            let built = Command::new(vworld_program())
                .arg("build")
                .arg(dir.join("hostile.toml"))
                .args(["--tiles", "1", "--quiet", "-o"])
                .arg(dir.join("tiles"))
                .status();
            assert!(built.is_ok_and(|s| s.success()), "a tiled build");
            edit(&dir.join("tiles/hostile.vwi"), "hostile.tile-000.vw", "/etc/passwd");
        }, &["info", "DIR/tiles/hostile.vwi"], Refused("\"/etc/passwd\" is not a file name")),
        ("export --gltf onto the package", |dir, _| {
            let built = Command::new(vworld_program())
                .arg("build")
                .arg(dir.join("hostile.toml"))
                .args(["--quiet", "-o"])
                .arg(dir.join("w.vw"))
                .status();
            assert!(built.is_ok_and(|s| s.success()), "a build");
        }, &["export", "DIR/w.vw", "--gltf", "DIR/w.vw"], Refused("the output is the input")),
        ("a package a link to /dev/zero", |dir, _| link_to(&dir.join("zero.vw"), "/dev/zero"), &["info", "DIR/zero.vw"], Refused("not a regular file")),
        ("100,000 nested brackets in the manifest", |dir, _| {
            let manifest = dir.join("hostile.toml");
            let text = std::fs::read_to_string(&manifest).expect("manifest");
            let deep = format!("x = {}{}\n", "[".repeat(100_000), "]".repeat(100_000));
            std::fs::write(&manifest, deep + &text).expect("write");
        }, BUILD, Refused("max recursion depth met")),
        ("a clean world builds", |_, _| {}, BUILD, Warned("")),
    ]
}

/// Every world case ends as it must, and no source is overwritten: the sources' bytes are
/// as they were but for the case's own change.
#[test]
fn hostile_worlds_end_in_a_clear_refusal_and_overwrite_nothing() {
    let vworld = vworld_program();
    let mut failures = Vec::new();
    for (name, prepare, command, outcome) in world_cases() {
        let outside = tempfile::tempdir().expect("dir");
        let secret = outside.path().join("secret.bin");
        std::fs::write(&secret, SECRET.repeat(8)).expect("secret");
        let dir = outside.path().join("world");
        std::fs::create_dir(&dir).expect("world folder");
        let manifest = world_folder(&dir);
        prepare(&dir, &secret);
        let before = snapshot(&dir);
        let args: Vec<String> = command
            .iter()
            .map(|a| {
                a.replace("MANIFEST", &manifest.display().to_string())
                    .replace("DIR", &dir.display().to_string())
            })
            .collect();
        let ran = run_bounded(&vworld, &args);
        let verdict = match (&outcome, ran.code) {
            (_, None) => Some(format!("hung (killed after {HANG_S} s)")),
            (Outcome::Refused(said), Some(code)) if code != 0 && ran.err.contains(said) => None,
            (Outcome::Warned(said), Some(0)) if (ran.out.contains(said) || ran.err.contains(said)) => None,
            (_, Some(code)) => Some(format!("exit {code}")),
        };
        let verdict = verdict.or_else(|| {
            (ran.err.contains(SECRET) || ran.out.contains(SECRET))
                .then(|| "quoted the secret".to_string())
        });
        let printed = ran.out.len() + ran.err.len();
        let verdict = verdict.or_else(|| {
            (printed > MOST_OUTPUT_BYTES).then(|| format!("printed {printed} bytes"))
        });
        let changed: Vec<_> = {
            let after = snapshot(&dir);
            before.iter().filter(|b| !after.contains(b)).map(|(p, _)| p.display().to_string()).collect()
        };
        let verdict = verdict.or_else(|| (!changed.is_empty()).then(|| format!("changed {changed:?}")));
        println!(
            "{name:<50} {:>6.2} s  {}: {}",
            ran.seconds,
            verdict.as_deref().unwrap_or("as it must"),
            said(&ran, &outcome)
        );
        if let Some(why) = verdict {
            let tail: String = ran.err.chars().take(600).collect();
            failures.push(format!("{name}: {why}\n  stderr: {tail}"));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// The files a command opens, as `strace -f -e trace=openat` sees them, or None where strace
/// is not installed (it is with `scripts/setup.sh`) or cannot trace here.
fn opened_files(program: &Path, args: &[String]) -> Option<Vec<String>> {
    let trace = tempfile::NamedTempFile::new().expect("trace file");
    let status = Command::new("strace")
        .args(["-f", "-qq", "-e", "trace=open,openat,openat2", "-o"])
        .arg(trace.path())
        .arg(program)
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .ok()?;
    let text = std::fs::read_to_string(trace.path()).ok()?;
    // strace that cannot attach (no ptrace in the container) exits without tracing.
    if status.code().is_none() || !text.contains("open") {
        return None;
    }
    Some(
        text.lines()
            .filter_map(|l| l.split('"').nth(1).map(String::from))
            .collect(),
    )
}

/// What a log and a manifest may reference is all that is opened: a frame listed as a file
/// outside the log, a glTF buffer outside its folder and an OBJ's material library are named
/// and refused without being opened.
#[test]
fn nothing_outside_the_inputs_is_opened() {
    let outside = tempfile::tempdir().expect("dir");
    let secret = outside.path().join("secret.bin");
    std::fs::write(&secret, SECRET).expect("secret");
    let secret_text = secret.display().to_string();

    let log = outside.path().join("log");
    let fixture = copy_fixture("stationary-2s");
    std::fs::rename(fixture.path(), &log).expect("the log in place");
    add_camera(&log);
    edit(&log.join("cam0/data.csv"), "1500000000.png", &secret_text);
    let vanspr = PathBuf::from(env!("CARGO_BIN_EXE_vanspr"));
    let check = ["check-log".to_string(), log.display().to_string()];
    let Some(opened) = opened_files(&vanspr, &check) else {
        eprintln!("strace is not available here: the openat check is skipped (scripts/setup.sh installs it)");
        return;
    };
    assert!(opened.iter().any(|p| p.ends_with("cam0/data.csv")), "the trace sees the log: {opened:?}");
    assert!(!opened.contains(&secret_text), "check-log opened {secret_text}");

    let dir = outside.path().join("world");
    std::fs::create_dir(&dir).expect("world folder");
    let manifest = world_folder(&dir);
    write_box_gltf(&dir.join("box"), &secret_text);
    let build = [
        "build".to_string(),
        manifest.display().to_string(),
        "-o".into(),
        dir.join("out.vw").display().to_string(),
        "--quiet".into(),
    ];
    let vworld = vworld_program();
    let opened = opened_files(&vworld, &build).expect("strace ran once");
    assert!(opened.iter().any(|p| p.ends_with("box.gltf")), "the trace sees the mesh: {opened:?}");
    assert!(!opened.contains(&secret_text), "vworld opened {secret_text}");

    std::fs::write(
        dir.join("box/box.obj"),
        format!("mtllib {secret_text}\nv -1 0 -0.5\nv 1 0 -0.5\nv 0 3 0.5\nv 0 0 0.5\nf 1 2 3\nf 1 3 4\nf 1 4 2\nf 2 4 3\n"),
    )
    .expect("obj");
    edit(&manifest, "box/box.gltf", "box/box.obj");
    let opened = opened_files(&vworld, &build).expect("strace ran once");
    assert!(opened.iter().any(|p| p.ends_with("box.obj")), "the trace sees the mesh: {opened:?}");
    assert!(!opened.contains(&secret_text), "vworld opened the OBJ's mtllib {secret_text}");
    assert!(dir.join("out.vw").is_file(), "the OBJ world builds");
}
