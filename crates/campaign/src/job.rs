//! One job of a campaign (`vanspr campaign run-one DIR INDEX`): simulate its run unless
//! another job of the same run already has, fly it in the job's mode, score it.
//!
//! Nothing is half written: the run log is simulated into a staging folder and renamed into
//! place; the job flies and scores into `jobs/<index>.partial` and renames it to
//! `jobs/<index>` only once `result.json` is in it. A job killed or re-queued part way leaves
//! only staging folders, which the next attempt removes, and a job whose folder exists is done
//! and is skipped. Locks (`std::fs::File::lock`, advisory `flock`, which NFS v4 carries) keep
//! two jobs from simulating one run at once, and one job from running twice at once.

use std::fs::{File, TryLockError};
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{bail, Context, Result};

use crate::score::score;
use crate::spec::{content_hash, Job, Plan, Source};

/// A campaign folder's plan file.
pub const PLAN_FILE: &str = "plan.json";
/// A finished job's record in its folder.
pub const RESULT_FILE: &str = "result.json";

/// How a job ended.
#[derive(Debug, PartialEq, Eq)]
pub enum Outcome {
    Done,
    /// Its folder was already there from an earlier run.
    AlreadyDone,
}

/// A campaign folder and its plan.
pub struct CampaignDir {
    pub dir: PathBuf,
    pub plan: Plan,
}

impl CampaignDir {
    /// Read `DIR/plan.json`.
    pub fn open(dir: &Path) -> Result<Self> {
        let path = dir.join(PLAN_FILE);
        let text = std::fs::read_to_string(&path).with_context(|| {
            format!(
                "cannot read {} (is {} a campaign folder? `vanspr campaign plan` makes one)",
                path.display(),
                dir.display()
            )
        })?;
        let plan: Plan = serde_json::from_str(&text)
            .with_context(|| format!("{} is not a campaign plan", path.display()))?;
        if plan.format != crate::spec::PLAN_FORMAT {
            bail!(
                "{}: format {:?}, expected {:?}",
                path.display(),
                plan.format,
                crate::spec::PLAN_FORMAT
            );
        }
        if let Some((k, job)) = plan.jobs.iter().enumerate().find(|(k, j)| j.index != *k) {
            bail!(
                "{}: job {k} says it is job {}: the plan was edited; plan the campaign again",
                path.display(),
                job.index
            );
        }
        Ok(Self {
            dir: dir.to_path_buf(),
            plan,
        })
    }

    /// Write `plan` into `dir` (made if missing). A folder that already holds a different plan
    /// is refused: its finished jobs belong to that one.
    pub fn create(dir: &Path, plan: Plan) -> Result<Self> {
        if let Ok(existing) = Self::open(dir) {
            if existing.plan != plan {
                bail!(
                    "{} holds another plan ({} jobs of {:?}); give the campaign a folder of its own",
                    dir.display(),
                    existing.plan.jobs.len(),
                    existing.plan.name
                );
            }
            return Ok(existing);
        }
        let text = serde_json::to_string_pretty(&plan)? + "\n";
        vanspr_runlog::write_atomically(&dir.join(PLAN_FILE), text.as_bytes())?;
        Ok(Self {
            dir: dir.to_path_buf(),
            plan,
        })
    }

    /// The folder a finished job lives in.
    pub fn job_dir(&self, index: usize) -> PathBuf {
        self.dir.join("jobs").join(format!("{index:05}"))
    }

    /// Where a failed attempt's error is kept (removed when the job later succeeds).
    pub fn failure_file(&self, index: usize) -> PathBuf {
        self.dir.join("jobs").join(format!("{index:05}.failed"))
    }

    pub fn is_done(&self, index: usize) -> bool {
        self.job_dir(index).join(RESULT_FILE).is_file()
    }

    /// The jobs not done, in index order.
    pub fn pending(&self) -> Vec<usize> {
        (0..self.plan.jobs.len())
            .filter(|&i| !self.is_done(i))
            .collect()
    }

    /// Of the jobs not done, those whose last attempt failed.
    pub fn failed(&self) -> Vec<usize> {
        self.pending()
            .into_iter()
            .filter(|&i| self.failure_file(i).is_file())
            .collect()
    }

    /// The job at `index`, or an error naming the plan's size.
    pub fn job(&self, index: usize) -> Result<&Job> {
        self.plan.jobs.get(index).with_context(|| {
            format!(
                "{}: no job {index}: the plan has {} (0 to {})",
                self.dir.display(),
                self.plan.jobs.len(),
                self.plan.jobs.len().saturating_sub(1)
            )
        })
    }

    /// Run jobs `first` to `first + count - 1` (those the plan has) one after another, as
    /// one Slurm task does, saying what became of each. One job's error is returned as it
    /// is; of several, each failure is said and the failed ones are named at the end.
    pub fn run_range(&self, first: usize, count: usize, vanspr: &Path) -> Result<()> {
        self.job(first)?;
        let last = (first + count.max(1)).min(self.plan.jobs.len());
        let mut failed = Vec::new();
        for index in first..last {
            let job = &self.plan.jobs[index];
            let name = format!("job {index} ({}/{} {})", job.entry, job.run, job.mode);
            match self.run_one(index, vanspr) {
                Ok(Outcome::Done) => println!("{name} done"),
                Ok(Outcome::AlreadyDone) => println!("{name} was already done"),
                Err(e) if last - first == 1 => return Err(e),
                Err(e) => {
                    eprintln!("{name} failed: {e:#}");
                    failed.push(index);
                }
            }
        }
        if !failed.is_empty() {
            bail!(
                "jobs {failed:?} failed (their errors: {}/jobs/*.failed)",
                self.dir.display()
            );
        }
        Ok(())
    }

    /// Run job `index` with the `vanspr` binary at `vanspr`, recording a failure's error in
    /// `jobs/<index>.failed`.
    pub fn run_one(&self, index: usize, vanspr: &Path) -> Result<Outcome> {
        let result = self.attempt(index, vanspr);
        let failure = self.failure_file(index);
        match &result {
            Err(e) => {
                let text = format!("{e:#}\n");
                let _ = vanspr_runlog::write_atomically(&failure, text.as_bytes());
            }
            Ok(_) => {
                let _ = std::fs::remove_file(&failure);
            }
        }
        result
    }

    fn attempt(&self, index: usize, vanspr: &Path) -> Result<Outcome> {
        let job = self.job(index)?;
        if self.is_done(index) {
            return Ok(Outcome::AlreadyDone);
        }
        let jobs = self.dir.join("jobs");
        std::fs::create_dir_all(&jobs).with_context(|| jobs.display().to_string())?;
        let _claim = lock(&jobs.join(format!("{index:05}.lock")), false)
            .with_context(|| format!("job {index} ({}/{} {})", job.entry, job.run, job.mode))?;
        if self.is_done(index) {
            return Ok(Outcome::AlreadyDone);
        }
        self.check_inputs(job)?;
        let log = self.ensure_log(job, vanspr)?;
        let staging = jobs.join(format!("{index:05}.partial"));
        remove_if_there(&staging)?;
        std::fs::create_dir_all(&staging).with_context(|| staging.display().to_string())?;
        let flown = staging.join("fly");
        fly(vanspr, job, &log, &flown)?;
        let result = score(job, &log, &flown)
            .with_context(|| format!("cannot score {}", flown.display()))?;
        let text = serde_json::to_string_pretty(&result)? + "\n";
        std::fs::write(staging.join(RESULT_FILE), text)
            .with_context(|| staging.join(RESULT_FILE).display().to_string())?;
        let done = self.job_dir(index);
        remove_if_there(&done)?;
        std::fs::rename(&staging, &done)
            .with_context(|| format!("cannot move {} into place", staging.display()))?;
        Ok(Outcome::Done)
    }

    /// A scenario, suite or world changed since the plan would simulate or fly other runs
    /// than the plan's: refused.
    fn check_inputs(&self, job: &Job) -> Result<()> {
        let files = match &job.source {
            Source::Scenario { file, .. } => vec![file],
            Source::Suite { file, world, .. } => vec![file, world],
        };
        for file in files {
            let planned = self
                .plan
                .inputs
                .iter()
                .find(|(p, _)| p == file)
                .map(|(_, h)| h.as_str());
            let now = content_hash(file)?;
            if planned != Some(now.as_str()) {
                bail!(
                    "{} changed since the campaign was planned: plan the campaign again into a new folder",
                    file.display()
                );
            }
        }
        Ok(())
    }

    /// The job's run log, simulated now unless another job of the same run already did.
    fn ensure_log(&self, job: &Job, vanspr: &Path) -> Result<PathBuf> {
        let log = self.dir.join(&job.log);
        if log.join("run.toml").is_file() {
            return Ok(log);
        }
        let parent = log.parent().unwrap_or(&self.dir).to_path_buf();
        std::fs::create_dir_all(&parent).with_context(|| parent.display().to_string())?;
        let name = log.file_name().unwrap_or_default().to_string_lossy();
        let _claim = lock(&parent.join(format!("{name}.lock")), true)?;
        if log.join("run.toml").is_file() {
            return Ok(log);
        }
        let staging = parent.join(format!("{name}.partial"));
        remove_if_there(&staging)?;
        let mut cmd = Command::new(vanspr);
        cmd.args(["sim", "--quiet"]);
        let simulated = match &job.source {
            Source::Scenario { file, seed } => {
                cmd.arg(file).arg("--seed").arg(seed.to_string());
                cmd.arg("--out").arg(&staging);
                staging.clone()
            }
            Source::Suite {
                file, seed, run, ..
            } => {
                cmd.arg(file).arg("--seed").arg(seed.to_string());
                cmd.arg("--run").arg(run).arg("--out").arg(&staging);
                staging.join(run)
            }
        };
        run_command(&mut cmd).context("cannot simulate the run")?;
        remove_if_there(&log)?;
        std::fs::rename(&simulated, &log)
            .with_context(|| format!("cannot move {} into place", simulated.display()))?;
        remove_if_there(&staging)?;
        Ok(log)
    }
}

/// An advisory lock on `path` (made if missing), held while the file lives. `wait`: block
/// until free; else refuse a lock another process holds.
fn lock(path: &Path, wait: bool) -> Result<File> {
    let file = File::options()
        .create(true)
        .truncate(false)
        .write(true)
        .open(path)
        .with_context(|| format!("cannot open the lock {}", path.display()))?;
    if wait {
        file.lock()
            .with_context(|| format!("cannot lock {}", path.display()))?;
    } else {
        match file.try_lock() {
            Ok(()) => {}
            Err(TryLockError::WouldBlock) => {
                bail!("{} is held: the job is running elsewhere", path.display())
            }
            Err(TryLockError::Error(e)) => {
                return Err(e).with_context(|| format!("cannot lock {}", path.display()))
            }
        }
    }
    Ok(file)
}

fn remove_if_there(path: &Path) -> Result<()> {
    match std::fs::remove_dir_all(path) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(e).with_context(|| format!("cannot remove {}", path.display())),
    }
}

/// Run `cmd`; its exit status and stderr in the error when it fails.
pub fn run_command(cmd: &mut Command) -> Result<()> {
    let out = cmd
        .output()
        .with_context(|| format!("cannot start {cmd:?}"))?;
    if !out.status.success() {
        bail!(
            "{cmd:?} failed ({}): {}",
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    Ok(())
}

/// What a mode means: the `vanspr fly` arguments that fly it (beside `--log`, `--out` and
/// `--quiet`), against `world` where it needs one, with `extra` after those of the modes that
/// fly against the world. The one place a mode's name turns into a flight; `make bench` flies
/// through it too.
pub fn fly_arguments(mode: &str, world: Option<&Path>, extra: &[String]) -> Result<Vec<String>> {
    let own: &[&str] = match mode {
        "ins" => return Ok(vec!["--mode".into(), "ins".into()]),
        "landmarks" => return Ok(vec!["--update".into(), "landmarks".into()]),
        "grid" => &[
            "--update",
            "grid",
            "--schedule",
            "thesis",
            "--thesis-window",
        ],
        "grid-flat" => &[
            "--update",
            "grid",
            "--schedule",
            "thesis",
            "--thesis-window",
            "--thesis-flat",
        ],
        "tight" => &["--update", "tight"],
        "classic" => &["--update", "tight", "--front-end", "classic"],
        other => bail!("unknown mode {other:?}"),
    };
    let world = world.with_context(|| format!("mode {mode} needs a world"))?;
    let mut args = vec!["--world".to_string(), world.display().to_string()];
    args.extend(own.iter().map(|a| a.to_string()));
    args.extend(extra.iter().cloned());
    Ok(args)
}

/// `vanspr fly` of `log` in the job's mode into `out`.
fn fly(vanspr: &Path, job: &Job, log: &Path, out: &Path) -> Result<()> {
    let world = match &job.source {
        Source::Suite { world, .. } => Some(world.as_path()),
        Source::Scenario { .. } => None,
    };
    let mut cmd = Command::new(vanspr);
    cmd.args(["fly", "--quiet", "--log"])
        .arg(log)
        .arg("--out")
        .arg(out)
        .args(fly_arguments(&job.mode, world, &job.fly_args)?);
    run_command(&mut cmd)
        .with_context(|| format!("cannot fly {} in mode {}", log.display(), job.mode))
}
