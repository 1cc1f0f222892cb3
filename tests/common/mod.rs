//! Helpers shared by the whole-binary tests: how to start the `navcam` binary (directly, or
//! through an emulator when the tests themselves run under qemu for another architecture) and
//! where the committed fixtures live.

#![allow(dead_code)]

use std::path::PathBuf;
use std::process::Command;

/// A `Command` for the `navcam` binary under test.
///
/// When `NAVCAM_BIN_RUNNER` is set (CI sets it to `qemu-aarch64 -L /usr/aarch64-linux-gnu`
/// while running the aarch64 tests under qemu), the binary is started through that runner,
/// since the kernel cannot execute foreign binaries without binfmt_misc.
pub fn navcam() -> Command {
    let bin = env!("CARGO_BIN_EXE_navcam");
    match std::env::var("NAVCAM_BIN_RUNNER") {
        Ok(runner) if !runner.trim().is_empty() => {
            let mut parts = runner.split_whitespace();
            let mut cmd = Command::new(parts.next().expect("non-empty runner"));
            cmd.args(parts).arg(bin);
            cmd
        }
        _ => Command::new(bin),
    }
}

/// Path of a committed file by its path in the repository (e.g. `models/segment_int8.onnx`).
pub fn repo(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(rel)
}

/// Path of a committed fixture under `tests/data/`.
pub fn data(rel: &str) -> PathBuf {
    repo("tests/data").join(rel)
}

/// Runs `cmd`, which must succeed (else the test fails with its stderr), and returns its stdout.
pub fn stdout_of(cmd: &mut Command) -> String {
    let out = cmd.output().expect("navcam runs");
    assert!(
        out.status.success(),
        "{:?} failed: {}",
        cmd,
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("UTF-8 output")
}
