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
    /// Classify floor masks into Left / Straight / Right / Blocked.
    Classify(cli::classify::Args),
    /// Segment the floor in RGB images and write each mask as PNG.
    Segment(cli::segment::Args),
    /// Write the 101x101 inputs of the image CNNs (RGB, SGM disparity as JET / grey) as PNGs.
    CnnInputs(cli::cnn_inputs::Args),
    /// Score a pipeline on labelled class folders (accuracy, recall, confusion matrix).
    Eval(cli::eval::Args),
    /// Print the documented default configuration or check a config file.
    Config(cli::config::Args),
    /// Make a new pre-shared link key (`navcam keygen > key`).
    Keygen(cli::keygen::Args),
    /// Send one command to the robot and print its outcome as JSON.
    Send(cli::send::Args),
    /// Run a simulated Pepper that executes authenticated commands.
    RobotSim(cli::robot_sim::Args),
    /// Check cameras, model files, the robot link and GPIO (one OK/FAIL line each).
    Doctor(cli::doctor::Args),
    /// Record a labelled session from the cameras, the simulator or a recorded session.
    Capture(cli::capture::Args),
    /// Datasets from recorded sessions (`navcam dataset export`).
    Dataset(cli::dataset::Args),
    /// The simulator: datasets, recorded walks, closed-loop driving, benchmark.
    Sim(cli::sim::Args),
    /// Run the agent: cameras (or a recording) -> perception -> decision -> Pepper.
    Run(cli::run::Args),
    /// The whole agent on a bundled recording with a simulated robot; writes a report.
    Demo(cli::demo::Args),
    /// Per-stage latency, frames per second, allocations per frame and peak memory.
    Bench(cli::bench::Args),
}

/// Counts allocations for `navcam bench` (one relaxed atomic add per allocation).
#[global_allocator]
static ALLOC: navcam::alloc_count::CountingAlloc = navcam::alloc_count::CountingAlloc;

fn main() -> std::process::ExitCode {
    // Die quietly on a closed pipe (`navcam ... | head`) like other Unix tools, instead of
    // panicking in println!.
    #[cfg(unix)]
    // SAFETY: restoring the default disposition of SIGPIPE before any thread is started.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("info"))
        .format_timestamp_millis()
        .init();
    let cli = Cli::parse();
    let result: anyhow::Result<std::process::ExitCode> = match cli.command {
        Command::Disparity(args) => cli::disparity::run(args),
        Command::Classify(args) => cli::classify::run(args),
        Command::Segment(args) => cli::segment::run(args),
        Command::CnnInputs(args) => cli::cnn_inputs::run(args),
        Command::Eval(args) => cli::eval::run(args),
        Command::Config(a) => cli::config::run(a),
        Command::Keygen(args) => cli::keygen::run(args),
        Command::Send(args) => cli::send::run(args),
        Command::RobotSim(args) => cli::robot_sim::run(args),
        Command::Doctor(args) => cli::doctor::run(args),
        Command::Capture(args) => cli::capture::run(args),
        Command::Dataset(args) => cli::dataset::run(args),
        Command::Sim(a) => cli::sim::run(a),
        Command::Run(a) => cli::run::run_cmd(a),
        Command::Demo(a) => cli::demo::run(a),
        Command::Bench(a) => cli::bench::run(a),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("navcam: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
