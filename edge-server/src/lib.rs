//! The A²-UAV edge server σ.
//!
//! - [`model`]: the model TOML shared by the inference worker and A²-TA.
//! - [`preprocess`]: JPEG → normalised CHW tensor.
//! - [`classifier`]: ONNX Runtime session (`ort`, loaded dynamically).
pub mod classifier;
pub mod model;
pub mod preprocess;
