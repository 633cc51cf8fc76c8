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
