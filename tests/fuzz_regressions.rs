//! Every seed of the fuzz targets and every input fuzzing has found (`fuzz/regressions/`,
//! where `make fuzz` copies its crashes, hangs and memory blow-ups) replayed through the
//! targets' own entry points on the stable build: each must return, without a panic.

use std::path::Path;

#[path = "../fuzz/src/entry.rs"]
mod entry;

#[test]
fn every_seed_and_every_found_input_is_handled() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz");
    let mut replayed = 0;
    for (target, run) in entry::TARGETS {
        for folder in ["seeds", "regressions"] {
            let dir = root.join(folder).join(target);
            let Ok(entries) = std::fs::read_dir(&dir) else {
                continue;
            };
            let mut files: Vec<_> = entries.map(|e| e.expect("entry").path()).collect();
            files.sort();
            for file in files {
                let data = std::fs::read(&file).expect("read");
                let outcome = std::panic::catch_unwind(|| run(&data));
                assert!(outcome.is_ok(), "{} panics {target}", file.display());
                replayed += 1;
            }
        }
    }
    assert!(replayed >= 15, "only {replayed} inputs replayed");
}
