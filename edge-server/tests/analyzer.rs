//! A²-TA on the real converted model and the shared ImageNet sample.
//! Uses every 2nd image and levels 1, 50, 100 to stay within CI time.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use a2uav_common::config::load_toml;
use a2uav_common::planning::labels::wnid_of_file_name;
use a2uav_common::planning::qtable::QTable;
use a2uav_common::planning::scenario::Scenarios;
use a2uav_edge::analyzer::{AnalyzeError, AnalyzeOptions, analyze, parse_levels};
use a2uav_edge::classifier::Classifier;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn dataset() -> PathBuf {
    std::env::var_os("A2UAV_DATASETS")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo().join("../shared/datasets"))
        .join("imagenet-sample")
}

fn classifier() -> Classifier {
    Classifier::load(&repo().join("config/models/efficientnet-lite0.toml"), 0)
        .unwrap_or_else(|e| panic!("{e}\n(run deploy/setup.sh first)"))
}

fn scenarios() -> Scenarios {
    load_toml(&repo().join("config/scenarios.toml")).unwrap()
}

/// Top-1 of the original files (no re-encoding) over the same images.
fn original_accuracy(clf: &mut Classifier, every: usize) -> f64 {
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dataset())
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    paths.sort();
    let (mut ok, mut n) = (0, 0);
    for p in paths.iter().step_by(every) {
        let wnid = wnid_of_file_name(p.file_name().unwrap().to_str().unwrap())
            .unwrap()
            .to_owned();
        let bytes = std::fs::read(p).unwrap();
        let pred = clf.classify_jpegs(&[&bytes]).unwrap().remove(0).unwrap();
        ok += usize::from(Some(pred.class) == clf.labels().class_of(&wnid));
        n += 1;
    }
    ok as f64 / n as f64
}

#[test]
fn q_table_on_the_imagenet_sample() {
    let mut clf = classifier();
    let dir = std::env::temp_dir().join(format!("a2uav-analyzer-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let opts = AnalyzeOptions {
        dataset: dataset(),
        scenarios: vec!["all".into(), "maritime".into(), "tools".into()],
        levels: parse_levels("1,50,100").unwrap(),
        batch: 3,
        every: 2,
        cache: Some(dir.join("cache.jsonl")),
    };
    let mut calls = 0;
    let table = analyze(&mut clf, &scenarios(), &opts, &mut |_, _| calls += 1).unwrap();
    assert_eq!(calls, 400);
    let all = table.profile("all").unwrap();
    let [l1, l50, l100] = [&all.levels[0], &all.levels[1], &all.levels[2]];
    assert_eq!(l1.images, 400);
    let orig = original_accuracy(&mut clf, 2);
    eprintln!(
        "originals {orig:.3}; level 1 {:.3}, 50 {:.3}, 100 {:.3}; bytes {:.0} {:.0} {:.0}",
        l1.accuracy, l50.accuracy, l100.accuracy, l1.mean_bytes, l50.mean_bytes, l100.mean_bytes
    );
    assert!(
        (l1.accuracy - orig).abs() <= 0.02,
        "level 1 {} vs originals {orig}",
        l1.accuracy
    );
    assert!(l1.mean_bytes > l50.mean_bytes && l50.mean_bytes > l100.mean_bytes);
    assert!(
        l100.accuracy < l1.accuracy - 0.3,
        "level 100 should be far worse"
    );
    assert!(l1.ci95[0] <= l1.accuracy && l1.accuracy <= l1.ci95[1]);
    assert_eq!(table.profile("maritime").unwrap().classes.len(), 5);

    // JSON round-trips; CSV has the documented header.
    assert_eq!(QTable::from_json(&table.to_json()).unwrap(), table);
    let csv = table.to_csv();
    assert_eq!(
        csv.lines().next(),
        Some("scenario,level,accuracy,mean_bytes,images")
    );
    assert_eq!(csv.lines().count(), 1 + 3 * 3);

    // A second run resumes from the cache and gives the same table.
    let again = analyze(&mut clf, &scenarios(), &opts, &mut |_, _| {}).unwrap();
    assert_eq!(again.scenarios, table.scenarios);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn truncated_image_is_skipped_and_listed() {
    let mut clf = classifier();
    let dir = std::env::temp_dir().join(format!("a2uav-analyzer-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let src = std::fs::read_dir(dataset())
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path();
    let name = src.file_name().unwrap().to_str().unwrap().to_owned();
    std::fs::copy(&src, dir.join(&name)).unwrap();
    let bytes = std::fs::read(&src).unwrap();
    let wnid = wnid_of_file_name(&name).unwrap();
    std::fs::write(
        dir.join(format!("{wnid}_truncated.JPEG")),
        &bytes[..bytes.len() / 4],
    )
    .unwrap();
    let opts = AnalyzeOptions {
        dataset: dir.clone(),
        scenarios: vec!["all".into()],
        levels: parse_levels("1").unwrap(),
        batch: 4,
        every: 1,
        cache: None,
    };
    let t = analyze(&mut clf, &scenarios(), &opts, &mut |_, _| {}).unwrap();
    assert_eq!(t.images.len(), 1);
    assert_eq!(t.skipped.len(), 1);
    assert!(
        t.skipped[0].0.ends_with("_truncated.JPEG"),
        "{:?}",
        t.skipped
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn unknown_class_in_a_scenario_is_named() {
    let mut clf = classifier();
    let s: Scenarios = a2uav_common::config::parse_toml(
        Path::new("s.toml"),
        "[[scenario]]\nname = \"space\"\nclasses = [\"n99999999\"]\n",
    )
    .unwrap();
    let opts = AnalyzeOptions {
        dataset: dataset(),
        scenarios: vec!["space".into()],
        levels: parse_levels("1").unwrap(),
        batch: 4,
        every: 1,
        cache: None,
    };
    let err = analyze(&mut clf, &s, &opts, &mut |_, _| {}).unwrap_err();
    assert!(matches!(err, AnalyzeError::UnknownClass { .. }));
    assert_eq!(
        err.to_string(),
        "scenario \"space\": class n99999999 is not known to the model's label map"
    );
}

#[test]
fn model_whose_input_disagrees_with_its_toml_is_refused_before_running() {
    let dir = std::env::temp_dir().join(format!("a2uav-model-shape-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let text = std::fs::read_to_string(repo().join("config/models/efficientnet-lite0.toml"))
        .unwrap()
        .replace("input_size = 224", "input_size = 300")
        .replace("resize_shorter = 256", "resize_shorter = 342");
    let spec = dir.join("wrong-size.toml");
    std::fs::write(&spec, text).unwrap();
    let err = Classifier::load(&spec, 1).unwrap_err().to_string();
    assert!(
        err.contains("wrong-size.toml") && err.contains("[N, 3, 300, 300]"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The shipped model TOML with `execution_providers = LIST` in `dir`.
/// Whether this run loads the oldest supported library (`.ci/run` sets
/// `ORT_DYLIB_PATH` to `A2UAV_ORT_OLDEST` for its `ort-api-17` pass).
fn oldest_library() -> bool {
    let (Some(lib), Some(oldest)) = (
        std::env::var_os("ORT_DYLIB_PATH"),
        std::env::var_os("A2UAV_ORT_OLDEST"),
    ) else {
        return false;
    };
    lib == oldest
}

fn with_providers(dir: &std::path::Path, name: &str, list: &str) -> PathBuf {
    let shipped =
        std::fs::read_to_string(repo().join("config/models/efficientnet-lite0.toml")).unwrap();
    assert!(shipped.contains("\nexecution_providers = [\"cpu\"]\n"));
    let text = shipped.replace(
        "\nexecution_providers = [\"cpu\"]\n",
        &format!("\nexecution_providers = {list}\n"),
    );
    let spec = dir.join(name);
    std::fs::write(&spec, text).unwrap();
    spec
}

#[test]
fn an_unknown_or_repeated_execution_provider_is_refused_with_the_choices() {
    let dir = std::env::temp_dir().join(format!("a2uav-model-ep-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let spec = with_providers(&dir, "tpu.toml", r#"["cuda", "tpu"]"#);
    let err = Classifier::load(&spec, 1).unwrap_err().to_string();
    assert!(err.contains("tpu.toml"), "{err}");
    assert!(
        err.contains("unknown variant `tpu`, expected one of `tensorrt`, `cuda`, `openvino`, `xnnpack`, `cpu`"),
        "{err}"
    );
    let spec = with_providers(&dir, "twice.toml", r#"["cuda", "cuda", "cpu"]"#);
    let err = Classifier::load(&spec, 1).unwrap_err().to_string();
    assert!(
        err.contains("twice.toml")
            && err.contains("`execution_providers[1]`: \"cuda\" is listed twice"),
        "{err}"
    );
    // Whatever follows `cpu` would never get a node.
    let spec = with_providers(&dir, "cpu-first.toml", r#"["cpu", "cuda"]"#);
    let err = Classifier::load(&spec, 1).unwrap_err().to_string();
    assert!(
        err.contains("cpu-first.toml")
            && err.contains("`execution_providers[0]`: \"cpu\" must come last"),
        "{err}"
    );
    let spec = with_providers(&dir, "none.toml", "[]");
    let err = Classifier::load(&spec, 1).unwrap_err().to_string();
    assert!(
        err.contains("`execution_providers`: expected at least one of"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_provider_the_library_lacks_is_skipped_and_the_answers_do_not_change() {
    // The CPU-only PyPI library of deploy/setup.sh has neither TensorRT nor CUDA.
    let dir = std::env::temp_dir().join(format!("a2uav-model-fallback-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let spec = with_providers(&dir, "gpu-first.toml", r#"["tensorrt", "cuda", "cpu"]"#);
    let mut gpu_first = Classifier::load(&spec, 1).unwrap();
    let p = gpu_first.providers().clone();
    assert_eq!(p.used, vec![a2uav_edge::model::Provider::Cpu], "{p:?}");
    let skipped: Vec<_> = p.skipped.iter().map(|(k, _)| *k).collect();
    assert_eq!(
        skipped,
        vec![
            a2uav_edge::model::Provider::Tensorrt,
            a2uav_edge::model::Provider::Cuda
        ]
    );
    // The PyPI 1.32 library does not list them; the 1.17 one CI also runs
    // (built with `ort-api-17`) lists them but cannot load their plugins.
    for (_, why) in &p.skipped {
        if oldest_library() {
            assert!(
                why.starts_with("does not register")
                    && why.contains("cannot open shared object file"),
                "{p:?}"
            );
        } else {
            assert!(why.starts_with("not in the ONNX Runtime library"), "{p:?}");
        }
    }
    let mut cpu = classifier();
    assert_eq!(cpu.providers().used, vec![a2uav_edge::model::Provider::Cpu]);
    assert!(cpu.providers().skipped.is_empty());
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dataset())
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    paths.sort();
    for p in paths.iter().step_by(100) {
        let bytes = std::fs::read(p).unwrap();
        let a = gpu_first
            .classify_jpegs(&[&bytes])
            .unwrap()
            .remove(0)
            .unwrap();
        let b = cpu.classify_jpegs(&[&bytes]).unwrap().remove(0).unwrap();
        assert_eq!(a.class, b.class, "{}", p.display());
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn validate_says_which_providers_run_and_which_were_skipped() {
    let dir = std::env::temp_dir().join(format!("a2uav-model-validate-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let spec = with_providers(&dir, "gpu-first.toml", r#"["tensorrt", "cuda", "cpu"]"#);
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_a2uav-edge"))
        .args(["validate", "--deadline-ms", "500", "--model"])
        .arg(&spec)
        .output()
        .unwrap();
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    assert!(out.status.success(), "{stdout}{stderr}");
    assert!(
        stdout.contains("(1000 classes, input 224) on cpu, Δ = 500 ms"),
        "{stdout}"
    );
    for p in ["tensorrt", "cuda"] {
        let why = if oldest_library() {
            "does not register"
        } else {
            "not in the ONNX Runtime library"
        };
        assert!(
            stdout.contains(&format!("execution provider {p} skipped: {why}")),
            "{stdout}"
        );
        assert!(
            stderr.contains(&format!(
                "execution provider skipped; trying the next provider=\"{p}\""
            )),
            "{stderr}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
