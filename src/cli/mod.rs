//! Command-line parsing and dispatch. Every subcommand validates its whole configuration before
//! any work starts and returns an exit code (documented in the README):
//! 0 success (all arrived, no fault), 1 completed with faults or not all arrived,
//! 2 bad input (usage or scenario), 3 runtime failure.
mod sim;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

pub const EXIT_OK: u8 = 0;
pub const EXIT_INCOMPLETE: u8 = 1;
pub const EXIT_BAD_INPUT: u8 = 2;
pub const EXIT_RUNTIME: u8 = 3;

#[derive(Parser)]
#[command(name = "columba", version, about = "Zero-copy shared-memory swarm runtime for pigeon-inspired UAV flocking")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the whole swarm in one process, deterministically.
    Sim(sim::Args),
}

/// A failure with the exit code it maps to.
#[derive(Debug)]
pub struct Failure {
    pub code: u8,
    pub error: anyhow::Error,
}

impl Failure {
    pub fn bad_input(e: impl Into<anyhow::Error>) -> Self {
        Failure { code: EXIT_BAD_INPUT, error: e.into() }
    }
    pub fn runtime(e: impl Into<anyhow::Error>) -> Self {
        Failure { code: EXIT_RUNTIME, error: e.into() }
    }
}

pub fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let code = if e.use_stderr() { EXIT_BAD_INPUT } else { EXIT_OK };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    let result = match cli.command {
        Command::Sim(a) => sim::run(a),
    };
    match result {
        Ok(code) => ExitCode::from(code),
        Err(f) => {
            eprintln!("columba: error: {:#}", f.error);
            ExitCode::from(f.code)
        }
    }
}
