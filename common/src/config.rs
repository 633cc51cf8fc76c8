//! TOML configuration loading with errors a user can act on.
//!
//! Every config type in the project derives `Deserialize` with
//! `deny_unknown_fields` and implements [`Validate`]; [`load_toml`] is the one
//! path that reads, parses and validates, so every message names the file,
//! the field and what was expected.

use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use thiserror::Error;

/// A configuration file that could not be used.
#[derive(Debug, Error)]
pub enum ConfigError {
    #[error("{path}: cannot read: {source}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("{path}: field `{field}`: {message}")]
    Invalid {
        path: PathBuf,
        field: String,
        message: String,
    },
}

/// A semantic problem found after parsing: which field, and what was expected.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FieldError {
    pub field: String,
    pub message: String,
}

impl FieldError {
    pub fn new(field: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            message: message.into(),
        }
    }
}

/// Checks a parsed configuration beyond what its types enforce.
pub trait Validate {
    fn validate(&self) -> Result<(), FieldError>;
}

/// Parses `text` as the TOML file `path` and validates it.
pub fn parse_toml<T: DeserializeOwned + Validate>(
    path: &Path,
    text: &str,
) -> Result<T, ConfigError> {
    let value: T = toml::from_str(text).map_err(|e| ConfigError::Parse {
        path: path.to_owned(),
        message: e.to_string().trim_end().to_owned(),
    })?;
    value.validate().map_err(|e| ConfigError::Invalid {
        path: path.to_owned(),
        field: e.field,
        message: e.message,
    })?;
    Ok(value)
}

/// Reads, parses and validates the TOML file at `path`.
pub fn load_toml<T: DeserializeOwned + Validate>(path: &Path) -> Result<T, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
        path: path.to_owned(),
        source,
    })?;
    parse_toml(path, &text)
}

/// Like [`load_toml`], but a `.json` file is read as JSON (tools write
/// missions and plans as JSON); the same validation, the same errors.
pub fn load_toml_or_json<T: DeserializeOwned + Validate>(path: &Path) -> Result<T, ConfigError> {
    if path.extension().is_none_or(|e| e != "json") {
        return load_toml(path);
    }
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
        path: path.to_owned(),
        source,
    })?;
    let value: T = serde_json::from_str(&text).map_err(|e| ConfigError::Parse {
        path: path.to_owned(),
        message: e.to_string(),
    })?;
    value.validate().map_err(|e| ConfigError::Invalid {
        path: path.to_owned(),
        field: e.field,
        message: e.message,
    })?;
    Ok(value)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Deserialize)]
    struct Small {
        n: u32,
    }

    impl Validate for Small {
        fn validate(&self) -> Result<(), FieldError> {
            if self.n == 0 {
                return Err(FieldError::new("n", "expected n > 0"));
            }
            Ok(())
        }
    }

    #[test]
    fn json_and_toml_load_with_the_same_checks() {
        let dir = std::env::temp_dir().join(format!("a2uav-config-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (toml_p, json_p, bad) = (dir.join("a.toml"), dir.join("a.json"), dir.join("b.json"));
        std::fs::write(&toml_p, "n = 3").unwrap();
        std::fs::write(&json_p, r#"{"n": 4}"#).unwrap();
        std::fs::write(&bad, r#"{"n": 0}"#).unwrap();
        assert_eq!(load_toml_or_json::<Small>(&toml_p).unwrap().n, 3);
        assert_eq!(load_toml_or_json::<Small>(&json_p).unwrap().n, 4);
        let e = load_toml_or_json::<Small>(&bad).unwrap_err().to_string();
        assert!(e.contains("b.json") && e.contains("field `n`"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
