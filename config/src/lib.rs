#![doc = include_str!("../README.md")]
#![warn(missing_docs)]

mod gains;
mod hpcs;
mod schema;
mod validate;

pub use gains::*;
pub use hpcs::*;
pub use schema::*;

use std::path::Path;
use thiserror::Error;

/// The shipped configuration of the built-in simulated rig.
pub const EMBEDDED_SIM: &str = include_str!("../shipped/sim.toml");

/// Why a configuration was refused.
#[derive(Debug, Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config file {path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// Not valid TOML, or not the schema (unknown key, wrong type, missing key).
    #[error("{origin}: {message}")]
    Parse {
        /// What was parsed: a path, or a name such as "embedded sim.toml".
        origin: String,
        /// The parser's message, with the line and column.
        message: String,
    },
    /// A value out of its range, or inconsistent with another.
    #[error("{origin}: `{field}` = {value}: expected {expected}")]
    Invalid {
        /// What was parsed: a path, or a name such as "command line".
        origin: String,
        /// The key, dotted from the top of the file (`plant.mass`).
        field: String,
        /// The value refused, as text.
        value: String,
        /// What an accepted value is, in words.
        expected: String,
    },
}

impl ConfigError {
    /// The offending field, when the error is about one value.
    pub fn field(&self) -> Option<&str> {
        match self {
            ConfigError::Invalid { field, .. } => Some(field),
            _ => None,
        }
    }
}

impl Config {
    /// Reads, parses and validates a file.
    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// Parses and validates TOML text; `origin` names it in errors (a path or "embedded").
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Config, ConfigError> {
        let config: Config = toml::from_str(text).map_err(|e| ConfigError::Parse {
            origin: origin.to_string(),
            message: e.to_string().trim_end().to_string(),
        })?;
        config.validate().map_err(|v| v.with_origin(origin))?;
        Ok(config)
    }

    /// Re-validates a configuration edited in code (e.g. by command-line overrides).
    pub fn check(&self, origin: &str) -> Result<(), ConfigError> {
        self.validate().map_err(|v| v.with_origin(origin))
    }

    /// The built-in simulated rig (`shipped/sim.toml`), so the demo needs no file.
    pub fn embedded_default() -> Config {
        // The shipped file is checked by a unit test; failing here is a build defect, not bad input.
        Self::from_toml_str(EMBEDDED_SIM, "embedded sim.toml")
            .expect("the embedded sim.toml is valid (tested)")
    }

    /// Serialises the configuration back to TOML (e.g. to hand the exact run config to eha-sim).
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).expect("a validated Config always serialises")
    }
}

#[cfg(test)]
mod tests;
