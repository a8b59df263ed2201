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
mod sim;

use std::io::Write;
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
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            // A closed pipe (`vanspr check-log run7 | head`) is not an error.
            if err.chain().any(|c| {
                c.downcast_ref::<std::io::Error>()
                    .is_some_and(|e| e.kind() == std::io::ErrorKind::BrokenPipe)
            }) {
                return ExitCode::SUCCESS;
            }
            let mut stderr = std::io::stderr().lock();
            let _ = writeln!(stderr, "vanspr: error: {err}");
            for cause in err.chain().skip(1) {
                let _ = writeln!(stderr, "  cause: {cause}");
            }
            ExitCode::from(2)
        }
    }
}
