//! Application scenarios: named sets of classes (paper, Section III-C).
//!
//! A UAV watching a Maritime target sees fireboats, wrecks, lifeboats…; the
//! A²-TA analyzer profiles each scenario separately because the DNN's
//! tolerance to compression differs between them. `all` is built in and
//! means every class of the dataset.

use std::collections::BTreeSet;

use serde::Deserialize;

use crate::config::{FieldError, Validate};

/// The name of the built-in scenario that covers every class.
pub const ALL: &str = "all";

#[derive(Clone, Debug, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    pub name: String,
    /// WordNet ids (`n03344393`).
    pub classes: Vec<String>,
}

/// `scenarios.toml`.
#[derive(Clone, Debug, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenarios {
    #[serde(rename = "scenario")]
    pub scenarios: Vec<Scenario>,
}

/// `None` for [`ALL`]; otherwise the classes of the named scenario.
pub type ClassFilter<'a> = Option<&'a [String]>;

impl Scenarios {
    /// The class filter for `name`, or `Err` listing the known names.
    pub fn classes(&self, name: &str) -> Result<ClassFilter<'_>, String> {
        if name == ALL {
            return Ok(None);
        }
        self.scenarios
            .iter()
            .find(|s| s.name == name)
            .map(|s| Some(s.classes.as_slice()))
            .ok_or_else(|| {
                let known: Vec<&str> = self.scenarios.iter().map(|s| s.name.as_str()).collect();
                format!(
                    "unknown scenario {name:?} (known: {}, {ALL})",
                    known.join(", ")
                )
            })
    }
}

impl Validate for Scenarios {
    fn validate(&self) -> Result<(), FieldError> {
        let mut names = BTreeSet::new();
        for (i, s) in self.scenarios.iter().enumerate() {
            if s.name.is_empty() || s.name == ALL {
                return Err(FieldError::new(
                    format!("scenario[{i}].name"),
                    format!("expected a non-empty name other than the built-in {ALL:?}"),
                ));
            }
            if !names.insert(&s.name) {
                return Err(FieldError::new(
                    format!("scenario[{i}].name"),
                    format!("{:?} defined twice", s.name),
                ));
            }
            if s.classes.is_empty() {
                return Err(FieldError::new(
                    format!("scenario[{i}].classes"),
                    "expected at least one wnid",
                ));
            }
            if let Some(c) = s
                .classes
                .iter()
                .find(|c| crate::planning::labels::wnid_of_file_name(c) != Some(c.as_str()))
            {
                return Err(FieldError::new(
                    format!("scenario[{i}].classes"),
                    format!("{c:?} is not a WordNet id like \"n03344393\""),
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::load_toml;
    use std::path::Path;

    #[test]
    fn shipped_scenarios_load() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/scenarios.toml");
        let s: Scenarios = load_toml(&path).unwrap();
        assert_eq!(s.scenarios.len(), 6);
        assert_eq!(s.classes("maritime").unwrap().map(<[String]>::len), Some(5));
        assert_eq!(s.classes("urban").unwrap().map(<[String]>::len), Some(10));
        assert_eq!(s.classes(ALL).unwrap(), None);
        assert!(s.classes("space").unwrap_err().contains("maritime"));
    }

    /// The widened pools (config/scenarios-widened.toml) keep every class of
    /// their paper scenario and hold at least 40 images of the shared
    /// 800-image sample (how those split into folds, 25–64 per fold, is
    /// printed by `evaluate` and kept in docs/figures/eval-wide/a-folds.json).
    #[test]
    fn widened_scenarios_contain_the_papers_and_hold_40_images_of_the_sample() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let paper: Scenarios = load_toml(&root.join("config/scenarios.toml")).unwrap();
        let wide: Scenarios = load_toml(&root.join("config/scenarios-widened.toml")).unwrap();
        assert_eq!(wide.scenarios.len(), paper.scenarios.len());
        let dataset = std::env::var_os("A2UAV_DATASETS")
            .map_or_else(|| root.join("../shared/datasets"), std::path::PathBuf::from)
            .join("imagenet-sample");
        let files: Vec<String> = std::fs::read_dir(&dataset)
            .unwrap_or_else(|e| panic!("{}: {e}", dataset.display()))
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        for p in &paper.scenarios {
            let name = format!("{}-wide", p.name);
            let w = wide.classes(&name).unwrap().unwrap();
            let set: BTreeSet<&String> = w.iter().collect();
            assert_eq!(set.len(), w.len(), "{name}: a class listed twice");
            for c in &p.classes {
                assert!(set.contains(c), "{name} lacks the paper's {c}");
            }
            let images = files
                .iter()
                .filter(|f| {
                    crate::planning::labels::wnid_of_file_name(f)
                        .is_some_and(|id| set.contains(&id.to_string()))
                })
                .count();
            assert!(images >= 40, "{name}: {images} images in the sample");
        }
    }

    #[test]
    fn bad_wnid_is_named() {
        let err = crate::config::parse_toml::<Scenarios>(
            Path::new("s.toml"),
            "[[scenario]]\nname = \"x\"\nclasses = [\"fireboat\"]\n",
        )
        .unwrap_err()
        .to_string();
        assert_eq!(
            err,
            "s.toml: field `scenario[0].classes`: \"fireboat\" is not a WordNet id like \"n03344393\""
        );
    }
}
