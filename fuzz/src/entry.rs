//! What each fuzz target does with its input, shared by the targets (`fuzz_targets/`, built
//! by cargo fuzz) and by the replay of the seeds and of every input fuzzing ever found
//! (`tests/fuzz_regressions.rs`, in `make test`). Each function must return for any input,
//! never panic, hang or exhaust memory.

use std::path::Path;

use vanspr_runlog::{parse, parse_landmark_accuracy, CameraSensor, ImuSensor, RunToml};

/// A fuzz target's entry point.
pub type Entry = fn(&[u8]);

/// The fuzz targets by name, with their entry points.
#[allow(dead_code)]
pub const TARGETS: [(&str, Entry); 8] = [
    ("package", package),
    ("runlog_csv", runlog_csv),
    ("runlog_text", runlog_text),
    ("manifest", manifest),
    ("frame", frame),
    ("mesh", mesh),
    ("log_folder", log_folder),
    ("flight_record", flight_record),
];

/// A world package's bytes: header, index, checksums, then the metadata's meaning and every
/// mesh, imagery tile and texture. Checksums would stop the fuzzer at the first byte it
/// changes, so the input is also decoded with its checksums recomputed, reaching the
/// validation behind them.
pub fn package(data: &[u8]) {
    let path = Path::new("fuzz.vw");
    let _ = vanspr_world::World::from_bytes(path, data);
    let mut fixed = data.to_vec();
    if fix_checksums(&mut fixed).is_some() {
        let _ = vanspr_world::World::from_bytes(path, &fixed);
    }
}

fn le_u32(b: &[u8], at: usize) -> Option<u32> {
    Some(u32::from_le_bytes(b.get(at..at + 4)?.try_into().ok()?))
}

fn le_u64(b: &[u8], at: usize) -> Option<u64> {
    Some(u64::from_le_bytes(b.get(at..at + 8)?.try_into().ok()?))
}

/// Recompute every section's, the index's and the header's CRC-32 where the layout allows.
fn fix_checksums(bytes: &mut [u8]) -> Option<()> {
    let count = le_u32(bytes, 12)? as usize;
    let index_offset = usize::try_from(le_u64(bytes, 16)?).ok()?;
    let index_len = count.checked_mul(64)?;
    let index_end = index_offset.checked_add(index_len)?;
    if index_end > bytes.len() || index_offset < 64 {
        return None;
    }
    for k in 0..count {
        let entry = index_offset + 64 * k;
        let offset = usize::try_from(le_u64(bytes, entry + 40)?).ok()?;
        let len = usize::try_from(le_u64(bytes, entry + 48)?).ok()?;
        if let Some(data) = offset
            .checked_add(len)
            .and_then(|end| bytes.get(offset..end))
        {
            let crc = crc32fast::hash(data);
            bytes[entry + 56..entry + 60].copy_from_slice(&crc.to_le_bytes());
        }
    }
    let crc = crc32fast::hash(&bytes[index_offset..index_end]);
    bytes[32..36].copy_from_slice(&crc.to_le_bytes());
    let crc = crc32fast::hash(&bytes[..60]);
    bytes[60..64].copy_from_slice(&crc.to_le_bytes());
    Some(())
}

const IMU_SENSOR: &str = "sensor_type: imu\nrate_hz: 100.0\nT_BS:\n  cols: 4\n  rows: 4\n  data: [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]\ngyroscope_noise_density: 8.7e-05\ngyroscope_random_walk: 0.0\naccelerometer_noise_density: 0.0095\naccelerometer_random_walk: 0.0\n";

/// The run log's CSV readers: the first byte picks the file (IMU, frames, landmarks, truth),
/// the rest is its text.
pub fn runlog_csv(data: &[u8]) {
    let Some((&which, text)) = data.split_first() else {
        return;
    };
    let mut problems = Vec::new();
    match which % 4 {
        0 => {
            let sensor = ImuSensor::parse(Path::new("imu0/sensor.yaml"), IMU_SENSOR)
                .expect("the fixed sensor file is valid");
            let path = Path::new("imu0/data.csv");
            let _ = parse::parse_imu(path, text, sensor, 1_000_000_000, &mut problems);
        }
        1 => {
            let path = Path::new("cam0/data.csv");
            let _ = parse::parse_frames(path, text, which & 4 != 0, &mut problems);
        }
        2 => {
            let path = Path::new("cam0/landmarks.csv");
            let _ = parse::parse_landmarks(path, text, &mut problems);
        }
        _ => {
            let _ = parse::parse_tspi(Path::new("truth/tspi.csv"), text, &mut problems);
        }
    }
}

/// The run log's YAML and TOML: the first byte picks the file (`imu0/sensor.yaml`,
/// `cam0/sensor.yaml`, `cam0/landmarks.yaml`, `run.toml`), the rest is its text.
pub fn runlog_text(data: &[u8]) {
    let Some((&which, text)) = data.split_first() else {
        return;
    };
    let Ok(text) = std::str::from_utf8(text) else {
        return;
    };
    match which % 4 {
        0 => drop(ImuSensor::parse(Path::new("imu0/sensor.yaml"), text)),
        1 => drop(CameraSensor::parse(Path::new("cam0/sensor.yaml"), text)),
        2 => drop(parse_landmark_accuracy(
            Path::new("cam0/landmarks.yaml"),
            text,
        )),
        _ => drop(RunToml::parse(Path::new("run.toml"), text)),
    }
}

/// A world manifest's text, parsed and validated as `vworld build` does before it opens any
/// source.
pub fn manifest(data: &[u8]) {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = vworld::build::checked_manifest(text);
    }
}

/// A frame's bytes decoded as the flight decodes them (PNG or JPEG to 8-bit gray), at native
/// size and downsampled by the first byte's factor.
pub fn frame(data: &[u8]) {
    let Some((&factor, bytes)) = data.split_first() else {
        return;
    };
    let path = Path::new("cam0/data/fuzz.png");
    let _ = vanspr_vision::image_io::decode_gray(path, bytes, 1);
    let _ = vanspr_vision::image_io::decode_gray(path, bytes, u32::from(factor % 8));
}

/// A measured object's mesh as `vworld` imports it: the first byte picks OBJ, glTF or GLB,
/// the rest is the file. The mesh's folder does not exist, so a buffer it names outside
/// itself is refused, never read.
pub fn mesh(data: &[u8]) {
    let Some((&which, bytes)) = data.split_first() else {
        return;
    };
    let name = ["obj", "gltf", "glb"][usize::from(which % 3)];
    let path = Path::new("fuzz-mesh-folder-that-does-not-exist").join(format!("mesh.{name}"));
    let _ = vworld::mesh_import::import_mesh_bytes(&path, bytes);
}

/// A run log folder read from disk, as `check-log` and `fly` read it, with one of its files
/// made special: the first byte picks the file (`run.toml`, `imu0/sensor.yaml`,
/// `imu0/data.csv`, `cam0/sensor.yaml`, `cam0/data.csv`) and what it is (the rest of the
/// input as its text, a FIFO, a link to `/dev/zero`, a link to a file outside the log, a
/// folder); the other files are the fixture's. The reader must refuse the special ones
/// before it opens them: a FIFO would block it, `/dev/zero` would exhaust its memory.
pub fn log_folder(data: &[u8]) {
    let Some((&which, text)) = data.split_first() else {
        return;
    };
    let Ok(dir) = tempfile_dir() else {
        return;
    };
    let files = [
        ("run.toml", RUN_TOML),
        ("imu0/sensor.yaml", IMU_SENSOR),
        ("imu0/data.csv", IMU_ROWS),
        ("cam0/sensor.yaml", CAMERA_SENSOR),
        ("cam0/data.csv", FRAMES),
    ];
    let written = files.iter().all(|(name, body)| {
        let path = dir.join(name);
        path.parent().is_some_and(|p| std::fs::create_dir_all(p).is_ok())
            && std::fs::write(&path, body).is_ok()
    });
    let (target, _) = files[usize::from(which % 5)];
    let target = dir.join(target);
    let special = match (which / 5) % 5 {
        0 => std::fs::write(&target, text).is_ok(),
        1 => {
            std::fs::remove_file(&target).is_ok()
                && std::process::Command::new("mkfifo")
                    .arg(&target)
                    .status()
                    .is_ok_and(|s| s.success())
        }
        2 => std::fs::remove_file(&target).is_ok() && std::os::unix::fs::symlink("/dev/zero", &target).is_ok(),
        3 => {
            let outside = dir.with_extension("outside");
            std::fs::write(&outside, text).is_ok()
                && std::fs::remove_file(&target).is_ok()
                && std::os::unix::fs::symlink(&outside, &target).is_ok()
        }
        _ => std::fs::remove_file(&target).is_ok() && std::fs::create_dir(&target).is_ok(),
    };
    if written && special {
        let _ = vanspr_runlog::RunLog::read(&dir);
    }
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_file(dir.with_extension("outside"));
}

/// What `vanspr import` reads of a flight that VANSPR did not write: the first byte picks the
/// reader, the rest is its input. 0-5 decode one CDR message (`Imu`, `Image`,
/// `CompressedImage`, `CameraInfo`, `NavSatFix`, `FluidPressure`); 6 reads a ULog and every
/// stream of it; 7 reads an MCAP file's messages; 8 reads a camera file (sensor.yaml, Kalibr
/// camchain or ROS camera_info).
pub fn flight_record(data: &[u8]) {
    use vanspr_import::bag::{ros, storage};
    let Some((&which, body)) = data.split_first() else {
        return;
    };
    match which % 9 {
        0 => drop(ros::imu(body)),
        1 => drop(ros::image(body)),
        2 => drop(ros::compressed_image(body)),
        3 => drop(ros::camera_info(body)),
        4 => drop(ros::nav_sat_fix(body)),
        5 => drop(ros::fluid_pressure(body)),
        kind => {
            let Ok(dir) = tempfile_dir() else {
                return;
            };
            let path = dir.join("input");
            if std::fs::write(&path, body).is_ok() {
                match kind {
                    6 => {
                        use vanspr_import::px4;
                        if let Ok(ulog) = vanspr_import::ulog::read(&path, &px4::TOPICS) {
                            let _ = px4::imu(&ulog, None);
                            let _ = px4::baro(&ulog);
                            let gnss = px4::gnss(&ulog).unwrap_or_default();
                            let _ = px4::estimator_solution(&ulog, &gnss);
                            let _ = px4::camera_events(&ulog);
                        }
                    }
                    7 => {
                        let _ = storage::for_each_message(&path, storage::Storage::Mcap, &mut |_| Ok(()));
                    }
                    _ => {
                        let identity = vanspr_runlog::RigidTransform::identity();
                        let _ = vanspr_import::camera_file::read(&path, &identity, 10.0);
                    }
                }
            }
            let _ = std::fs::remove_dir_all(&dir);
        }
    }
}

/// A fresh folder under the system's temporary folder.
fn tempfile_dir() -> std::io::Result<std::path::PathBuf> {
    use std::sync::atomic::{AtomicUsize, Ordering};
    static NEXT: AtomicUsize = AtomicUsize::new(0);
    let dir = std::env::temp_dir().join(format!(
        "vanspr-fuzz-log-{}-{}",
        std::process::id(),
        NEXT.fetch_add(1, Ordering::Relaxed)
    ));
    std::fs::create_dir_all(&dir)?;
    Ok(dir)
}

const RUN_TOML: &str = "format = \"vanspr-run/1\"\nname = \"fuzz\"\nepoch = \"relative\"\n[init]\ntimestamp_ns = 1000000000\nlat_deg = 35.0\nlon_deg = -117.9\nh_m = 0.0\nvel_ned_mps = [0.0, 0.0, 0.0]\nrpy_deg = [0.0, 0.0, 0.0]\nsigma_pos_ned_m = [1.0, 1.0, 1.0]\nsigma_vel_ned_mps = [0.01, 0.01, 0.01]\nsigma_rpy_deg = [0.01, 0.01, 0.01]\n";
const IMU_ROWS: &str = "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\n1010000000,0.0,0.0,0.0,0.0,0.0,-9.8\n1020000000,0.0,0.0,0.0,0.0,0.0,-9.8\n";
const CAMERA_SENSOR: &str = "sensor_type: camera\nrate_hz: 2.0\nresolution: [800, 533]\ncamera_model: pinhole\nintrinsics: [1110.0, 1110.0, 400.0, 266.5]\ndistortion_model: radtan\ndistortion_coefficients: [-0.17362, 0.20613, 0.0, 0.0]\nT_BS:\n  cols: 4\n  rows: 4\n  data: [0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]\n";
const FRAMES: &str = "#timestamp [ns],filename\n1015000000,1015000000.png\n";
