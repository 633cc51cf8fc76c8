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

#[test]
fn efficientnet_lite0_top1_on_imagenet_sample() {
    let spec = repo().join("config/models/efficientnet-lite0.toml");
    let mut clf =
        Classifier::load(&spec, 0).unwrap_or_else(|e| panic!("{e}\n(run deploy/setup.sh first)"));
    let mut files: Vec<PathBuf> = std::fs::read_dir(dataset_dir())
        .expect("dataset folder")
        .map(|e| e.expect("dir entry").path())
        .collect();
    files.sort();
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
