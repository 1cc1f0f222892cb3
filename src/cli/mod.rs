//! Subcommands of the `navcam` binary, one module each.
pub mod disparity;
