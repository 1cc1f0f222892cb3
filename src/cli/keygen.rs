//! `navcam keygen`: writes a fresh random 32-byte link key as 64 hex digits. `navcam keygen >
//! key` works as is: when standard output is a regular file it is restricted to mode 600.

use anyhow::Context;
use navcam::wire::Key;
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

/// Make a new pre-shared key for the robot link.
#[derive(clap::Args)]
pub struct Args {
    /// Write the key to this file (created with mode 600; refuses to overwrite) instead of
    /// standard output.
    #[arg(short, long, value_name = "FILE")]
    out: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let key = Key::generate()?;
    let line = key.to_hex_line();
    match args.out {
        Some(path) => {
            let mut opts = std::fs::OpenOptions::new();
            opts.write(true).create_new(true);
            #[cfg(unix)]
            {
                use std::os::unix::fs::OpenOptionsExt;
                opts.mode(0o600);
            }
            let mut f = opts
                .open(&path)
                .with_context(|| format!("creating key file {}", path.display()))?;
            f.write_all(line.as_bytes())
                .with_context(|| format!("writing key file {}", path.display()))?;
        }
        None => {
            restrict_stdout_file().context("restricting the key file's permissions")?;
            let mut out = std::io::stdout().lock();
            out.write_all(line.as_bytes())?;
            out.flush()?;
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// If standard output is a regular file (`navcam keygen > key`), makes it mode 600.
#[cfg(unix)]
fn restrict_stdout_file() -> std::io::Result<()> {
    use std::os::fd::AsFd;
    use std::os::unix::fs::PermissionsExt;
    let file = std::fs::File::from(std::io::stdout().as_fd().try_clone_to_owned()?);
    if file.metadata()?.is_file() {
        file.set_permissions(std::fs::Permissions::from_mode(0o600))?;
    }
    Ok(())
}

#[cfg(not(unix))]
fn restrict_stdout_file() -> std::io::Result<()> {
    Ok(())
}
