//! The local engine (`--engine local`, the default): the campaign's unfinished jobs on this
//! machine's cores, a worker a core, with a progress bar on a terminal.

use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use anyhow::Result;
use indicatif::{ProgressBar, ProgressStyle};

use crate::job::{CampaignDir, Outcome};

/// What a local run did.
#[derive(Debug, Default)]
pub struct LocalRun {
    pub ran: usize,
    pub already_done: usize,
    /// Failed jobs with their errors, by index.
    pub failed: Vec<(usize, String)>,
}

/// Run every unfinished job of `campaign` with `workers` at a time (each job's own `vanspr`
/// processes use what cores they can besides).
pub fn run(campaign: &CampaignDir, vanspr: &Path, workers: usize) -> Result<LocalRun> {
    // In index order: the plan puts each run's first mode first (`spec`).
    let order = campaign.pending();
    let already_done = campaign.plan.jobs.len() - order.len();
    let bar = ProgressBar::new(order.len() as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{bar:40} {pos}/{len} jobs {elapsed_precise} (eta {eta}) {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let next = AtomicUsize::new(0);
    let outcome = Mutex::new(LocalRun {
        already_done,
        ..Default::default()
    });
    std::thread::scope(|scope| {
        for _ in 0..workers.max(1).min(order.len().max(1)) {
            scope.spawn(|| {
                while let Some(&index) = order.get(next.fetch_add(1, Ordering::SeqCst)) {
                    let result = campaign.run_one(index, vanspr);
                    let mut tally = outcome.lock().unwrap_or_else(|p| p.into_inner());
                    match result {
                        Ok(Outcome::Done) => tally.ran += 1,
                        Ok(Outcome::AlreadyDone) => tally.already_done += 1,
                        Err(e) => {
                            let job = &campaign.plan.jobs[index];
                            let line = format!(
                                "job {index} ({}/{} {}) failed: {e:#}",
                                job.entry, job.run, job.mode
                            );
                            // A hidden bar (no terminal) prints nothing of its own.
                            match bar.is_hidden() {
                                true => eprintln!("{line}"),
                                false => bar.println(line),
                            }
                            tally.failed.push((index, format!("{e:#}")));
                        }
                    }
                    bar.set_message(match tally.failed.len() {
                        0 => String::new(),
                        n => format!("{n} failed"),
                    });
                    bar.inc(1);
                }
            });
        }
    });
    bar.finish_and_clear();
    let mut outcome = outcome.into_inner().unwrap_or_else(|p| p.into_inner());
    outcome.failed.sort();
    Ok(outcome)
}
