//! `navcam config`: print the documented default configuration, or check a config file.

use anyhow::Context;
use navcam::config::{Config, DEFAULTS_TOML};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct Args {
    /// Print the default configuration, every field documented.
    #[arg(long)]
    print_defaults: bool,
    /// Check this config file and print it with all defaults filled in.
    #[arg(long, value_name = "FILE", conflicts_with = "print_defaults")]
    check: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    if let Some(path) = args.check {
        let cfg = Config::load(&path)?;
        print!(
            "{}",
            toml::to_string(&cfg).context("serialising the effective configuration")?
        );
        return Ok(ExitCode::SUCCESS);
    }
    if args.print_defaults {
        print!("{DEFAULTS_TOML}");
        return Ok(ExitCode::SUCCESS);
    }
    anyhow::bail!("nothing to do: pass --print-defaults or --check FILE")
}
