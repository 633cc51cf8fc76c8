//! The converted default model is the real EfficientNet-Lite0: on the 800
//! sample ImageNet images its top-1 must be within 2 points of the expected
//! 88.6% (DESIGN.md; measured with Pillow + onnxruntime in Python).
//!
//! Needs `deploy/setup.sh` to have run (model + ONNX Runtime library).

use std::path::{Path, PathBuf};

use a2uav_common::planning::labels::wnid_of_file_name;
use a2uav_edge::classifier::Classifier;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

pub fn dataset_dir() -> PathBuf {
    std::env::var_os("A2UAV_DATASETS")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo().join("../shared/datasets"))
        .join("imagenet-sample")
}

fn lite0() -> Classifier {
    let spec = repo().join("config/models/efficientnet-lite0.toml");
    Classifier::load(&spec, 0).unwrap_or_else(|e| panic!("{e}\n(run deploy/setup.sh first)"))
}

/// The sample's images, sorted.
fn sample_files() -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dataset_dir())
        .expect("dataset folder")
        .map(|e| e.expect("dir entry").path())
        .collect();
    files.sort();
    files
}

#[test]
fn efficientnet_lite0_top1_on_imagenet_sample() {
    let mut clf = lite0();
    let files = sample_files();
    assert!(
        files.len() >= 700,
        "expected the 800-image sample, found {}",
        files.len()
    );
    let (mut correct, mut total) = (0usize, 0usize);
    for chunk in files.chunks(16) {
        let bytes: Vec<Vec<u8>> = chunk
            .iter()
            .map(|p| std::fs::read(p).expect("read image"))
            .collect();
        let refs: Vec<&[u8]> = bytes.iter().map(Vec::as_slice).collect();
        let preds = clf.classify_jpegs(&refs).expect("inference");
        for (path, pred) in chunk.iter().zip(preds) {
            let name = path
                .file_name()
                .and_then(|n| n.to_str())
                .expect("utf-8 name");
            let truth = clf
                .labels()
                .class_of(wnid_of_file_name(name).expect("wnid"))
                .expect("known class");
            let pred = pred.unwrap_or_else(|e| panic!("{name}: {e}"));
            total += 1;
            correct += usize::from(pred.class == truth);
        }
    }
    let top1 = correct as f64 / total as f64;
    eprintln!("top-1 = {top1:.4} ({correct}/{total})");
    assert!(
        (top1 - 0.886).abs() <= 0.02,
        "top-1 {top1:.4} not within 2 points of 0.886"
    );
}

/// The fast preprocessing (scaled DCT decode, SIMD crop-resize) against the
/// previous full decode + triangle resize, on the same 800 images through
/// the same session: top-1 accuracy within 0.5 points, and at least 99 % of
/// the images given the very same class. Prints both figures, the agreement
/// and how many images the DCT scale actually shrank (most sample photos
/// are too small to be scaled: the frame sizes of the `edge_throughput`
/// bench cover that) for docs/benchmarks.md.
#[test]
fn fast_preprocessing_keeps_top1_within_half_a_point() {
    use a2uav_edge::preprocess::{
        decode_for_model, decode_jpeg, jpeg_to_tensor, reference_jpeg_to_tensor,
    };
    let mut clf = lite0();
    let files = sample_files();
    assert!(files.len() >= 700, "expected the 800-image sample");
    let len = clf.image_len();
    let (mut fast_ok, mut ref_ok, mut same, mut total) = (0usize, 0usize, 0usize, 0usize);
    let mut scaled = 0usize;
    for chunk in files.chunks(16) {
        let mut fast = vec![0.0f32; chunk.len() * len];
        let mut reference = vec![0.0f32; chunk.len() * len];
        let mut truths = Vec::new();
        for (i, path) in chunk.iter().enumerate() {
            let bytes = std::fs::read(path).expect("read image");
            let dims = |img: image::RgbImage| img.dimensions();
            scaled += usize::from(
                dims(decode_for_model(&bytes, clf.spec()).expect("decode"))
                    != dims(decode_jpeg(&bytes).expect("decode")),
            );
            let range = i * len..(i + 1) * len;
            jpeg_to_tensor(&bytes, clf.spec(), &mut fast[range.clone()]).expect("fast path");
            reference_jpeg_to_tensor(&bytes, clf.spec(), &mut reference[range])
                .expect("reference path");
            let name = path.file_name().and_then(|n| n.to_str()).expect("name");
            truths.push(
                clf.labels()
                    .class_of(wnid_of_file_name(name).expect("wnid"))
                    .expect("known class"),
            );
        }
        let a = clf.classify_tensors(&fast).expect("inference");
        let b = clf.classify_tensors(&reference).expect("inference");
        for ((a, b), truth) in a.iter().zip(&b).zip(truths) {
            total += 1;
            fast_ok += usize::from(a.class == truth);
            ref_ok += usize::from(b.class == truth);
            same += usize::from(a.class == b.class);
        }
    }
    let pts = |n: usize| 100.0 * n as f64 / total as f64;
    eprintln!(
        "fast top-1 {:.2} %, reference {:.2} %, same class on {same}/{total} images ({:.2} %); \
         {scaled} images decoded at a DCT scale below 8/8",
        pts(fast_ok),
        pts(ref_ok),
        pts(same)
    );
    assert!(
        (pts(fast_ok) - pts(ref_ok)).abs() <= 0.5,
        "fast {:.2} % vs reference {:.2} %: more than 0.5 points apart",
        pts(fast_ok),
        pts(ref_ok)
    );
    // A wrong crop, channel order or scale changes most predictions; a
    // faithful one changes a few borderline images.
    assert!(pts(same) >= 99.0, "only {:.2} % of images agree", pts(same));
}
