//! A campaign file (`vanspr-campaign/1`, `docs/campaign.md`) and its expansion into a plan:
//! one job per run, seed and mode, numbered in the file's order so that the same file always
//! gives the same numbering (a Slurm array index names the same job on every submission).
//! Within an entry the jobs go mode by mode: the first mode's jobs of every run, then the
//! second's, so that jobs started in index order simulate different runs at once instead of
//! waiting on the one log that a run's modes share.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};

/// The `format` of campaign files.
pub const CAMPAIGN_FORMAT: &str = "vanspr-campaign/1";
/// The `format` of a campaign folder's `plan.json`.
pub const PLAN_FORMAT: &str = "vanspr-campaign-plan/1";

/// The modes a job can fly, with what each needs of its log.
const MODES: [(&str, Needs); 6] = [
    ("ins", Needs::Nothing),
    ("landmarks", Needs::Landmarks),
    ("grid", Needs::World),
    ("grid-flat", Needs::World),
    ("tight", Needs::World),
    ("classic", Needs::World),
];

#[derive(Clone, Copy, PartialEq)]
enum Needs {
    Nothing,
    /// `cam0/landmarks.csv`: a scenario with `[landmarks]`.
    Landmarks,
    /// Rendered frames and their world: a suite.
    World,
}

/// A campaign as written.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct CampaignFile {
    format: String,
    name: String,
    /// Modes of every entry that names none of its own.
    #[serde(default)]
    modes: Vec<String>,
    #[serde(default)]
    scenario: Vec<ScenarioEntry>,
    #[serde(default)]
    suite: Vec<SuiteEntry>,
}

/// Seeds as a list, or as `{ first, count }`.
#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum Seeds {
    List(Vec<u64>),
    Range { first: u64, count: u64 },
}

impl Seeds {
    fn expand(&self) -> Vec<u64> {
        match self {
            Self::List(seeds) => seeds.clone(),
            Self::Range { first, count } => (*first..first.saturating_add(*count)).collect(),
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ScenarioEntry {
    /// The scenario file, relative to the campaign file.
    file: PathBuf,
    /// Its name in the tables (default: the scenario's own name).
    name: Option<String>,
    seeds: Seeds,
    modes: Option<Vec<String>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SuiteEntry {
    /// The suite file, relative to the campaign file.
    file: PathBuf,
    /// Its name in the tables (default: the suite's own name).
    name: Option<String>,
    /// Seeds to draw the whole suite with (default: the suite's own).
    seeds: Option<Seeds>,
    /// Runs to fly, by name (default: all).
    runs: Option<Vec<String>>,
    modes: Option<Vec<String>>,
    /// Further `vanspr fly` arguments of the modes that fly against the world.
    #[serde(default)]
    fly_args: Vec<String>,
}

/// What a job simulates.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Source {
    /// `vanspr sim FILE --seed SEED`.
    Scenario { file: PathBuf, seed: u64 },
    /// `vanspr sim FILE --seed SEED --run RUN`, its frames rendered from `world`.
    Suite {
        file: PathBuf,
        seed: u64,
        run: String,
        world: PathBuf,
    },
}

/// One job: simulate a run (shared by the jobs that fly it in other modes), fly it in one
/// mode, score it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Job {
    /// Its index: the Slurm array index, and its folder `jobs/<index>`.
    pub index: usize,
    /// The entry's name in the tables.
    pub entry: String,
    /// The run's name within the entry (`seed-7`, `tower-30`, `tower-30/seed-1001`).
    pub run: String,
    pub mode: String,
    pub source: Source,
    /// The run log's folder, relative to the campaign folder (shared by the run's modes).
    pub log: PathBuf,
    /// Further `vanspr fly` arguments of the modes that fly against the world (experiments:
    /// `--render-every 6`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub fly_args: Vec<String>,
}

/// A campaign expanded: what `plan.json` holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    pub format: String,
    pub name: String,
    /// CRC-32 of each scenario and suite file the jobs simulate, and of each suite's world, by
    /// path: `run-one` refuses a file changed since the plan (its logs would no longer be the
    /// plan's).
    pub inputs: Vec<(PathBuf, String)>,
    pub jobs: Vec<Job>,
}

/// The hash `Plan::inputs` records of a file's bytes.
pub fn content_hash(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    Ok(format!("{:08x}", crc32fast::hash(&bytes)))
}

impl Plan {
    /// An empty plan named `name`.
    pub fn new(name: &str) -> Self {
        Self {
            format: PLAN_FORMAT.into(),
            name: name.into(),
            inputs: Vec::new(),
            jobs: Vec::new(),
        }
    }

    /// Record `path`'s CRC-32 (of `bytes`, its contents) as an input.
    pub fn add_input(&mut self, path: &Path, bytes: &[u8]) {
        let hash = format!("{:08x}", crc32fast::hash(bytes));
        self.inputs.push((path.to_path_buf(), hash));
    }

    /// An entry's jobs, mode by mode, each mode over all of `runs` (name and source), with
    /// the `vanspr fly` arguments `fly_args_of` gives each mode. Their logs go to
    /// `logs/<entry>/<run>`.
    pub fn push_jobs(
        &mut self,
        entry: &str,
        runs: &[(String, Source)],
        modes: &[String],
        fly_args_of: &dyn Fn(&str) -> Vec<String>,
    ) {
        for mode in modes {
            for (run, source) in runs {
                self.jobs.push(Job {
                    index: self.jobs.len(),
                    entry: entry.into(),
                    run: run.clone(),
                    mode: mode.clone(),
                    source: source.clone(),
                    log: PathBuf::from("logs").join(entry).join(run),
                    fly_args: fly_args_of(mode),
                });
            }
        }
    }
}

fn check_modes(file: &Path, entry: &str, modes: &[String], has: Needs) -> Result<()> {
    if modes.is_empty() {
        bail!(
            "{}: entry {entry:?} has no modes (give `modes` to it or to the campaign)",
            file.display()
        );
    }
    for mode in modes {
        let Some((_, needs)) = MODES.iter().find(|(m, _)| m == mode) else {
            bail!(
                "{}: entry {entry:?}: unknown mode {mode:?} (modes: {})",
                file.display(),
                MODES.map(|(m, _)| m).join(", ")
            );
        };
        let fits = match has {
            Needs::World => *needs != Needs::Landmarks,
            Needs::Landmarks => *needs != Needs::World,
            Needs::Nothing => *needs == Needs::Nothing,
        };
        if !fits {
            bail!(
                "{}: entry {entry:?}: mode {mode:?} needs {} that its runs do not have",
                file.display(),
                match needs {
                    Needs::World => "rendered frames and a world (a suite)",
                    Needs::Landmarks => "known points (a scenario with [landmarks])",
                    Needs::Nothing => "nothing",
                }
            );
        }
    }
    Ok(())
}

/// Parse and expand the campaign file at `path`. Every scenario, suite and suite world it
/// names must exist; an error names the file and the problem.
pub fn plan(path: &Path) -> Result<Plan> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read the campaign {}", path.display()))?;
    let file: CampaignFile = toml::from_str(&text)
        .with_context(|| format!("the campaign {} is not valid", path.display()))?;
    if file.format != CAMPAIGN_FORMAT {
        bail!(
            "{}: format {:?}, expected {CAMPAIGN_FORMAT:?}",
            path.display(),
            file.format
        );
    }
    let base = path.parent().unwrap_or(Path::new("."));
    let resolve = |p: &Path| -> Result<PathBuf> {
        let joined = base.join(p);
        joined
            .canonicalize()
            .with_context(|| format!("{}: cannot find {}", path.display(), joined.display()))
    };
    let mut plan = Plan::new(&file.name);
    for entry in &file.scenario {
        scenario_jobs(path, &file, entry, resolve(&entry.file)?, &mut plan)?;
    }
    for entry in &file.suite {
        suite_jobs(path, &file, entry, resolve(&entry.file)?, &mut plan)?;
    }
    if plan.jobs.is_empty() {
        bail!("{}: the campaign names no runs", path.display());
    }
    let mut seen = BTreeSet::new();
    for job in &plan.jobs {
        if !seen.insert((&job.entry, &job.run, &job.mode)) {
            bail!(
                "{}: {}/{} in mode {} appears twice (give one of the entries a `name`)",
                path.display(),
                job.entry,
                job.run,
                job.mode
            );
        }
    }
    Ok(plan)
}

fn scenario_jobs(
    path: &Path,
    file: &CampaignFile,
    entry: &ScenarioEntry,
    scenario_file: PathBuf,
    plan: &mut Plan,
) -> Result<()> {
    let text = std::fs::read_to_string(&scenario_file)
        .with_context(|| format!("cannot read {}", scenario_file.display()))?;
    let scenario = vanspr_sim::Scenario::from_toml(&text)
        .with_context(|| format!("the scenario {} is not valid", scenario_file.display()))?;
    let name = entry.name.clone().unwrap_or(scenario.name.clone());
    let modes = entry.modes.as_ref().unwrap_or(&file.modes);
    let has = match scenario.landmarks {
        Some(_) => Needs::Landmarks,
        None => Needs::Nothing,
    };
    check_modes(path, &name, modes, has)?;
    let seeds = entry.seeds.expand();
    if seeds.is_empty() {
        bail!("{}: entry {name:?} has no seeds", path.display());
    }
    plan.add_input(&scenario_file, text.as_bytes());
    let runs: Vec<(String, Source)> = seeds
        .into_iter()
        .map(|seed| {
            let source = Source::Scenario {
                file: scenario_file.clone(),
                seed,
            };
            (format!("seed-{seed}"), source)
        })
        .collect();
    plan.push_jobs(&name, &runs, modes, &|_| Vec::new());
    Ok(())
}

fn suite_jobs(
    path: &Path,
    file: &CampaignFile,
    entry: &SuiteEntry,
    suite_file: PathBuf,
    plan: &mut Plan,
) -> Result<()> {
    let text = std::fs::read_to_string(&suite_file)
        .with_context(|| format!("cannot read {}", suite_file.display()))?;
    let suite = vanspr_sim::Suite::from_toml(&text)
        .with_context(|| format!("the suite {} is not valid", suite_file.display()))?;
    let name = entry.name.clone().unwrap_or(suite.name.clone());
    let modes = entry.modes.as_ref().unwrap_or(&file.modes);
    check_modes(path, &name, modes, Needs::World)?;
    let world_path = suite.world_path(&suite_file);
    let world = vanspr_world::World::open(&world_path).with_context(|| {
        format!(
            "{}: the suite {}'s world {} (build it with vworld build)",
            path.display(),
            suite_file.display(),
            world_path.display()
        )
    })?;
    let world_path = world_path.canonicalize()?;
    let names: Vec<String> = suite.runs(&world)?.into_iter().map(|r| r.name).collect();
    let runs = match &entry.runs {
        None => names,
        Some(wanted) => {
            if let Some(unknown) = wanted.iter().find(|w| !names.contains(w)) {
                bail!(
                    "{}: entry {name:?}: the suite has no run {unknown:?} (it has {})",
                    path.display(),
                    names.join(", ")
                );
            }
            wanted.clone()
        }
    };
    let (seeds, labelled) = match &entry.seeds {
        Some(seeds) => (seeds.expand(), true),
        None => (vec![suite.seed], false),
    };
    if seeds.is_empty() || runs.is_empty() {
        bail!("{}: entry {name:?} has no runs or no seeds", path.display());
    }
    plan.add_input(&suite_file, text.as_bytes());
    // The frames are rendered from the world and flown against it: a rebuilt world is a
    // different campaign too.
    if !plan.inputs.iter().any(|(p, _)| *p == world_path) {
        let world_bytes = std::fs::read(&world_path)
            .with_context(|| format!("cannot read {}", world_path.display()))?;
        plan.add_input(&world_path, &world_bytes);
    }
    let mut labelled_runs = Vec::new();
    for seed in seeds {
        for run in &runs {
            let label = match labelled {
                true => format!("{run}/seed-{seed}"),
                false => run.clone(),
            };
            let source = Source::Suite {
                file: suite_file.clone(),
                seed,
                run: run.clone(),
                world: world_path.clone(),
            };
            labelled_runs.push((label, source));
        }
    }
    plan.push_jobs(&name, &labelled_runs, modes, &|_| entry.fly_args.clone());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn campaign(dir: &Path, text: &str) -> PathBuf {
        let scenario = "format = \"vanspr-scenario/1\"\nname = \"cruise\"\nseed = 1\n[profile]\n\
                        kind = \"cruise\"\nlat_deg = 35.0\nlon_deg = -120.0\nground_h_m = 100.0\n\
                        track_deg = 0.0\nagl_ft = 1000.0\nairspeed_kt = 120.0\nduration_s = 5.0\n\
                        [landmarks]\n";
        std::fs::write(dir.join("cruise.toml"), scenario).expect("write");
        let path = dir.join("campaign.toml");
        std::fs::write(&path, text).expect("write");
        path
    }

    #[test]
    fn seeds_and_modes_expand_in_the_files_order() {
        let dir = tempfile::tempdir().expect("dir");
        let path = campaign(
            dir.path(),
            "format = \"vanspr-campaign/1\"\nname = \"mc\"\nmodes = [\"ins\", \"landmarks\"]\n\
             [[scenario]]\nfile = \"cruise.toml\"\nseeds = { first = 5, count = 3 }\n\
             [[scenario]]\nfile = \"cruise.toml\"\nname = \"again\"\nseeds = [9]\nmodes = [\"ins\"]\n",
        );
        let plan = plan(&path).expect("plan");
        let labels: Vec<_> = plan
            .jobs
            .iter()
            .map(|j| format!("{} {}/{} {}", j.index, j.entry, j.run, j.mode))
            .collect();
        assert_eq!(
            labels,
            [
                "0 cruise/seed-5 ins",
                "1 cruise/seed-6 ins",
                "2 cruise/seed-7 ins",
                "3 cruise/seed-5 landmarks",
                "4 cruise/seed-6 landmarks",
                "5 cruise/seed-7 landmarks",
                "6 again/seed-9 ins"
            ]
        );
        assert_eq!(plan.jobs[1].log, Path::new("logs/cruise/seed-6"));
        assert_eq!(plan.jobs[4].log, plan.jobs[1].log);
        assert_eq!(plan.inputs.len(), 2);
    }

    #[test]
    fn a_mode_the_runs_cannot_fly_is_refused_by_name() {
        let dir = tempfile::tempdir().expect("dir");
        let path = campaign(
            dir.path(),
            "format = \"vanspr-campaign/1\"\nname = \"mc\"\n\
             [[scenario]]\nfile = \"cruise.toml\"\nseeds = [1]\nmodes = [\"tight\"]\n",
        );
        let err = format!("{:#}", plan(&path).expect_err("tight needs a world"));
        assert!(
            err.contains("campaign.toml") && err.contains("\"tight\""),
            "{err}"
        );
        let path = campaign(
            dir.path(),
            "format = \"vanspr-campaign/1\"\nname = \"mc\"\n\
             [[scenario]]\nfile = \"cruise.toml\"\nseeds = [1]\nmodes = [\"fast\"]\n",
        );
        let err = format!("{:#}", plan(&path).expect_err("no such mode"));
        assert!(err.contains("unknown mode \"fast\""), "{err}");
    }

    #[test]
    fn the_same_run_twice_is_refused() {
        let dir = tempfile::tempdir().expect("dir");
        let path = campaign(
            dir.path(),
            "format = \"vanspr-campaign/1\"\nname = \"mc\"\nmodes = [\"ins\"]\n\
             [[scenario]]\nfile = \"cruise.toml\"\nseeds = [1, 1]\n",
        );
        let err = format!("{:#}", plan(&path).expect_err("duplicate"));
        assert!(err.contains("appears twice"), "{err}");
    }

    #[test]
    fn a_missing_scenario_is_named() {
        let dir = tempfile::tempdir().expect("dir");
        let path = campaign(
            dir.path(),
            "format = \"vanspr-campaign/1\"\nname = \"mc\"\nmodes = [\"ins\"]\n\
             [[scenario]]\nfile = \"nowhere.toml\"\nseeds = [1]\n",
        );
        let err = format!("{:#}", plan(&path).expect_err("missing"));
        assert!(err.contains("nowhere.toml"), "{err}");
    }
}
