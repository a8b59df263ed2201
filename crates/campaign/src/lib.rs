//! Monte Carlo campaigns (`docs/campaign.md`): a campaign file names scenarios and suites,
//! seeds and modes; `plan` expands it into numbered jobs (simulate a run, fly it in one mode,
//! score it), each independent and written whole or not at all; an engine runs them (the
//! local cores, or a Slurm job array); `collect` makes the tables of whatever has finished.
//!
//! Layout of a campaign folder:
//! - `plan.json`: the jobs, in the campaign file's order;
//! - `logs/<entry>/<run>/`: each run's log, simulated once for all its modes;
//! - `jobs/<index>/`: a finished job, its `result.json` and the flown solution (`fly/`);
//!   `jobs/<index>.failed`: why its last attempt failed;
//! - `results.json`, `timings.json`, `<entry>.svg`/`.png`: what `collect` wrote;
//! - `slurm/`: the scripts submitted, their output, and the job ids.

pub mod collect;
pub mod job;
pub mod local;
pub mod score;
pub mod slurm;
pub mod spec;

pub use collect::{collect, Collected};
pub use job::{CampaignDir, Outcome};
pub use spec::plan;
