//! The model TOML: which ONNX file, how to feed it, how to read its output.
//!
//! One description serves the inference worker and the A²-TA analyzer, so
//! both classify an image in exactly the same way.

use std::path::{Path, PathBuf};

use a2uav_common::config::{FieldError, Validate};
use serde::Deserialize;

/// A classifier described by `config/models/*.toml`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelSpec {
    pub name: String,
    /// The ONNX file (see [`ModelSpec::resolve`] for relative paths).
    pub onnx: PathBuf,
    /// TSV of `index  wnid  name`, in the model's output order.
    pub labels: PathBuf,
    /// Name of the image input, float32 `[N, 3, S, S]`.
    pub input: String,
    /// Name of the logits output, `[N, classes]`.
    pub output: String,
    /// S: the square crop fed to the network.
    pub input_size: u32,
    /// The shorter image side is resized to this before the centre crop.
    pub resize_shorter: u32,
    pub mean: [f32; 3],
    pub std: [f32; 3],
    /// ONNX Runtime execution providers to try, in order (default
    /// `["cpu"]`): `tensorrt`, `cuda`, `openvino`, `xnnpack`, `cpu`. One the
    /// loaded library lacks is skipped with a warning; the CPU provider is
    /// always there behind the others.
    #[serde(default = "cpu_only")]
    pub execution_providers: Vec<Provider>,
}

/// An ONNX Runtime execution provider the edge can ask for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Provider {
    /// NVIDIA TensorRT (JetPack's ONNX Runtime GPU library on a Jetson).
    Tensorrt,
    /// NVIDIA CUDA.
    Cuda,
    /// Intel OpenVINO.
    Openvino,
    /// XNNPACK (Arm and x86 CPUs).
    Xnnpack,
    /// ONNX Runtime's own CPU kernels.
    Cpu,
}

impl Provider {
    /// The name in the TOML.
    pub fn name(self) -> &'static str {
        match self {
            Self::Tensorrt => "tensorrt",
            Self::Cuda => "cuda",
            Self::Openvino => "openvino",
            Self::Xnnpack => "xnnpack",
            Self::Cpu => "cpu",
        }
    }
}

fn cpu_only() -> Vec<Provider> {
    vec![Provider::Cpu]
}

impl Validate for ModelSpec {
    fn validate(&self) -> Result<(), FieldError> {
        if self.input_size == 0 || self.input_size > 1024 {
            return Err(FieldError::new("input_size", "expected 1..=1024 pixels"));
        }
        if self.resize_shorter < self.input_size {
            return Err(FieldError::new(
                "resize_shorter",
                format!("expected >= input_size ({})", self.input_size),
            ));
        }
        if let Some(i) = self.std.iter().position(|s| !s.is_finite() || *s <= 0.0) {
            return Err(FieldError::new(
                format!("std[{i}]"),
                "expected a positive number",
            ));
        }
        if self.input.is_empty() {
            return Err(FieldError::new("input", "expected the ONNX input name"));
        }
        if self.output.is_empty() {
            return Err(FieldError::new("output", "expected the ONNX output name"));
        }
        if self.execution_providers.is_empty() {
            return Err(FieldError::new(
                "execution_providers",
                "expected at least one of \"tensorrt\", \"cuda\", \"openvino\", \"xnnpack\", \"cpu\"",
            ));
        }
        let last = self.execution_providers.len() - 1;
        for (i, p) in self.execution_providers.iter().enumerate() {
            if *p == Provider::Cpu && i != last {
                return Err(FieldError::new(
                    format!("execution_providers[{i}]"),
                    "\"cpu\" must come last: ONNX Runtime's CPU kernels take whatever the providers before it do not",
                ));
            }
            if self.execution_providers[..i].contains(p) {
                return Err(FieldError::new(
                    format!("execution_providers[{i}]"),
                    format!("{:?} is listed twice", p.name()),
                ));
            }
        }
        Ok(())
    }
}

/// The cache directory the setup script fills: `$A2UAV_HOME`, else
/// `~/.cache/a2uav`.
pub fn a2uav_home() -> PathBuf {
    if let Some(h) = std::env::var_os("A2UAV_HOME") {
        return PathBuf::from(h);
    }
    let home = std::env::var_os("HOME").map_or_else(|| PathBuf::from("."), PathBuf::from);
    home.join(".cache").join("a2uav")
}

impl ModelSpec {
    /// Floats in one preprocessed image: 3 channels of `input_size`².
    pub fn tensor_len(&self) -> usize {
        3 * (self.input_size as usize).pow(2)
    }

    /// Resolves a path from the TOML: absolute as is; relative, next to the
    /// TOML file `spec_path`, then in `$A2UAV_HOME/models`.
    pub fn resolve(spec_path: &Path, file: &Path) -> Result<PathBuf, Vec<PathBuf>> {
        if file.is_absolute() {
            return if file.exists() {
                Ok(file.to_owned())
            } else {
                Err(vec![file.to_owned()])
            };
        }
        let candidates = [
            spec_path.parent().unwrap_or(Path::new(".")).join(file),
            a2uav_home().join("models").join(file),
        ];
        candidates
            .iter()
            .find(|p| p.exists())
            .cloned()
            .ok_or_else(|| candidates.to_vec())
    }
}
