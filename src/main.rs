//! The `navcam` command line: every subcommand lives in its own module under `cli/`, parses its
//! arguments with clap and reports errors with context (anyhow) at this edge.

mod cli;

use clap::{Parser, Subcommand};

/// Camera-only indoor navigation agent for a Pepper robot.
#[derive(Parser)]
#[command(name = "navcam", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Disparity of a stereo pair (SGM or SAD), written as Middlebury PFM.
    Disparity(cli::disparity::Args),
}

fn main() -> std::process::ExitCode {
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("info"))
        .format_timestamp_millis()
        .init();
    let cli = Cli::parse();
    let result: anyhow::Result<std::process::ExitCode> = match cli.command {
        Command::Disparity(args) => cli::disparity::run(args),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("navcam: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
