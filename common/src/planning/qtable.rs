//! The A²-TA table Q(s, l): for scenario s and compression level l, the
//! DNN's mean top-1 accuracy and the mean JPEG size (paper, Section III-C).
//!
//! The analyzer writes it; every planner reads it. Per-image predictions are
//! kept beside the aggregates because the evaluation samples tasks image by
//! image and needs each one's correctness at its assigned level.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::planning::level::CompressionLevel;

/// The format version of the JSON file.
pub const QTABLE_VERSION: u32 = 1;

/// One (scenario, level) cell.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QEntry {
    pub level: CompressionLevel,
    /// Mean top-1 accuracy, 0..1.
    pub accuracy: f64,
    /// 95% Wilson score interval of `accuracy`.
    pub ci95: [f64; 2],
    /// Mean JPEG size in bytes.
    pub mean_bytes: f64,
    pub images: usize,
    /// Accuracy per class (wnid).
    pub per_class: BTreeMap<String, f64>,
}

/// Q(s, ·) for one scenario, ordered by level.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioProfile {
    pub classes: Vec<String>,
    pub levels: Vec<QEntry>,
}

/// One image's answers at every analysed level.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImageRecord {
    pub file: String,
    pub wnid: String,
    /// Predicted class index per level (same order as [`QTable::levels`]).
    pub predicted: Vec<u16>,
    pub truth: u16,
    /// JPEG bytes per level.
    pub bytes: Vec<u32>,
}

/// The whole table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QTable {
    pub version: u32,
    pub model: String,
    pub dataset: String,
    pub levels: Vec<CompressionLevel>,
    pub scenarios: BTreeMap<String, ScenarioProfile>,
    pub images: Vec<ImageRecord>,
    /// Images that could not be used, with the reason.
    pub skipped: Vec<(String, String)>,
}

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum QTableError {
    #[error("Q table version {found} is not supported (this build reads {QTABLE_VERSION})")]
    Version { found: u32 },
    #[error("scenario {0:?} is not in the Q table")]
    UnknownScenario(String),
    #[error("{0}")]
    Json(String),
}

impl QTable {
    pub fn from_json(text: &str) -> Result<Self, QTableError> {
        #[derive(Deserialize)]
        struct Probe {
            version: u32,
        }
        let probe: Probe =
            serde_json::from_str(text).map_err(|e| QTableError::Json(e.to_string()))?;
        if probe.version != QTABLE_VERSION {
            return Err(QTableError::Version {
                found: probe.version,
            });
        }
        serde_json::from_str(text).map_err(|e| QTableError::Json(e.to_string()))
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).unwrap_or_default()
    }

    pub fn profile(&self, scenario: &str) -> Result<&ScenarioProfile, QTableError> {
        self.scenarios
            .get(scenario)
            .ok_or_else(|| QTableError::UnknownScenario(scenario.to_owned()))
    }

    /// The best-quality (lowest) level whose mean size × `fps` fits in
    /// `bytes_per_s`, i.e. the highest accuracy a link of that rate carries.
    pub fn best_level_within(
        &self,
        scenario: &str,
        bytes_per_s: f64,
        fps: f64,
    ) -> Result<Option<&QEntry>, QTableError> {
        Ok(self
            .profile(scenario)?
            .levels
            .iter()
            .find(|e| e.mean_bytes * fps <= bytes_per_s))
    }

    /// `scenario,level,accuracy,mean_bytes,images`, one row per cell.
    pub fn to_csv(&self) -> String {
        let mut s = String::from("scenario,level,accuracy,mean_bytes,images\n");
        for (name, p) in &self.scenarios {
            for e in &p.levels {
                s += &format!(
                    "{name},{},{:.6},{:.1},{}\n",
                    e.level, e.accuracy, e.mean_bytes, e.images
                );
            }
        }
        s
    }
}

impl QTable {
    /// A smooth synthetic table over every level, for tests and benchmarks
    /// that need no dataset: for each `(scenario, k)`, accuracy falls
    /// linearly as 0.9 − k·l/100 and the size quadratically from 155 kB to
    /// 5 kB.
    pub fn synthetic(scenarios: &[(&str, f64)]) -> Self {
        let profile = |k: f64| ScenarioProfile {
            classes: vec![],
            levels: CompressionLevel::all()
                .map(|l| {
                    let x = f64::from(l.get()) / 100.0;
                    QEntry {
                        level: l,
                        accuracy: (0.9 - k * x).max(0.0),
                        ci95: [0.0, 1.0],
                        mean_bytes: 150_000.0 * (1.0 - x).powi(2) + 5_000.0,
                        images: 5,
                        per_class: BTreeMap::new(),
                    }
                })
                .collect(),
        };
        Self {
            version: QTABLE_VERSION,
            model: "synthetic".into(),
            dataset: "none".into(),
            levels: CompressionLevel::all().collect(),
            scenarios: scenarios
                .iter()
                .map(|(n, k)| ((*n).to_owned(), profile(*k)))
                .collect(),
            images: vec![],
            skipped: vec![],
        }
    }
}

/// 95% Wilson score interval for `k` successes in `n` trials.
pub fn wilson95(k: usize, n: usize) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let z = 1.959_963_984_540_054_f64;
    let n = n as f64;
    let p = k as f64 / n;
    let denom = 1.0 + z * z / n;
    let centre = (p + z * z / (2.0 * n)) / denom;
    let half = z * ((p * (1.0 - p) / n) + z * z / (4.0 * n * n)).sqrt() / denom;
    [(centre - half).max(0.0), (centre + half).min(1.0)]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_known_values() {
        // 5/10: the textbook interval is [0.2366, 0.7634].
        let [lo, hi] = wilson95(5, 10);
        assert!(
            (lo - 0.2366).abs() < 1e-3 && (hi - 0.7634).abs() < 1e-3,
            "{lo} {hi}"
        );
        // 0/5 and 5/5 stay inside [0, 1] and are not degenerate.
        let [lo, hi] = wilson95(0, 5);
        assert_eq!(lo, 0.0);
        assert!((hi - 0.4345).abs() < 1e-3, "{hi}");
        let [lo, hi] = wilson95(5, 5);
        assert!(
            (lo - 0.5655).abs() < 1e-3 && (hi - 1.0).abs() < 1e-12,
            "{lo} {hi}"
        );
        assert_eq!(wilson95(0, 0), [0.0, 1.0]);
    }

    fn table() -> QTable {
        let entry = |l: u32, acc: f64, bytes: f64| QEntry {
            level: CompressionLevel::new(l).unwrap(),
            accuracy: acc,
            ci95: [0.0, 1.0],
            mean_bytes: bytes,
            images: 5,
            per_class: BTreeMap::new(),
        };
        QTable {
            version: QTABLE_VERSION,
            model: "m".into(),
            dataset: "d".into(),
            levels: vec![
                CompressionLevel::new(1).unwrap(),
                CompressionLevel::new(50).unwrap(),
            ],
            scenarios: BTreeMap::from([(
                "maritime".into(),
                ScenarioProfile {
                    classes: vec!["n03344393".into()],
                    levels: vec![entry(1, 0.9, 100_000.0), entry(50, 0.8, 10_000.0)],
                },
            )]),
            images: vec![],
            skipped: vec![],
        }
    }

    #[test]
    fn json_round_trip_and_version_check() {
        let t = table();
        assert_eq!(QTable::from_json(&t.to_json()), Ok(t.clone()));
        let bumped = t.to_json().replacen("\"version\": 1", "\"version\": 9", 1);
        assert_eq!(
            QTable::from_json(&bumped),
            Err(QTableError::Version { found: 9 })
        );
    }

    #[test]
    fn best_level_that_fits() {
        let t = table();
        // 24 fps × 100 kB = 2.4 MB/s: level 1 fits in 3 MB/s, only level 50 in 1 MB/s.
        assert_eq!(
            t.best_level_within("maritime", 3e6, 24.0)
                .unwrap()
                .unwrap()
                .level
                .get(),
            1
        );
        assert_eq!(
            t.best_level_within("maritime", 1e6, 24.0)
                .unwrap()
                .unwrap()
                .level
                .get(),
            50
        );
        assert!(
            t.best_level_within("maritime", 1e3, 24.0)
                .unwrap()
                .is_none()
        );
        assert!(t.best_level_within("tools", 1e6, 24.0).is_err());
    }

    #[test]
    fn csv_header_and_rows() {
        let csv = table().to_csv();
        let mut lines = csv.lines();
        assert_eq!(
            lines.next(),
            Some("scenario,level,accuracy,mean_bytes,images")
        );
        assert_eq!(lines.next(), Some("maritime,1,0.900000,100000.0,5"));
        assert_eq!(lines.count(), 1);
    }
}
