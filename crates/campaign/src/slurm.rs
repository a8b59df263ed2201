//! The Slurm engine (`--engine slurm`): the campaign's unfinished jobs as `sbatch --array`
//! job arrays (at most `limit` tasks at once, each `vanspr campaign run-one DIR INDEX`), and
//! a collect job that runs once they have all ended (`--dependency=afterany`), whatever their
//! exit, through `vanspr_slurm`. The campaign folder must be on a file system every node sees.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use vanspr_slurm::{sh_quote, submit_array, ArraySpec};
pub use vanspr_slurm::{SlurmOptions, Submission};

use crate::job::CampaignDir;

/// Submit `campaign`'s unfinished jobs and their collect job. The folder and `vanspr` are
/// given to the tasks as absolute paths.
pub fn submit(campaign: &CampaignDir, vanspr: &Path, options: &SlurmOptions) -> Result<Submission> {
    let dir: PathBuf = campaign
        .dir
        .canonicalize()
        .with_context(|| campaign.dir.display().to_string())?;
    let vanspr = sh_quote(
        &vanspr
            .canonicalize()
            .with_context(|| vanspr.display().to_string())?
            .display()
            .to_string(),
    );
    let quoted_dir = sh_quote(&dir.display().to_string());
    // The tasks: each group of `jobs_per_task` consecutive jobs with one not done.
    let per_task = options.jobs_per_task.max(1);
    let mut tasks: Vec<usize> = campaign
        .pending()
        .into_iter()
        .map(|i| i / per_task)
        .collect();
    tasks.dedup();
    submit_array(
        &ArraySpec {
            name: &format!("vanspr-{}", campaign.plan.name),
            folder: &dir.join("slurm"),
            task_line: format!(
                "exec {vanspr} campaign run-one {quoted_dir} \"$(( VANSPR_TASK * {per_task} ))\" --count {per_task}"
            ),
            tasks: &tasks,
            then_line: format!("exec {vanspr} campaign collect {quoted_dir}"),
            then_after_success: false,
        },
        options,
    )
}

/// What Slurm says of the jobs last submitted from `campaign`'s folder.
pub fn report(campaign: &CampaignDir) -> Result<()> {
    if vanspr_slurm::report(&campaign.dir.join("slurm"))?.is_none() {
        println!("nothing submitted to Slurm from {}", campaign.dir.display());
    }
    Ok(())
}
