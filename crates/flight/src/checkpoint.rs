//! Partial solutions while a run flies, so that an interrupted run leaves valid outputs.

use std::path::Path;

use vanspr_runlog::solution::UpdateRow;
use vanspr_runlog::RunLog;

use crate::solution::SolutionRecorder;

/// Log time between partial solutions, seconds.
const CHECKPOINT_EVERY_S: f64 = 10.0;

/// Writes the solution so far, marked partial, every `CHECKPOINT_EVERY_S` of log (each file
/// replaced atomically; `summary.json` says `"partial": true` and how far the run got). The
/// finished run overwrites them.
pub struct Checkpointer<'a> {
    log: &'a RunLog,
    dir: Option<&'a Path>,
    next_ns: i64,
}

impl<'a> Checkpointer<'a> {
    /// Into `dir`, or nowhere.
    pub fn new(log: &'a RunLog, dir: Option<&'a Path>) -> Self {
        Self {
            log,
            dir,
            next_ns: log.run.init.timestamp_ns + (CHECKPOINT_EVERY_S * 1e9) as i64,
        }
    }

    /// After the frame at `t_ns`: write when a checkpoint is due. Best effort: a checkpoint
    /// that cannot be written is skipped (the final write reports errors).
    pub fn after_frame(&mut self, t_ns: i64, solution: &SolutionRecorder, updates: &[UpdateRow]) {
        let Some(dir) = self.dir.filter(|_| t_ns >= self.next_ns) else {
            return;
        };
        self.next_ns = t_ns + (CHECKPOINT_EVERY_S * 1e9) as i64;
        let summary = serde_json::json!({
            "program": "vanspr",
            "run": self.log.run.name,
            "partial": true,
            "through_s": (t_ns - self.log.run.init.timestamp_ns) as f64 * 1e-9,
            "note": "an interrupted run: the solution up to through_s; the finished run replaces it",
        });
        let _ = solution.write(dir, self.log.truth.as_ref(), summary, updates);
    }
}
