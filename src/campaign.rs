//! `vanspr campaign`: plan, run (local cores or Slurm), run one job, collect, status.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use vanspr_campaign::slurm::{self, SlurmOptions};
use vanspr_campaign::{collect, local, plan, CampaignDir};

use crate::flags::{CampaignCommand, CampaignRunArgs, Engine};

/// This program, for the jobs' `vanspr sim` and `vanspr fly`.
fn this_program() -> Result<PathBuf> {
    std::env::current_exe().context("cannot find the vanspr program itself")
}

pub fn run(command: CampaignCommand) -> Result<()> {
    match command {
        CampaignCommand::Plan(args) => {
            let campaign = CampaignDir::create(&args.dir, plan(&args.campaign)?)?;
            println!(
                "{}: {} jobs planned into {}",
                campaign.plan.name,
                campaign.plan.jobs.len(),
                args.dir.join(vanspr_campaign::job::PLAN_FILE).display()
            );
            Ok(())
        }
        CampaignCommand::Run(args) => run_campaign(&args),
        CampaignCommand::RunOne(args) => {
            CampaignDir::open(&args.dir)?.run_range(args.index, args.count, &this_program()?)
        }
        CampaignCommand::Collect(args) => {
            collect(&CampaignDir::open(&args.dir)?)?;
            Ok(())
        }
        CampaignCommand::Status(args) => {
            let campaign = CampaignDir::open(&args.dir)?;
            let jobs = campaign.plan.jobs.len();
            let (pending, failed) = (campaign.pending().len(), campaign.failed().len());
            println!(
                "{}: {} of {jobs} jobs done, {failed} failed, {} not run",
                campaign.plan.name,
                jobs - pending,
                pending - failed
            );
            slurm::report(&campaign)
        }
    }
}

fn run_campaign(args: &CampaignRunArgs) -> Result<()> {
    let campaign = CampaignDir::create(&args.dir, plan(&args.campaign)?)?;
    let vanspr = this_program()?;
    match args.engine {
        Engine::Local => {
            let workers = args
                .jobs
                .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
            let outcome = local::run(&campaign, &vanspr, workers)?;
            println!(
                "{}: {} jobs run, {} already done, {} failed",
                campaign.plan.name,
                outcome.ran,
                outcome.already_done,
                outcome.failed.len()
            );
            let collected = collect(&campaign)?;
            if !collected.failed.is_empty() {
                bail!(
                    "{} of {} jobs failed (their errors: {}/jobs/*.failed); the rest are collected",
                    collected.failed.len(),
                    campaign.plan.jobs.len(),
                    args.dir.display()
                );
            }
            Ok(())
        }
        Engine::Slurm => {
            let options = SlurmOptions {
                limit: args.slurm_limit,
                cpus_per_task: args.slurm_cpus,
                jobs_per_task: args.slurm_jobs_per_task.max(1),
                mem: args.slurm_mem.clone(),
                time: args.slurm_time.clone(),
                partition: args.slurm_partition.clone(),
                extra: args.sbatch_args.clone(),
                wait: args.wait,
            };
            let submission = slurm::submit(&campaign, &vanspr, &options)?;
            println!(
                "{}: submitted array job(s) {} and collect job {}{}",
                campaign.plan.name,
                match submission.arrays.is_empty() {
                    true => "(none: every job is done)".into(),
                    false => submission.arrays.join(", "),
                },
                submission.collect,
                match args.wait {
                    true => ", all ended",
                    false => "; `vanspr campaign status DIR` follows them",
                }
            );
            if args.wait {
                let unfinished = campaign.pending().len();
                if unfinished > 0 {
                    bail!(
                        "{unfinished} of {} jobs did not finish (see {}/slurm/logs and jobs/*.failed)",
                        campaign.plan.jobs.len(),
                        args.dir.display()
                    );
                }
            }
            Ok(())
        }
    }
}
