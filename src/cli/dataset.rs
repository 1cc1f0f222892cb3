//! `navcam dataset export`: labelled pairs of recorded sessions into train/val class folders
//! for the training pipeline (see `navcam::dataset`). Prints the counts as one JSON line;
//! `OUT/export.json` lists every exported pair.

use anyhow::Context;
use navcam::dataset::{ExportOptions, export};
use serde_json::json;
use std::path::PathBuf;
use std::process::ExitCode;

/// Datasets made from recorded sessions.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(clap::Subcommand)]
enum Cmd {
    /// Export labelled pairs into OUT/{train,val}/{Left,Straight,Right,Blocked}/.
    Export(ExportArgs),
}

#[derive(clap::Args)]
struct ExportArgs {
    /// Session directories.
    #[arg(required = true, value_name = "SESSION")]
    sessions: Vec<PathBuf>,
    /// Output directory (must not hold train/ or val/ yet).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Keep as many pairs per class as the smallest class has, on each side.
    #[arg(long)]
    balance: bool,
    /// Fraction of pairs for training (the rest is validation), by time blocks.
    #[arg(long, default_value_t = 0.8)]
    split: f64,
    /// Length of a time block in seconds (whole blocks go to one side).
    #[arg(long, default_value_t = 10.0, value_name = "SECS")]
    block_s: f64,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    match args.cmd {
        Cmd::Export(a) => {
            let opts = ExportOptions {
                split: a.split,
                balance: a.balance,
                block_s: a.block_s,
            };
            let r = export(&a.sessions, &a.out, &opts)
                .with_context(|| format!("exporting into {}", a.out.display()))?;
            for w in r.read_issues.iter().chain(&r.warnings) {
                eprintln!("navcam: warning: {w}");
            }
            let named = |c: [u64; 4]| json!({"Left": c[0], "Straight": c[1], "Right": c[2], "Blocked": c[3]});
            println!(
                "{}",
                json!({
                    "out": a.out.display().to_string(),
                    "train": named(r.train),
                    "val": named(r.val),
                    "found": named(r.found),
                    "unlabelled": r.unlabelled,
                    "dropped_by_balance": r.dropped_by_balance,
                    "blocks_train": r.blocks_train,
                    "blocks_val": r.blocks_val,
                    "read_issues": r.read_issues.len(),
                })
            );
            Ok(ExitCode::SUCCESS)
        }
    }
}
