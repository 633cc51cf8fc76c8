//! The A²-UAV edge server σ.
//!
//! - [`serve`]: task listener + inference worker pool (`a2uav-edge serve`).
//! - [`report`]: accomplished-task accounting (paper, Definition 2).
//! - [`classifier`]: ONNX Runtime session (`ort`, loaded dynamically).
//! - [`preprocess`]: JPEG → normalised CHW tensor.
//! - [`model`]: the model TOML shared by the inference worker and A²-TA.
//! - [`config`]: `edge.toml` + flags.
pub mod classifier;
pub mod config;
pub mod model;
pub mod preprocess;
pub mod report;
pub mod serve;
