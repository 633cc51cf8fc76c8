//! Where a watcher's frames come from.
//!
//! The paper replays labelled ImageNet images instead of a live camera so
//! that experiments are repeatable; [`DatasetSource`] does the same: it
//! loads the images of the target's scenario from an ImageNet-style folder
//! (`nXXXXXXXX_*.JPEG`, label = wnid) and samples them uniformly with a
//! seeded RNG. [`TestPattern`] is a synthetic moving pattern for a bench or a
//! UAV with no dataset. A V4L2 camera would be a third implementation of
//! [`FrameSource`].

use std::path::{Path, PathBuf};

use a2uav_common::planning::labels::{LabelMap, wnid_of_file_name};
use a2uav_common::planning::scenario::ClassFilter;
use image::RgbImage;
use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use thiserror::Error;

/// One captured frame, with its ground-truth class when known.
#[derive(Debug, Clone)]
pub struct Frame<'a> {
    pub image: &'a RgbImage,
    pub ground_truth: Option<u16>,
}

/// A camera, real or replayed.
pub trait FrameSource: Send {
    fn next_frame(&mut self) -> Frame<'_>;
    /// A short description for logs.
    fn describe(&self) -> String;
}

#[derive(Debug, Error)]
pub enum SourceError {
    #[error("{0}: cannot list dataset folder: {1}")]
    List(PathBuf, std::io::Error),
    #[error(
        "{path}: no images of scenario {scenario:?} ({wanted} classes wanted; files must be named nXXXXXXXX_*.JPEG)"
    )]
    Empty {
        path: PathBuf,
        scenario: String,
        wanted: usize,
    },
    #[error("scenario {scenario:?}: class {wnid} is not in the label map")]
    UnknownClass { scenario: String, wnid: String },
}

/// Replays a labelled image folder.
#[derive(Debug)]
pub struct DatasetSource {
    images: Vec<(RgbImage, u16, PathBuf)>,
    rng: ChaCha8Rng,
    skipped: Vec<(PathBuf, String)>,
    folder: PathBuf,
}

impl DatasetSource {
    /// Loads every image of `classes` (all images for `None`) from `folder`.
    /// Unreadable images are skipped and listed by [`Self::skipped`].
    pub fn load(
        folder: &Path,
        scenario: &str,
        classes: ClassFilter<'_>,
        labels: &LabelMap,
        seed: u64,
    ) -> Result<Self, SourceError> {
        if let Some(classes) = classes {
            if let Some(wnid) = classes.iter().find(|c| labels.class_of(c).is_none()) {
                return Err(SourceError::UnknownClass {
                    scenario: scenario.to_owned(),
                    wnid: wnid.clone(),
                });
            }
        }
        let mut paths: Vec<PathBuf> = std::fs::read_dir(folder)
            .map_err(|e| SourceError::List(folder.to_owned(), e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .collect();
        paths.sort();
        let mut images = Vec::new();
        let mut skipped = Vec::new();
        for path in paths {
            let Some(wnid) = path
                .file_name()
                .and_then(|n| n.to_str())
                .and_then(wnid_of_file_name)
                .map(str::to_owned)
            else {
                continue;
            };
            let wnid = wnid.as_str();
            if classes.is_some_and(|c| !c.iter().any(|w| w == wnid)) {
                continue;
            }
            let Some(class) = labels.class_of(wnid) else {
                skipped.push((path, format!("class {wnid} not in the label map")));
                continue;
            };
            match image::open(&path) {
                Ok(img) => images.push((img.to_rgb8(), class, path)),
                Err(e) => skipped.push((path, e.to_string())),
            }
        }
        if images.is_empty() {
            return Err(SourceError::Empty {
                path: folder.to_owned(),
                scenario: scenario.to_owned(),
                wanted: classes.map_or(labels.len(), <[String]>::len),
            });
        }
        Ok(Self {
            images,
            rng: ChaCha8Rng::seed_from_u64(seed),
            skipped,
            folder: folder.to_owned(),
        })
    }

    /// Images that could not be used, with the reason.
    pub fn skipped(&self) -> &[(PathBuf, String)] {
        &self.skipped
    }

    pub fn len(&self) -> usize {
        self.images.len()
    }

    pub fn is_empty(&self) -> bool {
        self.images.is_empty()
    }
}

impl FrameSource for DatasetSource {
    fn next_frame(&mut self) -> Frame<'_> {
        let i = self.rng.random_range(0..self.images.len());
        let (image, class, _) = &self.images[i];
        Frame {
            image,
            ground_truth: Some(*class),
        }
    }

    fn describe(&self) -> String {
        format!(
            "dataset {} ({} images)",
            self.folder.display(),
            self.images.len()
        )
    }
}

/// A synthetic frame that changes every call: diagonal colour bands moving
/// across the image, with no ground truth.
#[derive(Debug)]
pub struct TestPattern {
    frame: RgbImage,
    t: u32,
}

impl TestPattern {
    pub fn new(width: u32, height: u32) -> Self {
        Self {
            frame: RgbImage::new(width, height),
            t: 0,
        }
    }
}

impl FrameSource for TestPattern {
    fn next_frame(&mut self) -> Frame<'_> {
        let t = self.t;
        self.t = self.t.wrapping_add(4);
        for (x, y, p) in self.frame.enumerate_pixels_mut() {
            let d = x.wrapping_add(y).wrapping_add(t);
            *p = image::Rgb([
                (d % 256) as u8,
                ((x / 8 + t) % 256) as u8,
                ((y * 2) % 256) as u8,
            ]);
        }
        Frame {
            image: &self.frame,
            ground_truth: None,
        }
    }

    fn describe(&self) -> String {
        format!(
            "test pattern {}x{}",
            self.frame.width(),
            self.frame.height()
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn labels() -> LabelMap {
        LabelMap::from_tsv("0\tn00000001\ta\n1\tn00000002\tb\n2\tn00000003\tc\n").unwrap()
    }

    fn folder() -> tempdir::Dir {
        let d = tempdir::Dir::new();
        for (name, shade) in [
            ("n00000001_a.JPEG", 10u8),
            ("n00000002_b.JPEG", 200),
            ("n00000003_c.JPEG", 90),
        ] {
            RgbImage::from_pixel(8, 8, image::Rgb([shade; 3]))
                .save_with_format(d.0.join(name), image::ImageFormat::Jpeg)
                .unwrap();
        }
        std::fs::write(d.0.join("n00000003_broken.JPEG"), b"\xFF\xD8 truncated").unwrap();
        std::fs::write(d.0.join("README.txt"), b"not an image").unwrap();
        d
    }

    mod tempdir {
        pub struct Dir(pub std::path::PathBuf);
        impl Dir {
            pub fn new() -> Self {
                let p = std::env::temp_dir().join(format!(
                    "a2uav-src-{}-{:?}",
                    std::process::id(),
                    std::thread::current().id()
                ));
                std::fs::create_dir_all(&p).unwrap();
                Self(p)
            }
        }
        impl Drop for Dir {
            fn drop(&mut self) {
                let _ = std::fs::remove_dir_all(&self.0);
            }
        }
    }

    #[test]
    fn restricts_to_scenario_and_skips_broken_images() {
        let d = folder();
        let classes = vec!["n00000002".to_string(), "n00000003".to_string()];
        let mut src = DatasetSource::load(&d.0, "s", Some(&classes), &labels(), 7).unwrap();
        assert_eq!(src.len(), 2);
        assert_eq!(src.skipped().len(), 1);
        assert!(src.skipped()[0].0.ends_with("n00000003_broken.JPEG"));
        let mut seen = std::collections::BTreeSet::new();
        for _ in 0..50 {
            seen.insert(src.next_frame().ground_truth.unwrap());
        }
        assert_eq!(seen.into_iter().collect::<Vec<_>>(), vec![1, 2]);
    }

    #[test]
    fn same_seed_same_sequence() {
        let d = folder();
        let draw = |seed| {
            let mut s = DatasetSource::load(&d.0, "all", None, &labels(), seed).unwrap();
            (0..20)
                .map(|_| s.next_frame().ground_truth.unwrap())
                .collect::<Vec<_>>()
        };
        assert_eq!(draw(1), draw(1));
        assert_ne!(draw(1), draw(2));
    }

    #[test]
    fn unknown_class_is_named() {
        let d = folder();
        let classes = vec!["n09999999".to_string()];
        let err = DatasetSource::load(&d.0, "sea", Some(&classes), &labels(), 1).unwrap_err();
        assert_eq!(
            err.to_string(),
            "scenario \"sea\": class n09999999 is not in the label map"
        );
    }

    #[test]
    fn test_pattern_moves() {
        let mut p = TestPattern::new(32, 24);
        let a = p.next_frame().image.clone();
        let b = p.next_frame().image.clone();
        assert_ne!(a, b);
        assert_eq!(a.dimensions(), (32, 24));
    }
}
