//! Configuration errors that say which file, which line, which field, and what to do.
//!
//! A user who wrote a scenario by hand needs `file:line:col: field: problem`, the form editors
//! and terminals turn into a link; "invalid value" without a place is a hunt through the file.

use std::fmt;
use std::path::{Path, PathBuf};

use super::locate::{field_name, line_col, locate_or_enclosing, path_at, PathSeg};

/// A place in a configuration file (1-based line and column).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Location {
    pub path: PathBuf,
    pub line: usize,
    pub col: usize,
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}:{}", self.path.display(), self.line, self.col)
    }
}

/// Why a scenario or an agent profile was refused. The `Display` text is complete on one line
/// (nothing is left to `source()`), so `{}` and anyhow's `{:#}` print it once, in full.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file itself could not be read (the path given on the command line).
    #[error("{}: cannot read the file: {error}", path.display())]
    Read { path: PathBuf, error: std::io::Error },
    /// Not valid TOML; the toml crate's message at its position.
    #[error("{at}: TOML syntax error: {message}")]
    Syntax { at: Location, message: String },
    /// Valid TOML, but a field has the wrong type, is unknown or missing, or fails a check.
    /// `field` is the key path as written (`cars[1].profile`), empty for the whole file.
    #[error("{at}: {}{message}", field_prefix(.field))]
    Invalid { at: Location, field: String, message: String },
    /// The profile a scenario's car names is itself invalid: both places are reported, the
    /// scenario's line that names the profile and the profile's line that is wrong.
    #[error("{at}: {field}: profile {written:?} is invalid: {error}")]
    Profile { at: Location, field: String, written: String, error: Box<ConfigError> },
}

fn field_prefix(field: &str) -> String {
    if field.is_empty() {
        String::new()
    } else {
        format!("{field}: ")
    }
}

impl ConfigError {
    /// Where the error is (the scenario's place for a [`ConfigError::Profile`]).
    pub fn location(&self) -> Option<&Location> {
        match self {
            ConfigError::Read { .. } => None,
            ConfigError::Syntax { at, .. }
            | ConfigError::Invalid { at, .. }
            | ConfigError::Profile { at, .. } => Some(at),
        }
    }
}

/// A configuration text with the name to report it under; builds located errors.
#[derive(Clone, Copy)]
pub(crate) struct Doc<'a> {
    pub path: &'a Path,
    pub text: &'a str,
}

impl Doc<'_> {
    /// Where `path` is written, or its nearest written ancestor.
    pub fn at(&self, path: &[PathSeg]) -> Location {
        let (line, col) = locate_or_enclosing(self.text, path);
        Location { path: self.path.to_owned(), line, col }
    }

    /// A semantic error at `path`.
    pub fn invalid(&self, path: &[PathSeg], message: impl Into<String>) -> ConfigError {
        ConfigError::Invalid { at: self.at(path), field: field_name(path), message: message.into() }
    }

    /// A toml/serde error at the span the toml crate gives, with the field found at that span.
    pub fn de_error(&self, e: &toml::de::Error) -> ConfigError {
        let offset = e.span().map_or(0, |s| s.start);
        let (line, col) = line_col(self.text, offset);
        let at = Location { path: self.path.to_owned(), line, col };
        let message = e.message().trim().to_owned();
        if toml_edit::ImDocument::parse(self.text).is_err() {
            return ConfigError::Syntax { at, message };
        }
        let missing = missing_field(&message);
        let mut path =
            e.span().map(|s| path_at(self.text, s.start, missing.is_some())).unwrap_or_default();
        // serde names a missing field only in its message; the span is the enclosing table.
        if let Some(missing) = missing {
            path.push(PathSeg::from(missing));
            let place = if path.len() == 1 { "before the first [table]" } else { "to this table" };
            let message = format!("{message}: add `{missing} = ...` {place}");
            return ConfigError::Invalid { at, field: field_name(&path), message };
        }
        ConfigError::Invalid { at, field: field_name(&path), message }
    }
}

/// `missing field `track`` → `track`.
fn missing_field(message: &str) -> Option<&str> {
    message.strip_prefix("missing field `")?.split('`').next()
}
