//! `vanspr check-log DIR`.

use std::io::Write;

use anyhow::{Context, Result};
use vanspr_runlog::{check, RunLog};

use crate::flags::CheckLogArgs;

pub fn run(args: &CheckLogArgs) -> Result<()> {
    let log = RunLog::read(&args.dir)
        .with_context(|| format!("the run log {} is not usable", args.dir.display()))?;
    let mut report = check::report(&log);
    // The frames are opened as the flight will open them, so what will give no update is
    // known before the flight.
    report
        .problems
        .extend(vanspr_flight::frames::inspect_frames(&log));
    let mut stdout = std::io::stdout().lock();
    if args.json {
        serde_json::to_writer_pretty(&mut stdout, &report)?;
        writeln!(stdout)?;
    } else {
        write!(stdout, "{report}")?;
    }
    stdout.flush()?;
    if args.strict && !report.problems.is_empty() {
        anyhow::bail!("{} problems found (--strict)", report.problems.len());
    }
    Ok(())
}
