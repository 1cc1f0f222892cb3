//! Subcommands of the `navcam` binary, one module each.

pub mod bench;
pub mod capture;
pub mod classify;
pub mod cnn_inputs;
pub mod config;
pub mod dataset;
pub mod demo;
pub mod disparity;
pub mod doctor;
pub mod eval;
pub mod keygen;
pub mod mask_args;
pub mod robot_sim;
pub mod run;
pub mod segment;
pub mod send;
pub mod signals;
pub mod sim;
