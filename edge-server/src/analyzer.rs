//! A²-TA, the task analyzer (paper, Section III-C and Fig. 3).
//!
//! For every dataset image and every compression level l: re-encode the
//! original (at its own resolution: that is what a UAV transmits) as JPEG at
//! quality 101 − l with libjpeg-turbo, decode it, preprocess, classify.
//! Aggregated per scenario this gives Q(s, l) = (mean top-1, mean bytes),
//! with per-class accuracy and a 95% Wilson interval, since a scenario may
//! have only a handful of images.
//!
//! Encode/decode/preprocess run in parallel (rayon) and feed batched
//! inference; each finished image is appended to a cache file so an
//! interrupted run resumes where it stopped. [`aggregate`] is the pure part.

use std::collections::{BTreeMap, BTreeSet};
use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};

use a2uav_common::CompressionLevel;
use a2uav_common::planning::labels::{LabelMap, wnid_of_file_name};
use a2uav_common::planning::qtable::{
    ImageRecord, QEntry, QTABLE_VERSION, QTable, ScenarioProfile, wilson95,
};
use a2uav_common::planning::scenario::{ALL, Scenarios};
use image::RgbImage;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::classifier::{Classifier, ClassifierError};
use crate::model::ModelSpec;
use crate::preprocess::{PREPROCESSING, decode_jpeg, jpeg_to_tensor};

#[derive(Debug, Error)]
pub enum AnalyzeError {
    #[error("{0}: cannot list dataset folder: {1}")]
    Dataset(PathBuf, std::io::Error),
    #[error("scenario {scenario:?}: class {wnid} is not known to the model's label map")]
    UnknownClass { scenario: String, wnid: String },
    #[error("{0}")]
    UnknownScenario(String),
    #[error("no usable images in {0}")]
    NoImages(PathBuf),
    #[error("cache {0}: {1}")]
    Cache(PathBuf, std::io::Error),
    #[error(transparent)]
    Classifier(#[from] ClassifierError),
}

/// What to analyse.
#[derive(Debug, Clone)]
pub struct AnalyzeOptions {
    pub dataset: PathBuf,
    /// Scenario names to profile (`all` included or not).
    pub scenarios: Vec<String>,
    pub levels: Vec<CompressionLevel>,
    /// Images per inference batch.
    pub batch: usize,
    /// Use every k-th image (1 = all), for quick looks.
    pub every: usize,
    /// Per-image cache (JSON lines); resumed from when present.
    pub cache: Option<PathBuf>,
}

/// One cache line. A line is reused only for the same model, levels and
/// preprocessing ([`PREPROCESSING`]); lines of an older program, which lack
/// the field, are measured again.
#[derive(Serialize, Deserialize)]
struct CacheLine {
    model: String,
    levels: Vec<CompressionLevel>,
    preprocessing: String,
    record: ImageRecord,
}

/// Parses `1..100`, `1-100`, `1,50,100` or a mix (`1..10,50`).
pub fn parse_levels(s: &str) -> Result<Vec<CompressionLevel>, String> {
    let mut out = BTreeSet::new();
    for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let (a, b) = match part.split_once("..").or_else(|| part.split_once('-')) {
            Some((a, b)) => (a.trim(), b.trim().trim_start_matches('=')),
            None => (part, part),
        };
        let num = |x: &str| {
            x.parse::<u32>()
                .map_err(|_| format!("{part:?}: expected a level 1..=100"))
        };
        let (a, b) = (num(a)?, num(b)?);
        if a > b {
            return Err(format!("{part:?}: empty range"));
        }
        for l in a..=b {
            out.insert(CompressionLevel::new(l).map_err(|e| e.to_string())?);
        }
    }
    if out.is_empty() {
        return Err("no levels given".into());
    }
    Ok(out.into_iter().collect())
}

/// A dataset image: path, wnid, class index.
type DatasetImage = (PathBuf, String, u16);
/// Requested scenario → its classes (`None` = every class).
type Wanted = BTreeMap<String, Option<Vec<String>>>;

/// The images of the dataset that any requested scenario needs, sorted.
fn select_images(
    opts: &AnalyzeOptions,
    scenarios: &Scenarios,
    labels: &LabelMap,
) -> Result<(Vec<DatasetImage>, Wanted), AnalyzeError> {
    let mut wanted: Wanted = BTreeMap::new();
    for name in &opts.scenarios {
        let classes = scenarios
            .classes(name)
            .map_err(AnalyzeError::UnknownScenario)?;
        if let Some(cs) = classes {
            if let Some(wnid) = cs.iter().find(|c| labels.class_of(c).is_none()) {
                return Err(AnalyzeError::UnknownClass {
                    scenario: name.clone(),
                    wnid: wnid.clone(),
                });
            }
        }
        wanted.insert(name.clone(), classes.map(<[String]>::to_vec));
    }
    let need_all = wanted.values().any(Option::is_none);
    let needed: BTreeSet<&String> = wanted.values().flatten().flatten().collect();
    let mut paths: Vec<PathBuf> = std::fs::read_dir(&opts.dataset)
        .map_err(|e| AnalyzeError::Dataset(opts.dataset.clone(), e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    paths.sort();
    let images: Vec<DatasetImage> = paths
        .into_iter()
        .filter_map(|p| {
            let wnid = wnid_of_file_name(p.file_name()?.to_str()?)?.to_owned();
            let class = labels.class_of(&wnid)?;
            (need_all || needed.contains(&wnid)).then_some((p, wnid, class))
        })
        .step_by(opts.every.max(1))
        .collect();
    Ok((images, wanted))
}

/// Encodes `img` at every level, decodes and preprocesses each, in parallel.
fn prepare(
    img: &RgbImage,
    levels: &[CompressionLevel],
    spec: &ModelSpec,
) -> Result<(Vec<u32>, Vec<f32>), String> {
    let len = spec.tensor_len();
    let per_level: Vec<Result<(u32, Vec<f32>), String>> = levels
        .par_iter()
        .map_init(
            || turbojpeg::Compressor::new().map_err(|e| e.to_string()),
            |comp, level| {
                let comp = comp.as_mut().map_err(|e| e.clone())?;
                comp.set_quality(i32::from(level.jpeg_quality()));
                comp.set_subsamp(turbojpeg::Subsamp::Sub2x2);
                let (w, h) = img.dimensions();
                let jpeg = comp
                    .compress_to_vec(turbojpeg::Image {
                        pixels: img.as_raw().as_slice(),
                        width: w as usize,
                        pitch: w as usize * 3,
                        height: h as usize,
                        format: turbojpeg::PixelFormat::RGB,
                    })
                    .map_err(|e| e.to_string())?;
                let mut t = vec![0.0f32; len];
                jpeg_to_tensor(&jpeg, spec, &mut t).map_err(|e| e.to_string())?;
                Ok((jpeg.len() as u32, t))
            },
        )
        .collect();
    let mut bytes = Vec::with_capacity(levels.len());
    let mut tensors = Vec::with_capacity(levels.len() * len);
    for r in per_level {
        let (b, t) = r?;
        bytes.push(b);
        tensors.extend_from_slice(&t);
    }
    Ok((bytes, tensors))
}

fn load_cache(
    path: &Path,
    model: &str,
    levels: &[CompressionLevel],
) -> BTreeMap<String, ImageRecord> {
    let Ok(f) = std::fs::File::open(path) else {
        return BTreeMap::new();
    };
    std::io::BufReader::new(f)
        .lines()
        .map_while(Result::ok)
        .filter_map(|l| serde_json::from_str::<CacheLine>(&l).ok())
        .filter(|c| c.model == model && c.levels == levels && c.preprocessing == PREPROCESSING)
        .map(|c| (c.record.file.clone(), c.record))
        .collect()
}

/// Runs A²-TA. `progress(done, total)` is called after each image.
pub fn analyze(
    clf: &mut Classifier,
    scenarios: &Scenarios,
    opts: &AnalyzeOptions,
    progress: &mut dyn FnMut(u64, u64),
) -> Result<QTable, AnalyzeError> {
    let model = clf.spec().name.clone();
    let labels = clf.labels().clone();
    let (images, wanted) = select_images(opts, scenarios, &labels)?;
    if images.is_empty() {
        return Err(AnalyzeError::NoImages(opts.dataset.clone()));
    }
    let cached = opts
        .cache
        .as_deref()
        .map(|p| load_cache(p, &model, &opts.levels))
        .unwrap_or_default();
    let mut cache_out = match &opts.cache {
        Some(p) => Some(
            std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(p)
                .map_err(|e| AnalyzeError::Cache(p.clone(), e))?,
        ),
        None => None,
    };
    let total = images.len() as u64;
    let mut records = Vec::with_capacity(images.len());
    let mut skipped = Vec::new();
    let len = clf.image_len();
    let spec = clf.spec().clone();
    let file_of = |path: &Path| {
        path.file_name()
            .and_then(|n| n.to_str())
            .unwrap_or_default()
            .to_owned()
    };
    // Two stages that hand over one image at a time (a rendezvous): a
    // coding thread reads the next image and encodes, decodes and
    // preprocesses it at every level (on the rayon pool) while this thread
    // runs the session on the current one.
    std::thread::scope(|scope| -> Result<(), AnalyzeError> {
        let (coded_tx, coded) = std::sync::mpsc::sync_channel(0);
        let (todo, levels, spec) = (
            images
                .iter()
                .filter(|(p, _, _)| !cached.contains_key(&file_of(p.as_path())))
                .map(|(p, _, _)| p)
                .collect::<Vec<_>>(),
            &opts.levels,
            &spec,
        );
        scope.spawn(move || {
            for path in todo {
                let prepared = std::fs::read(path)
                    .map_err(|e| e.to_string())
                    .and_then(|b| decode_jpeg(&b).map_err(|e| e.to_string()))
                    .and_then(|img| prepare(&img, levels, spec));
                if coded_tx.send(prepared).is_err() {
                    return;
                }
            }
        });
        for (done, (path, wnid, class)) in images.iter().enumerate() {
            let file = file_of(path.as_path());
            if let Some(r) = cached.get(&file) {
                records.push(r.clone());
                progress(done as u64 + 1, total);
                continue;
            }
            let prepared = coded
                .recv()
                .unwrap_or_else(|_| Err("the coding thread stopped".into()));
            let (bytes, tensors) = match prepared {
                Ok(p) => p,
                Err(why) => {
                    skipped.push((path.display().to_string(), why));
                    progress(done as u64 + 1, total);
                    continue;
                }
            };
            let mut predicted = Vec::with_capacity(opts.levels.len());
            for chunk in tensors.chunks(opts.batch.max(1) * len) {
                predicted.extend(clf.classify_tensors(chunk)?.into_iter().map(|p| p.class));
            }
            let record = ImageRecord {
                file,
                wnid: wnid.clone(),
                predicted,
                truth: *class,
                bytes,
            };
            if let (Some(f), Some(p)) = (cache_out.as_mut(), opts.cache.as_ref()) {
                let line = serde_json::to_string(&CacheLine {
                    model: model.clone(),
                    levels: opts.levels.clone(),
                    preprocessing: PREPROCESSING.to_owned(),
                    record: record.clone(),
                })
                .unwrap_or_default();
                writeln!(f, "{line}").map_err(|e| AnalyzeError::Cache(p.clone(), e))?;
            }
            records.push(record);
            progress(done as u64 + 1, total);
        }
        Ok(())
    })?;
    let mut scenario_profiles = BTreeMap::new();
    for (name, classes) in &wanted {
        scenario_profiles.insert(
            name.clone(),
            aggregate(&records, &opts.levels, classes.as_deref()),
        );
    }
    Ok(QTable {
        version: QTABLE_VERSION,
        model,
        dataset: opts.dataset.display().to_string(),
        levels: opts.levels.clone(),
        scenarios: scenario_profiles,
        images: records,
        skipped,
    })
}

/// Q(s, ·) from per-image records: the images of `classes` (all for `None`).
pub fn aggregate(
    records: &[ImageRecord],
    levels: &[CompressionLevel],
    classes: Option<&[String]>,
) -> ScenarioProfile {
    let mine: Vec<&ImageRecord> = records
        .iter()
        .filter(|r| classes.is_none_or(|c| c.contains(&r.wnid)))
        .collect();
    let class_list: Vec<String> = match classes {
        Some(c) => c.to_vec(),
        None => mine
            .iter()
            .map(|r| r.wnid.clone())
            .collect::<BTreeSet<_>>()
            .into_iter()
            .collect(),
    };
    let entries = levels
        .iter()
        .enumerate()
        .map(|(i, &level)| {
            let n = mine.len();
            let correct = mine.iter().filter(|r| r.predicted[i] == r.truth).count();
            let bytes: f64 = mine.iter().map(|r| f64::from(r.bytes[i])).sum();
            let mut per_class: BTreeMap<String, (usize, usize)> = BTreeMap::new();
            for r in &mine {
                let e = per_class.entry(r.wnid.clone()).or_default();
                e.0 += usize::from(r.predicted[i] == r.truth);
                e.1 += 1;
            }
            QEntry {
                level,
                accuracy: if n == 0 {
                    0.0
                } else {
                    correct as f64 / n as f64
                },
                ci95: wilson95(correct, n),
                mean_bytes: if n == 0 { 0.0 } else { bytes / n as f64 },
                images: n,
                per_class: per_class
                    .into_iter()
                    .map(|(k, (c, n))| (k, c as f64 / n as f64))
                    .collect(),
            }
        })
        .collect();
    ScenarioProfile {
        classes: class_list,
        levels: entries,
    }
}

/// The default scenario list: every scenario of the file, then `all`.
pub fn default_scenarios(s: &Scenarios) -> Vec<String> {
    s.scenarios
        .iter()
        .map(|s| s.name.clone())
        .chain([ALL.to_string()])
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cache_serves_only_lines_of_the_same_model_levels_and_preprocessing() {
        let dir = std::env::temp_dir().join(format!("a2uav-qcache-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("cache.jsonl");
        let levels = parse_levels("1,50").unwrap();
        let line = |file: &str, model: &str, pre: Option<&str>| {
            let mut v = serde_json::json!({
                "model": model,
                "levels": levels,
                "record": {"file": file, "wnid": "n1", "predicted": [1, 2], "truth": 1, "bytes": [10, 5]},
            });
            if let Some(p) = pre {
                v["preprocessing"] = p.into();
            }
            v.to_string()
        };
        let text = [
            line("kept.JPEG", "m", Some(PREPROCESSING)),
            line("old-pixels.JPEG", "m", Some("full decode + triangle")),
            line("no-field.JPEG", "m", None),
            line("other-model.JPEG", "m2", Some(PREPROCESSING)),
        ]
        .join("\n");
        std::fs::write(&path, text).unwrap();
        let got = load_cache(&path, "m", &levels);
        assert_eq!(got.keys().collect::<Vec<_>>(), ["kept.JPEG"]);
        assert!(load_cache(&path, "m", &parse_levels("1").unwrap()).is_empty());
        let _ = std::fs::remove_dir_all(&dir);
    }

    fn rec(wnid: &str, truth: u16, predicted: &[u16], bytes: &[u32]) -> ImageRecord {
        ImageRecord {
            file: format!("{wnid}_x.JPEG"),
            wnid: wnid.into(),
            predicted: predicted.to_vec(),
            truth,
            bytes: bytes.to_vec(),
        }
    }

    #[test]
    fn aggregates_accuracy_bytes_and_classes() {
        let levels = parse_levels("1,100").unwrap();
        let records = vec![
            rec("n00000001", 1, &[1, 1], &[1000, 100]),
            rec("n00000002", 2, &[2, 7], &[3000, 300]),
            rec("n00000003", 3, &[9, 9], &[2000, 200]),
        ];
        let all = aggregate(&records, &levels, None);
        assert_eq!(all.levels[0].images, 3);
        assert!((all.levels[0].accuracy - 2.0 / 3.0).abs() < 1e-12);
        assert!((all.levels[1].accuracy - 1.0 / 3.0).abs() < 1e-12);
        assert!((all.levels[0].mean_bytes - 2000.0).abs() < 1e-9);
        assert_eq!(all.levels[1].per_class["n00000002"], 0.0);
        assert_eq!(all.levels[0].ci95, wilson95(2, 3));
        let sub = aggregate(
            &records,
            &levels,
            Some(&["n00000001".to_string(), "n00000002".to_string()]),
        );
        assert_eq!(sub.levels[0].images, 2);
        assert_eq!(sub.levels[0].accuracy, 1.0);
        assert_eq!(sub.levels[1].accuracy, 0.5);
    }

    #[test]
    fn level_lists() {
        let l = |s| parse_levels(s).map(|v| v.iter().map(|l| l.get()).collect::<Vec<_>>());
        assert_eq!(l("1,50,100"), Ok(vec![1, 50, 100]));
        assert_eq!(l("1..3,2,10-11"), Ok(vec![1, 2, 3, 10, 11]));
        assert_eq!(l("1..=2"), Ok(vec![1, 2]));
        assert_eq!(parse_levels("1..100").unwrap().len(), 100);
        assert!(l("0..5").is_err());
        assert!(l("5..1").is_err());
        assert!(l("x").is_err());
    }
}
