//! `vanspr`: the VANSPR runtime. Parses the command line, runs one command, prints its one
//! error with the whole cause chain, and sets the exit status (0 ok, 2 error).
//!
//! Conventions (frames, units, heights, time) are stated once in `docs/conventions.md`.

mod allocator;
mod calibrate;
mod campaign;
mod check_log;
mod flags;
mod fly;
mod import;
mod sim;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    allocator::tune();
    let cli = flags::Cli::parse();
    let result = match cli.command {
        flags::Command::CheckLog(args) => check_log::run(&args),
        flags::Command::Fly(args) => fly::run(&args),
        flags::Command::Sim(args) => sim::run(&args),
        flags::Command::Calibrate(args) => calibrate::run(&args),
        flags::Command::Campaign(command) => campaign::run(command),
        flags::Command::Import(command) => import::run(command),
    };
    vanspr_files::report::exit_status("vanspr", result)
}
