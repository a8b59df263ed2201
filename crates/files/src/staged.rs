//! An output folder holds one run, whole: a run writes into a fresh staging
//! folder beside it (`OUT.partial`, where its partial solutions appear as it flies) and replaces
//! the old folder whole when it finishes, so a killed re-run leaves the previous run intact
//! rather than its files mixed with the new one's. A lock file (`OUT.lock`, holding the
//! writer's process id) refuses a second run on the same folder while the first lives.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};

/// A run's claim on an output folder: the lock, and the staging folder it writes into.
pub struct StagedOutput {
    out: PathBuf,
    staging: PathBuf,
    lock: PathBuf,
}

/// `OUT` with `suffix` appended to its last component (`runs/tight` -> `runs/tight.lock`).
fn beside(out: &Path, suffix: &str) -> PathBuf {
    let mut name = out.file_name().unwrap_or_default().to_os_string();
    name.push(suffix);
    out.with_file_name(name)
}

impl StagedOutput {
    /// Lock `out` and start a fresh staging folder for it. Refuses a folder another live run
    /// holds, an existing folder that is not a vanspr output (it would be replaced whole), and
    /// a folder that is one of the run's `inputs` or holds one: an output never replaces an
    /// input.
    pub fn begin(out: &Path, inputs: &[&Path]) -> Result<Self> {
        Self::begin_marked(out, inputs, "summary.json", "a vanspr output folder")
    }

    /// [`StagedOutput::begin`] for outputs that are not solutions: an existing folder is
    /// replaced only where it is empty or holds `marker`, the file that only this kind of
    /// output has (a run log's importer writes `imported.toml`); `what` names that kind in the
    /// refusal.
    pub fn begin_marked(out: &Path, inputs: &[&Path], marker: &str, what: &str) -> Result<Self> {
        refuse_replacing_inputs(out, inputs)?;
        if out.file_name().is_none() {
            bail!(
                "{}: an output folder needs a name of its own",
                out.display()
            );
        }
        if out.exists() && !is_replaceable(out, marker) {
            bail!(
                "{} exists and is not {what} (no {marker}): its folder is replaced whole, so choose another --out",
                out.display()
            );
        }
        let lock = beside(out, ".lock");
        if let Some(parent) = lock.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent)
                .with_context(|| format!("cannot create {}", parent.display()))?;
        }
        take_lock(&lock)?;
        let staging = beside(out, ".partial");
        let staged = Self {
            out: out.to_path_buf(),
            staging,
            lock,
        };
        if staged.staging.exists() {
            std::fs::remove_dir_all(&staged.staging).with_context(|| {
                format!(
                    "cannot clear an interrupted run's {}",
                    staged.staging.display()
                )
            })?;
        }
        std::fs::create_dir_all(&staged.staging)
            .with_context(|| format!("cannot create {}", staged.staging.display()))?;
        Ok(staged)
    }

    /// Where the run writes.
    pub fn dir(&self) -> &Path {
        &self.staging
    }

    /// Replace the output folder with the finished run; the folder's path.
    pub fn commit(self) -> Result<PathBuf> {
        let replaced = beside(&self.out, ".replaced");
        if replaced.exists() {
            std::fs::remove_dir_all(&replaced)
                .with_context(|| format!("cannot remove {}", replaced.display()))?;
        }
        if self.out.exists() {
            std::fs::rename(&self.out, &replaced).with_context(|| {
                format!("cannot move the previous run {} aside", self.out.display())
            })?;
        }
        std::fs::rename(&self.staging, &self.out)
            .with_context(|| format!("cannot move the run into {}", self.out.display()))?;
        if replaced.exists() {
            std::fs::remove_dir_all(&replaced).with_context(|| {
                format!("cannot remove the previous run {}", replaced.display())
            })?;
        }
        Ok(self.out.clone())
    }
}

impl Drop for StagedOutput {
    /// A run that ends without committing (an error) leaves its staging folder only where it
    /// wrote something into it (a partial solution); an empty one is removed. Then the lock.
    fn drop(&mut self) {
        let _ = std::fs::remove_dir(&self.staging);
        let _ = std::fs::remove_file(&self.lock);
    }
}

/// Refuse an output (a folder or a file) that is one of `inputs` or an ancestor of one
/// (through links and `..` alike): writing it would lose the input.
pub fn refuse_replacing_inputs(out: &Path, inputs: &[&Path]) -> Result<()> {
    let out_real = resolved(out);
    for input in inputs {
        let input_real = resolved(input);
        if input_real.starts_with(&out_real) {
            let what = match input_real == out_real {
                true => "is",
                false => "holds",
            };
            bail!(
                "{}: the output {what} the input {}, which writing it would replace; choose another output",
                out.display(),
                input.display()
            );
        }
    }
    Ok(())
}

/// Refuse an output file inside the input folder `folder` (through links and `..` alike):
/// there it may replace one of the files read from it.
pub fn refuse_writing_inside(out: &Path, folder: &Path) -> Result<()> {
    if resolved(out).starts_with(resolved(folder)) {
        bail!(
            "{}: the output lies inside the input {}, whose files it may replace; write it beside, not into it",
            out.display(),
            folder.display()
        );
    }
    Ok(())
}

/// `path` made absolute with every link of its existing part resolved, and the `.` and `..`
/// of the part that does not exist yet folded in.
fn resolved(path: &Path) -> PathBuf {
    let absolute = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
    let mut existing = absolute.as_path();
    let mut rest = Vec::new();
    let base = loop {
        if let Ok(real) = existing.canonicalize() {
            break real;
        }
        match (existing.parent(), existing.file_name()) {
            (Some(parent), Some(name)) => {
                rest.push(name.to_os_string());
                existing = parent;
            }
            _ => break existing.to_path_buf(),
        }
    };
    let mut out = base;
    for name in rest.into_iter().rev() {
        match name.to_str() {
            Some("..") => {
                out.pop();
            }
            Some(".") => {}
            _ => out.push(name),
        }
    }
    out
}

/// A folder a run may replace: empty, or holding a run's `summary.json`.
fn is_replaceable(out: &Path, marker: &str) -> bool {
    out.join(marker).is_file()
        || std::fs::read_dir(out).is_ok_and(|mut entries| entries.next().is_none())
}

/// Create `lock` holding this process's id, or explain who holds it. A lock whose process
/// is gone (a killed run) is taken over.
fn take_lock(lock: &Path) -> Result<()> {
    use std::io::Write;
    for _ in 0..2 {
        match std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(lock)
        {
            Ok(mut file) => {
                return writeln!(file, "{}", std::process::id())
                    .with_context(|| format!("cannot write {}", lock.display()));
            }
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                let holder = std::fs::read_to_string(lock).unwrap_or_default();
                let pid = holder.trim();
                let alive = !pid.is_empty() && Path::new("/proc").join(pid).exists();
                if alive {
                    bail!(
                        "{}: another vanspr fly (process {pid}) is writing this output folder; wait for it, or choose another --out",
                        lock.display()
                    );
                }
                std::fs::remove_file(lock)
                    .with_context(|| format!("cannot remove the stale lock {}", lock.display()))?;
            }
            Err(e) => return Err(e).with_context(|| format!("cannot create {}", lock.display())),
        }
    }
    bail!("{}: cannot take the lock", lock.display())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_replaces_the_folder_whole_and_a_live_lock_refuses_a_second() {
        let dir = tempfile::tempdir().expect("dir");
        let out = dir.path().join("tight");
        std::fs::create_dir_all(out.join("free")).expect("old run");
        std::fs::write(out.join("summary.json"), "{}").expect("old summary");
        std::fs::write(out.join("report.html"), "old").expect("old report");
        let staged = StagedOutput::begin(&out, &[]).expect("begin");
        std::fs::write(staged.dir().join("summary.json"), "{\"new\":1}").expect("new");
        // While it runs, the old run is whole and a second run is refused.
        assert!(out.join("report.html").is_file());
        let err = StagedOutput::begin(&out, &[])
            .err()
            .expect("locked")
            .to_string();
        assert!(err.contains("is writing this output folder"), "{err}");
        assert_eq!(staged.commit().expect("commit"), out);
        assert!(!out.join("report.html").exists() && !out.join("free").exists());
        assert_eq!(
            std::fs::read_to_string(out.join("summary.json")).expect("read"),
            "{\"new\":1}"
        );
        assert!(!beside(&out, ".lock").exists() && !beside(&out, ".partial").exists());
    }

    #[test]
    fn a_dead_runs_lock_is_taken_over_and_a_foreign_folder_is_refused() {
        let dir = tempfile::tempdir().expect("dir");
        let out = dir.path().join("run");
        // No process has id 4194305 (above Linux's largest pid).
        std::fs::write(beside(&out, ".lock"), "4194305\n").expect("stale lock");
        std::fs::create_dir_all(beside(&out, ".partial")).expect("killed run's staging");
        std::fs::write(beside(&out, ".partial").join("nav.csv"), "partial").expect("partial");
        let staged = StagedOutput::begin(&out, &[]).expect("a stale lock is taken over");
        assert!(
            !staged.dir().join("nav.csv").exists(),
            "the staging starts fresh"
        );
        drop(staged);
        let home = dir.path().join("home");
        std::fs::create_dir_all(&home).expect("dir");
        std::fs::write(home.join("thesis.pdf"), "precious").expect("file");
        let err = StagedOutput::begin(&home, &[])
            .err()
            .expect("foreign")
            .to_string();
        assert!(err.contains("is not a vanspr output folder"), "{err}");
    }

    #[test]
    fn a_failed_run_leaves_no_empty_staging_folder_but_keeps_a_partial_one() {
        let dir = tempfile::tempdir().expect("dir");
        let out = dir.path().join("run");
        drop(StagedOutput::begin(&out, &[]).expect("begin"));
        assert!(!beside(&out, ".partial").exists() && !beside(&out, ".lock").exists());
        let staged = StagedOutput::begin(&out, &[]).expect("begin");
        std::fs::write(staged.dir().join("nav.csv"), "partial").expect("partial");
        drop(staged);
        assert!(beside(&out, ".partial").join("nav.csv").is_file());
        assert!(!out.exists() && !beside(&out, ".lock").exists());
    }

    #[test]
    fn an_output_folder_never_replaces_an_input() {
        let dir = tempfile::tempdir().expect("dir");
        let log = dir.path().join("runs/run7");
        std::fs::create_dir_all(log.join("imu0")).expect("log");
        // A summary.json in the log (an earlier run flown into it) made it look replaceable.
        std::fs::write(log.join("summary.json"), "{}").expect("summary");
        for out in [
            log.clone(),
            dir.path().join("runs"),
            log.join("imu0/../"),
            dir.path().join("runs/./run7"),
        ] {
            let err = StagedOutput::begin(&out, &[&log]).err().expect("refused");
            assert!(err.to_string().contains("the input"), "{err}");
        }
        // Through a link to the log's parent.
        let link = dir.path().join("link");
        std::os::unix::fs::symlink(dir.path().join("runs"), &link).expect("link");
        assert!(StagedOutput::begin(&link.join("run7"), &[&log]).is_err());
        // Beside it, or inside it, is fine; the log is whole.
        drop(StagedOutput::begin(&dir.path().join("runs/run7-out"), &[&log]).expect("beside"));
        drop(StagedOutput::begin(&log.join("flown"), &[&log]).expect("inside"));
        assert!(log.join("imu0").is_dir() && log.join("summary.json").is_file());
    }
}
