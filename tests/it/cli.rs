//! Whole-binary tests of the small commands (`config`), with the real binary.

use crate::common;

use common::navcam;

#[test]
fn print_defaults_is_a_valid_config() {
    let out = navcam()
        .args(["config", "--print-defaults"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("[decide]"));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("navcam.toml");
    std::fs::write(&path, &text).unwrap();
    let out = navcam()
        .args(["config", "--check"])
        .arg(&path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn bad_config_is_reported_with_file_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.toml");
    std::fs::write(&path, "[decide]\nsmoothing = 99\n").unwrap();
    let out = navcam()
        .args(["config", "--check"])
        .arg(&path)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("bad.toml") && err.contains("smoothing"),
        "{err}"
    );
}
