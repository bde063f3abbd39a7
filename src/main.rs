//! The `motionlake` command line. Thin by design: each subcommand parses flags into a struct and
//! calls the library; exit codes are decided here and only here.

mod cli;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    // Rust ignores SIGPIPE, so `motionlake eval ... | head` would panic on the closed pipe;
    // the default action ends the process quietly, as for every other Unix filter.
    // SAFETY: called first thing, before any thread exists; SIG_DFL is a valid disposition.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let args = cli::Cli::parse();
    match cli::run(args) {
        Ok(code) => code,
        Err(e) => {
            // Errors quote input (a TOML line with its caret, a CSV cell): every line is bounded.
            eprintln!("motionlake: error: {}", motionlake::limits::clip_lines(&format!("{e:#}"), 240, 40));
            ExitCode::from(cli::EXIT_FATAL)
        }
    }
}
