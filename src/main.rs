//! The `motionlake` command line. Thin by design: each subcommand parses flags into a struct and
//! calls the library; exit codes are decided here and only here.

mod cli;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let args = cli::Cli::parse();
    match cli::run(args) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("motionlake: error: {e:#}");
            ExitCode::from(cli::EXIT_FATAL)
        }
    }
}
