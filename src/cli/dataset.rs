//! `navcam dataset export`: labelled pairs of recorded sessions into train/val class folders
//! for the training pipeline (see `navcam::dataset`). Prints the counts as one JSON line;
//! `OUT/export.json` lists every exported pair.
//!
//! `navcam dataset pseudo-label`: stereo pseudo-labels of recorded sessions for the floor
//! segmenter (see `navcam::dataset::pseudo`); prints one JSON summary line per session.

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
    /// Floor pseudo-labels from stereo (255 floor, 0 other, 128 unknown) for the segmenter.
    PseudoLabel(PseudoArgs),
}

#[derive(clap::Args)]
struct PseudoArgs {
    /// Session directory (repeatable); each goes to OUT/<session name>/ when several are given.
    #[arg(long = "session", required = true, value_name = "DIR")]
    sessions: Vec<PathBuf>,
    /// Output directory: SEQ.left.*, SEQ.pseudo.png, manifest.jsonl, summary.json.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Stereo calibration (OpenCV YAML) for sessions of raw camera frames.
    #[arg(long, value_name = "FILE")]
    calib: Option<PathBuf>,
    /// Override a threshold of `navcam::dataset::pseudo::PseudoParams`, e.g.
    /// `--set min_texture=2.5` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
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

fn run_pseudo(a: PseudoArgs) -> anyhow::Result<ExitCode> {
    use navcam::calib::{Rectifier, RectifyOptions, StereoCalibration};
    use navcam::dataset::pseudo::{PseudoParams, label_session};
    let calib = a
        .calib
        .as_ref()
        .map(|p| StereoCalibration::load(p).with_context(|| format!("calibration {}", p.display())))
        .transpose()?;
    let mut params = PseudoParams::default();
    for kv in &a.set {
        let (k, v) = kv
            .split_once('=')
            .with_context(|| format!("--set {kv:?} is not KEY=VALUE"))?;
        params.set(k.trim(), v.trim())?;
    }
    let several = a.sessions.len() > 1;
    for dir in &a.sessions {
        let rectifier = match &calib {
            Some(c) => {
                let meta = navcam::session::SessionReader::open(dir)
                    .with_context(|| format!("session {}", dir.display()))?
                    .meta()
                    .clone();
                let size = (meta.rig.width as usize, meta.rig.height as usize);
                Some(
                    Rectifier::new(c, size, RectifyOptions::default())
                        .with_context(|| format!("rectification for {}", dir.display()))?,
                )
            }
            None => None,
        };
        let out = if several {
            a.out.join(dir.file_name().unwrap_or(dir.as_os_str()))
        } else {
            a.out.clone()
        };
        let s = label_session(dir, &out, rectifier, params.clone())
            .with_context(|| format!("pseudo-labelling {}", dir.display()))?;
        for w in &s.read_issues {
            eprintln!("navcam: warning: {}: {w}", dir.display());
        }
        let line = serde_json::to_string(&s)?;
        std::fs::write(out.join("summary.json"), format!("{line}\n"))
            .with_context(|| format!("writing {}", out.join("summary.json").display()))?;
        println!("{line}");
    }
    Ok(ExitCode::SUCCESS)
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    match args.cmd {
        Cmd::PseudoLabel(a) => run_pseudo(a),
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
