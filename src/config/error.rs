//! Configuration errors that point at the offending key: file, line, column, value and the rule.

use std::fmt;
use std::path::PathBuf;

use super::locate::OverrideError;

/// Where a configuration value came from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Origin {
    /// A file (or the embedded default, named by a pseudo-path), with 1-based line and column when known.
    File {
        /// The file's path as the user gave it.
        path: PathBuf,
        /// 1-based line, when the TOML parser could locate the key.
        line: Option<usize>,
        /// 1-based column.
        column: Option<usize>,
    },
    /// A `--set KEY=VALUE` override on the command line.
    CommandLine,
}

/// Everything that can go wrong loading a configuration.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ConfigError {
    /// The file could not be read.
    Read {
        /// The path.
        path: PathBuf,
        /// The operating system's reason.
        reason: String,
    },
    /// The TOML is malformed, a key is unknown, or a value has the wrong type.
    Parse {
        /// Where.
        origin: Origin,
        /// The dotted key, when it can be named.
        key: Option<String>,
        /// The parser's message.
        message: String,
    },
    /// A value is out of its allowed range or contradicts another value.
    Invalid {
        /// Where.
        origin: Origin,
        /// The dotted key.
        key: String,
        /// The offending value, as written.
        value: String,
        /// What is allowed.
        rule: String,
    },
    /// A `--set` argument is not of the form `KEY=VALUE` with a TOML value.
    BadOverride {
        /// The argument as given.
        arg: String,
        /// Why it was rejected.
        reason: OverrideError,
    },
}

impl fmt::Display for Origin {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Origin::File {
                path,
                line: Some(l),
                column: Some(c),
            } => write!(f, "{}:{l}:{c}", path.display()),
            Origin::File {
                path,
                line: Some(l),
                column: None,
            } => write!(f, "{}:{l}", path.display()),
            Origin::File { path, .. } => write!(f, "{}", path.display()),
            Origin::CommandLine => write!(f, "--set"),
        }
    }
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ConfigError::Read { path, reason } => {
                write!(f, "cannot read config file {}: {reason}", path.display())
            }
            ConfigError::Parse {
                origin,
                key: Some(k),
                message,
            } => write!(f, "{origin}: key `{k}`: {message}"),
            ConfigError::Parse {
                origin,
                key: None,
                message,
            } => write!(f, "{origin}: {message}"),
            ConfigError::Invalid {
                origin,
                key,
                value,
                rule,
            } => {
                write!(f, "{origin}: key `{key}` = {value}: {rule}")
            }
            ConfigError::BadOverride { arg, reason } => write!(f, "--set {arg}: {reason}"),
        }
    }
}

impl std::error::Error for ConfigError {}

impl ConfigError {
    /// The dotted key the error is about, when there is one.
    pub fn key(&self) -> Option<&str> {
        match self {
            ConfigError::Parse { key, .. } => key.as_deref(),
            ConfigError::Invalid { key, .. } => Some(key),
            ConfigError::Read { .. } | ConfigError::BadOverride { .. } => None,
        }
    }
}
