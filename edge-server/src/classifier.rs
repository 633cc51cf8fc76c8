//! The DNN at the edge: an ONNX model run by ONNX Runtime through `ort`.
//!
//! ONNX Runtime is loaded at run time (`load-dynamic`) from
//! `$ORT_DYLIB_PATH`, else `$A2UAV_HOME/onnxruntime/libonnxruntime.so.*`,
//! which the setup script unpacks from the official PyPI wheel; nothing is
//! downloaded at build time, so the same build works on an air-gapped Jetson.
//! One process-wide environment; one [`Classifier`] per worker thread.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use a2uav_common::config::{ConfigError, load_toml};
use a2uav_common::planning::labels::{LabelError, LabelMap};
use ndarray::ArrayView4;
use ort::session::Session;
use ort::session::builder::SessionBuilder;
use ort::value::TensorRef;
use thiserror::Error;

use crate::model::{ModelSpec, Provider, a2uav_home};
use crate::preprocess::{PreprocessError, jpeg_to_tensor};

const ORT_LIB: &str = "libonnxruntime.so.1.32.0";

#[derive(Debug, Error)]
pub enum ClassifierError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error("{spec}: field `{field}`: file {file} not found (looked in {looked})", looked = .looked.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", "))]
    Missing {
        spec: PathBuf,
        field: &'static str,
        file: PathBuf,
        looked: Vec<PathBuf>,
    },
    #[error("{path}: {source}")]
    Labels {
        path: PathBuf,
        #[source]
        source: LabelError,
    },
    #[error("{0}: cannot read: {1}")]
    Read(PathBuf, std::io::Error),
    #[error(
        "ONNX Runtime library not found at {0} (set ORT_DYLIB_PATH, or run deploy/setup.sh to fetch it)"
    )]
    NoRuntime(PathBuf),
    #[error("loading ONNX Runtime from {path}: {message}")]
    Runtime { path: PathBuf, message: String },
    #[error("{model}: {message}")]
    Session { model: PathBuf, message: String },
    #[error("model {model} disagrees with {spec}: {message}")]
    Shape {
        model: PathBuf,
        spec: PathBuf,
        message: String,
    },
    #[error("inference failed: {0}")]
    Run(String),
}

/// One top-1 answer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Prediction {
    pub class: u16,
    /// Softmax probability of `class`.
    pub confidence: f32,
}

static ENVIRONMENT: OnceLock<Result<ort::environment::Environment, String>> = OnceLock::new();

/// The ONNX Runtime shared library this process will load.
pub fn runtime_library() -> PathBuf {
    std::env::var_os("ORT_DYLIB_PATH")
        .map(PathBuf::from)
        .unwrap_or_else(|| a2uav_home().join("onnxruntime").join(ORT_LIB))
}

fn environment() -> Result<&'static ort::environment::Environment, ClassifierError> {
    let lib = runtime_library();
    if !lib.exists() {
        return Err(ClassifierError::NoRuntime(lib));
    }
    ENVIRONMENT
        .get_or_init(|| {
            ort::init_from(&lib)
                .map_err(|e| e.to_string())?
                .with_name("a2uav")
                .build()
                .map_err(|e| e.to_string())
        })
        .as_ref()
        .map_err(|message| ClassifierError::Runtime {
            path: lib.clone(),
            message: message.clone(),
        })
}

/// A loaded model plus its preprocessing recipe and labels.
#[derive(Debug)]
pub struct Classifier {
    session: Session,
    spec: ModelSpec,
    labels: LabelMap,
    onnx: PathBuf,
    scratch: Vec<f32>,
    providers: Providers,
}

/// The execution providers a session was given, in priority order, and
/// the ones skipped with the reason.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Providers {
    pub used: Vec<Provider>,
    pub skipped: Vec<(Provider, String)>,
}

impl Providers {
    pub fn iter(&self) -> impl Iterator<Item = &Provider> {
        self.used.iter()
    }
}

/// Registers the `wanted` providers in order, each one only if the loaded
/// ONNX Runtime library has it and it registers; the others are skipped
/// with a warning. ONNX Runtime runs whatever no provider takes on its CPU
/// kernels, so `cpu` (last, [`ModelSpec`] checks) registers nothing: it
/// keeps ONNX Runtime's own CPU defaults (registering ort's `CPU` would
/// turn the CPU memory arena off). A provider that registers but fails
/// when the session is built (no GPU, mismatched CUDA or TensorRT
/// libraries) fails the load with ONNX Runtime's error.
///
/// TensorRT keeps its engines in `$A2UAV_HOME/tensorrt`, so a restart or a
/// second worker does not rebuild them.
fn register_providers(
    mut builder: SessionBuilder,
    wanted: &[Provider],
) -> (SessionBuilder, Providers) {
    use ort::ep::{self, ExecutionProvider};
    let mut out = Providers::default();
    for &p in wanted {
        let (available, dispatch) = match p {
            Provider::Tensorrt => (
                ep::TensorRT::is_available(),
                ep::TensorRT::default()
                    .with_engine_cache(true)
                    .with_engine_cache_path(a2uav_home().join("tensorrt").display())
                    .build(),
            ),
            Provider::Cuda => (ep::CUDA::is_available(), ep::CUDA::default().build()),
            Provider::Openvino => (
                ep::OpenVINO::is_available(),
                ep::OpenVINO::default().build(),
            ),
            Provider::Xnnpack => (ep::XNNPACK::is_available(), ep::XNNPACK::default().build()),
            Provider::Cpu => {
                out.used.push(p);
                break;
            }
        };
        let why = match available {
            Ok(true) => match builder.with_execution_providers([dispatch.error_on_failure()]) {
                Ok(b) => {
                    builder = b;
                    out.used.push(p);
                    continue;
                }
                Err(e) => {
                    let why = format!("does not register: {e}");
                    builder = e.recover();
                    why
                }
            },
            Ok(false) => format!(
                "not in the ONNX Runtime library {}",
                runtime_library().display()
            ),
            Err(e) => format!("cannot be queried: {e}"),
        };
        tracing::warn!(provider = p.name(), reason = %why, "execution provider skipped; trying the next");
        out.skipped.push((p, why));
    }
    if !out.used.contains(&Provider::Cpu) {
        out.used.push(Provider::Cpu);
    }
    (builder, out)
}

impl Classifier {
    /// Loads the model described by the TOML at `spec_path`, with
    /// `intra_threads` ONNX Runtime threads (0 = ONNX Runtime's default).
    pub fn load(spec_path: &Path, intra_threads: usize) -> Result<Self, ClassifierError> {
        let spec: ModelSpec = load_toml(spec_path)?;
        let find = |field: &'static str, file: &Path| {
            ModelSpec::resolve(spec_path, file).map_err(|looked| ClassifierError::Missing {
                spec: spec_path.to_owned(),
                field,
                file: file.to_owned(),
                looked,
            })
        };
        let onnx = find("onnx", &spec.onnx)?;
        let labels_path = find("labels", &spec.labels)?;
        let text = std::fs::read_to_string(&labels_path)
            .map_err(|e| ClassifierError::Read(labels_path.clone(), e))?;
        let labels = LabelMap::from_tsv(&text).map_err(|source| ClassifierError::Labels {
            path: labels_path.clone(),
            source,
        })?;
        let env = environment()?;
        let session_err = |e: &dyn std::fmt::Display| ClassifierError::Session {
            model: onnx.clone(),
            message: e.to_string(),
        };
        let mut builder = Session::builder(env).map_err(|e| session_err(&e))?;
        if intra_threads > 0 {
            builder = builder
                .with_intra_threads(intra_threads)
                .map_err(|e| session_err(&e))?;
        }
        let (mut builder, providers) = register_providers(builder, &spec.execution_providers);
        let session = builder
            .commit_from_file(&onnx)
            .map_err(|e| session_err(&e))?;
        tracing::debug!(model = %onnx.display(), providers = ?providers.iter().map(|p| p.name()).collect::<Vec<_>>(), "model loaded");
        let this = Self {
            session,
            spec,
            labels,
            onnx,
            scratch: Vec::new(),
            providers,
        };
        this.check_signature(spec_path)?;
        Ok(this)
    }

    /// Refuses a model whose input or output disagrees with its TOML, before
    /// any image is fed to it.
    fn check_signature(&self, spec_path: &Path) -> Result<(), ClassifierError> {
        let shape_err = |message: String| ClassifierError::Shape {
            model: self.onnx.clone(),
            spec: spec_path.to_owned(),
            message,
        };
        let input = self
            .session
            .inputs()
            .iter()
            .find(|o| o.name() == self.spec.input)
            .ok_or_else(|| shape_err(format!("no input named {:?}", self.spec.input)))?;
        let s = i64::from(self.spec.input_size);
        let dims: Vec<i64> = input
            .dtype()
            .tensor_shape()
            .map(|sh| sh.iter().copied().collect())
            .unwrap_or_default();
        let ok =
            dims.len() == 4 && dims[1] == 3 && [dims[2], dims[3]].iter().all(|&d| d == s || d < 0);
        if !ok {
            return Err(shape_err(format!(
                "input {:?} has shape {dims:?}, the TOML says [N, 3, {s}, {s}]",
                self.spec.input
            )));
        }
        let output = self
            .session
            .outputs()
            .iter()
            .find(|o| o.name() == self.spec.output)
            .ok_or_else(|| shape_err(format!("no output named {:?}", self.spec.output)))?;
        let classes = output
            .dtype()
            .tensor_shape()
            .and_then(|sh| sh.last().copied())
            .unwrap_or(-1);
        if classes >= 0 && classes as usize != self.labels.len() {
            return Err(shape_err(format!(
                "output has {classes} classes, the label map has {}",
                self.labels.len()
            )));
        }
        Ok(())
    }

    /// The execution providers this session runs on, and those skipped.
    pub fn providers(&self) -> &Providers {
        &self.providers
    }

    pub fn spec(&self) -> &ModelSpec {
        &self.spec
    }

    pub fn labels(&self) -> &LabelMap {
        &self.labels
    }

    /// Floats in one preprocessed image.
    pub fn image_len(&self) -> usize {
        self.spec.tensor_len()
    }

    /// Decodes and preprocesses one JPEG into `out` (see [`Self::image_len`]).
    pub fn preprocess(&self, jpeg: &[u8], out: &mut [f32]) -> Result<(), PreprocessError> {
        jpeg_to_tensor(jpeg, &self.spec, out)
    }

    /// Classifies `n` preprocessed images laid end to end in `batch`.
    pub fn classify_tensors(&mut self, batch: &[f32]) -> Result<Vec<Prediction>, ClassifierError> {
        let s = self.spec.input_size as usize;
        let n = batch.len() / self.image_len();
        if n == 0 {
            return Ok(Vec::new());
        }
        let view = ArrayView4::from_shape((n, 3, s, s), &batch[..n * self.image_len()])
            .map_err(|e| ClassifierError::Run(e.to_string()))?;
        let tensor =
            TensorRef::from_array_view(view).map_err(|e| ClassifierError::Run(e.to_string()))?;
        let input_name = self.spec.input.clone();
        let output_name = self.spec.output.clone();
        let outputs = self
            .session
            .run(ort::inputs![input_name => tensor])
            .map_err(|e| ClassifierError::Run(e.to_string()))?;
        let (shape, logits) = outputs[output_name.as_str()]
            .try_extract_tensor::<f32>()
            .map_err(|e| ClassifierError::Run(e.to_string()))?;
        let classes = shape.last().copied().unwrap_or(0) as usize;
        if classes == 0 || logits.len() != n * classes {
            return Err(ClassifierError::Run(format!(
                "unexpected output shape {shape:?}"
            )));
        }
        Ok(logits.chunks_exact(classes).map(top1).collect())
    }

    /// Decodes, preprocesses (in parallel, on the rayon pool) and classifies
    /// a batch of JPEGs. An image that fails to decode gets its own error;
    /// the rest are still classified.
    pub fn classify_jpegs(
        &mut self,
        jpegs: &[&[u8]],
    ) -> Result<Vec<Result<Prediction, PreprocessError>>, ClassifierError> {
        let mut batch = Prepared::with_buffer(self.take_scratch());
        batch.fill(&self.spec, jpegs);
        self.classify_prepared(batch)
    }

    /// Classifies a batch made by [`Prepared::fill`], one answer per image
    /// in its order.
    pub fn classify_prepared(
        &mut self,
        batch: Prepared,
    ) -> Result<Vec<Result<Prediction, PreprocessError>>, ClassifierError> {
        let Prepared { tensors, slots } = batch;
        let preds = self.classify_tensors(&tensors);
        self.scratch = tensors;
        let mut preds = preds?.into_iter();
        Ok(slots
            .into_iter()
            .map(|s| {
                s.map(|()| {
                    preds.next().unwrap_or(Prediction {
                        class: 0,
                        confidence: 0.0,
                    })
                })
            })
            .collect())
    }

    /// A buffer of an earlier batch for [`Prepared::fill`] to reuse.
    pub fn take_scratch(&mut self) -> Vec<f32> {
        std::mem::take(&mut self.scratch)
    }
}

/// A batch of JPEGs preprocessed into the network's input, ready for
/// [`Classifier::classify_prepared`]. Filling one needs only the
/// [`ModelSpec`], not the session, so `serve` prepares the next batch on
/// another thread while the session runs the current one.
#[derive(Debug, Default)]
pub struct Prepared {
    /// The good images' tensors, end to end, in order.
    tensors: Vec<f32>,
    /// Per image: preprocessed, or why not.
    slots: Vec<Result<(), PreprocessError>>,
}

impl Prepared {
    /// A batch that reuses `buffer`'s allocation.
    pub fn with_buffer(buffer: Vec<f32>) -> Self {
        Self {
            tensors: buffer,
            slots: Vec::new(),
        }
    }

    /// Decodes and preprocesses `jpegs` in parallel on the rayon pool,
    /// replacing what the batch held.
    pub fn fill(&mut self, spec: &ModelSpec, jpegs: &[&[u8]]) {
        use rayon::prelude::*;
        let len = spec.tensor_len();
        let scratch = &mut self.tensors;
        scratch.clear();
        scratch.resize(jpegs.len() * len, 0.0);
        self.slots = scratch
            .par_chunks_mut(len.max(1))
            .zip(jpegs.par_iter())
            .map(|(out, jpeg)| jpeg_to_tensor(jpeg, spec, out))
            .collect();
        // Compact the good tensors to the front, in order.
        let mut good = 0;
        for (i, slot) in self.slots.iter().enumerate() {
            if slot.is_ok() {
                if i != good {
                    scratch.copy_within(i * len..(i + 1) * len, good * len);
                }
                good += 1;
            }
        }
        scratch.truncate(good * len);
    }
}

/// Argmax and its softmax probability.
fn top1(logits: &[f32]) -> Prediction {
    let (class, max) =
        logits
            .iter()
            .copied()
            .enumerate()
            .fold((0, f32::NEG_INFINITY), |best, (i, v)| {
                if v > best.1 { (i, v) } else { best }
            });
    let sum: f32 = logits.iter().map(|v| (v - max).exp()).sum();
    Prediction {
        class: class as u16,
        confidence: 1.0 / sum,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn top1_and_softmax() {
        let p = top1(&[0.0, 2.0, 0.0]);
        assert_eq!(p.class, 1);
        let e2 = 2f32.exp();
        assert!((p.confidence - e2 / (e2 + 2.0)).abs() < 1e-6);
    }
}
