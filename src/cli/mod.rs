//! Subcommands of the `navcam` binary, one module each.

pub mod capture;
pub mod classify;
pub mod config;
pub mod dataset;
pub mod doctor;
pub mod eval;
pub mod keygen;
pub mod robot_sim;
pub mod segment;
pub mod send;
pub mod sim;
