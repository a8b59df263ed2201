//! Command-line flags.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

/// GPS-denied aircraft navigation by statistical predictive rendering.
#[derive(Parser, Debug)]
#[command(name = "vanspr", version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Validate a run log and report what it holds: spans, rates, gaps, frames, mountings
    /// and every problem found. Run it before anything else.
    CheckLog(CheckLogArgs),
}

#[derive(Args, Debug)]
pub struct CheckLogArgs {
    /// The run-log folder (EuRoC/ASL layout plus run.toml).
    pub dir: PathBuf,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Fail (exit status 2) when the log has problems that do not stop it being used.
    #[arg(long)]
    pub strict: bool,
}
