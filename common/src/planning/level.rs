//! The paper's compression level.
//!
//! A²-TA and the planners speak of a level l ∈ {1, …, 100} where **level 1
//! is the highest quality and level 100 the lowest**; the JPEG quality factor
//! handed to libjpeg is `101 − l`. Keeping the level as its own type means a
//! quality factor can never be passed where a level is meant.

use std::fmt;

use serde::{Deserialize, Serialize};

/// A compression level in `1..=100` (1 = best quality).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(try_from = "u8", into = "u8")]
pub struct CompressionLevel(u8);

/// A value outside `1..=100` was given as a compression level.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("compression level must be in 1..=100 (1 = best quality), got {0}")]
pub struct InvalidLevel(pub u32);

impl CompressionLevel {
    /// The best quality (JPEG quality 100).
    pub const BEST: Self = Self(1);
    /// The lowest quality (JPEG quality 1).
    pub const WORST: Self = Self(100);

    /// Checks that `level` is in `1..=100`.
    pub fn new(level: u32) -> Result<Self, InvalidLevel> {
        match u8::try_from(level) {
            Ok(l @ 1..=100) => Ok(Self(l)),
            _ => Err(InvalidLevel(level)),
        }
    }

    /// The level as a number in `1..=100`.
    pub fn get(self) -> u8 {
        self.0
    }

    /// The libjpeg quality factor for this level: `101 − l`.
    pub fn jpeg_quality(self) -> u8 {
        101 - self.0
    }

    /// Every level from best to worst.
    pub fn all() -> impl Iterator<Item = Self> {
        (1..=100).map(Self)
    }
}

impl TryFrom<u8> for CompressionLevel {
    type Error = InvalidLevel;
    fn try_from(v: u8) -> Result<Self, Self::Error> {
        Self::new(u32::from(v))
    }
}

impl From<CompressionLevel> for u8 {
    fn from(l: CompressionLevel) -> u8 {
        l.0
    }
}

impl fmt::Display for CompressionLevel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quality_is_101_minus_level() {
        assert_eq!(CompressionLevel::BEST.jpeg_quality(), 100);
        assert_eq!(CompressionLevel::WORST.jpeg_quality(), 1);
        assert_eq!(CompressionLevel::new(50).map(|l| l.jpeg_quality()), Ok(51));
    }

    #[test]
    fn rejects_out_of_range() {
        assert_eq!(CompressionLevel::new(0), Err(InvalidLevel(0)));
        assert_eq!(CompressionLevel::new(101), Err(InvalidLevel(101)));
        assert_eq!(CompressionLevel::new(300), Err(InvalidLevel(300)));
        assert_eq!(CompressionLevel::all().count(), 100);
    }

    #[test]
    fn serde_rejects_out_of_range() {
        #[derive(Debug, Deserialize)]
        struct W {
            #[allow(dead_code)]
            level: CompressionLevel,
        }
        let err = toml::from_str::<W>("level = 0").unwrap_err().to_string();
        assert!(err.contains("1..=100"), "{err}");
    }
}
