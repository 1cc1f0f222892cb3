//! The agent (`navcam run`, `navcam demo`, `navcam sim drive --policy agent`,
//! `navcam eval`): the whole pipeline from a stereo pair to a command for the robot.
//!
//! - [`perceive`]: rectify -> stereo -> floor mask (segmenter / stereo / fused) -> classifier,
//!   one [`perceive::Perceiver`] built once with all its buffers.
//! - [`crate::decide`]: fusion, safety and smoothing (already a stage of its own).
//! - [`run`]: the [`run::Agent`] ties perception, decision and the [`run::CommandLink`] together
//!   in step or continuous mode, with the failure handling (camera lost or frozen, model error,
//!   link loss -> Stop) and the once-a-second summary line.
//! - [`feed`]: newest-pair delivery from a live camera thread, or inline replay.
//! - [`health`]: frozen-camera detection and systemd notification/watchdog.

pub mod build;
pub mod feed;
pub mod health;
pub mod perceive;
pub mod policy;
pub mod report;
pub mod robot;
pub mod run;
pub mod settings;
pub mod sources;
pub mod view;
