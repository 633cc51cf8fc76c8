//! ImageNet class labels.
//!
//! Classifiers trained on ImageNet-1k emit logits in the order of the sorted
//! list of the 1000 WordNet ids (wnids); a dataset image's label is the wnid
//! at the start of its file name (`n03344393_fireboat.JPEG`). A [`LabelMap`]
//! turns one into the other.

use std::collections::HashMap;

use thiserror::Error;

/// Class index ↔ wnid ↔ human name.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LabelMap {
    wnids: Vec<String>,
    names: Vec<String>,
    index: HashMap<String, u16>,
}

#[derive(Debug, Error, PartialEq, Eq)]
pub enum LabelError {
    #[error("line {line}: expected `index<TAB>wnid<TAB>name`, got {text:?}")]
    BadLine { line: usize, text: String },
    #[error("line {line}: index {found} out of order (expected {expected})")]
    OutOfOrder {
        line: usize,
        found: usize,
        expected: usize,
    },
    #[error("wnid {0} listed twice")]
    Duplicate(String),
    #[error("no classes listed")]
    Empty,
}

impl LabelMap {
    /// Parses a TSV of `index  wnid  name` rows (a header row starting with
    /// `index` is skipped). Indices must run 0, 1, 2, … in order.
    pub fn from_tsv(text: &str) -> Result<Self, LabelError> {
        let mut wnids = Vec::new();
        let mut names = Vec::new();
        let mut index = HashMap::new();
        for (i, line) in text.lines().enumerate() {
            let line_no = i + 1;
            if line.trim().is_empty() || (i == 0 && line.starts_with("index")) {
                continue;
            }
            let mut cols = line.splitn(3, '\t');
            let (Some(idx), Some(wnid), name) = (cols.next(), cols.next(), cols.next()) else {
                return Err(LabelError::BadLine {
                    line: line_no,
                    text: line.to_owned(),
                });
            };
            let idx: usize = idx.trim().parse().map_err(|_| LabelError::BadLine {
                line: line_no,
                text: line.to_owned(),
            })?;
            if idx != wnids.len() {
                return Err(LabelError::OutOfOrder {
                    line: line_no,
                    found: idx,
                    expected: wnids.len(),
                });
            }
            let wnid = wnid.trim().to_owned();
            let class = u16::try_from(idx).map_err(|_| LabelError::BadLine {
                line: line_no,
                text: line.to_owned(),
            })?;
            if index.insert(wnid.clone(), class).is_some() {
                return Err(LabelError::Duplicate(wnid));
            }
            wnids.push(wnid);
            names.push(name.unwrap_or("").trim().to_owned());
        }
        if wnids.is_empty() {
            return Err(LabelError::Empty);
        }
        Ok(Self {
            wnids,
            names,
            index,
        })
    }

    pub fn len(&self) -> usize {
        self.wnids.len()
    }

    pub fn is_empty(&self) -> bool {
        self.wnids.is_empty()
    }

    /// The class index of `wnid`, if the model knows it.
    pub fn class_of(&self, wnid: &str) -> Option<u16> {
        self.index.get(wnid).copied()
    }

    pub fn wnid(&self, class: u16) -> Option<&str> {
        self.wnids.get(usize::from(class)).map(String::as_str)
    }

    pub fn name(&self, class: u16) -> Option<&str> {
        self.names.get(usize::from(class)).map(String::as_str)
    }
}

/// The wnid at the start of an ImageNet-style file name, if it has one
/// (`n03344393_fireboat.JPEG` → `n03344393`).
pub fn wnid_of_file_name(file_name: &str) -> Option<&str> {
    let stem = file_name.split(['_', '.']).next()?;
    let digits = stem.strip_prefix('n')?;
    (digits.len() == 8 && digits.bytes().all(|b| b.is_ascii_digit())).then_some(stem)
}

#[cfg(test)]
mod tests {
    use super::*;

    const TSV: &str = "index\twnid\tname\n0\tn01440764\ttench\n1\tn01443537\tgoldfish\n";

    #[test]
    fn parses_and_maps() {
        let m = LabelMap::from_tsv(TSV).unwrap();
        assert_eq!(m.len(), 2);
        assert_eq!(m.class_of("n01443537"), Some(1));
        assert_eq!(m.wnid(0), Some("n01440764"));
        assert_eq!(m.name(1), Some("goldfish"));
        assert_eq!(m.class_of("n99999999"), None);
    }

    #[test]
    fn rejects_gaps_and_duplicates() {
        assert_eq!(
            LabelMap::from_tsv("0\tn1\ta\n2\tn2\tb\n"),
            Err(LabelError::OutOfOrder {
                line: 2,
                found: 2,
                expected: 1
            })
        );
        assert_eq!(
            LabelMap::from_tsv("0\tn1\ta\n1\tn1\tb\n"),
            Err(LabelError::Duplicate("n1".into()))
        );
        assert_eq!(
            LabelMap::from_tsv("index\twnid\tname\n"),
            Err(LabelError::Empty)
        );
    }

    #[test]
    fn wnid_from_file_names() {
        assert_eq!(
            wnid_of_file_name("n03344393_fireboat.JPEG"),
            Some("n03344393")
        );
        assert_eq!(wnid_of_file_name("n03344393.jpg"), Some("n03344393"));
        assert_eq!(wnid_of_file_name("fireboat.jpg"), None);
        assert_eq!(wnid_of_file_name("n0334439_x.jpg"), None);
    }
}
