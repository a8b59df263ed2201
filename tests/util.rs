//! Helpers shared by the integration tests.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub fn vanspr(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_vanspr"))
        .args(args)
        .output()
        .expect("run vanspr")
}

pub fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

/// A writable copy of a fixture log.
pub fn copy_fixture(name: &str) -> tempfile::TempDir {
    let dir = tempfile::tempdir().expect("temp dir");
    copy_dir(&fixture(name), dir.path());
    dir
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).expect("mkdir");
    for entry in std::fs::read_dir(from).expect("read dir") {
        let entry = entry.expect("entry");
        let target = to.join(entry.file_name());
        if entry.path().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), target).expect("copy");
        }
    }
}

pub fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

pub fn stdout(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// A flown run's `summary.json`.
pub fn summary(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).expect("summary"))
        .expect("json")
}

/// The range world built into `dir`, and a one-run suite beside it: the tower site, run in
/// along its axis from 1,200 ft, drawn from `seed`, with `extra` (TOML tables) added.
pub fn range_world_and_tower_suite(dir: &Path, seed: u64, extra: &str) -> (PathBuf, PathBuf) {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR")).join("worlds/range/range.toml");
    let world = dir.join("range.vw");
    vworld::build::build_package(&manifest, &world).expect("the range world builds");
    let suite = dir.join("suite.toml");
    std::fs::write(
        &suite,
        format!("format = \"vanspr-suite/1\"\nname = \"t\"\nseed = {seed}\nworld = \"range.vw\"\nheadings_deg = [0.0]\n[approach]\nstart_agl_ft = 1200.0\ndescent_deg = 8.0\nlevel_s = 2.0\nend_standoff_m = 700.0\n{extra}[[site]]\nname = \"tower\"\nnorth_m = 0.0\neast_m = 0.0\naxis_deg = 0.0\n"),
    )
    .expect("suite");
    (world, suite)
}

/// The Python of `build/python`, the virtual environment `scripts/setup.sh` makes with the
/// independent tools the tests check against.
pub fn python() -> PathBuf {
    let python = Path::new(env!("CARGO_MANIFEST_DIR")).join("build/python/bin/python");
    assert!(
        python.exists(),
        "{} is missing: run `make setup`",
        python.display()
    );
    python
}

/// The range world and the simulated tower run of the one-run suite drawn from `seed` (with
/// `extra` tables), its frames rendered: the world package and the run's log.
pub fn tower_run(dir: &Path, seed: u64, extra: &str) -> (PathBuf, PathBuf) {
    let (world, suite) = range_world_and_tower_suite(dir, seed, extra);
    let runs = dir.join("runs");
    let sim = vanspr(&[
        "sim",
        suite.to_str().expect("utf-8"),
        "--out",
        runs.to_str().expect("utf-8"),
        "--quiet",
    ]);
    assert!(sim.status.success(), "{}", stderr(&sim));
    (world, runs.join("tower-00"))
}
