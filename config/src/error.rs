//! What a refused config reports: every problem, each with the file, the line and the key path.
//!
//! Two shapes: [`Violation`] is what the typed [`validate`](crate::Config::validate) pass finds
//! (a key path and a message, no file: the typed config no longer knows where it came from);
//! [`ConfigError`] is a violation, a parse error or a TOML syntax error placed in its file, which
//! is what the operator sees, one per line.

use std::fmt;

/// One problem found in a config file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ConfigError {
    /// Where the text came from: the file path, or a name such as `<test>`.
    pub origin: String,
    /// The key path, e.g. `vehicle.address` or `route[1].name` (arrays indexed from 0); empty
    /// when the problem is the file itself (it cannot be read).
    pub key: String,
    /// The 1-based line in the text, when the problem can be placed.
    pub line: Option<usize>,
    /// What is wrong, lowercase, no trailing period.
    pub message: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.origin)?;
        if let Some(line) = self.line {
            write!(f, ":{line}")?;
        }
        if !self.key.is_empty() {
            write!(f, ": {}", self.key)?;
        }
        write!(f, ": {}", self.message)
    }
}

impl std::error::Error for ConfigError {}

/// Every problem found in a config file, in the order of the text. Never empty when returned
/// as an error.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ConfigErrors(pub Vec<ConfigError>);

impl ConfigErrors {
    /// The errors, in the order of the text.
    pub fn iter(&self) -> std::slice::Iter<'_, ConfigError> {
        self.0.iter()
    }

    /// How many problems were found.
    pub fn len(&self) -> usize {
        self.0.len()
    }

    /// Whether there are none (never true for a returned error).
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}

impl fmt::Display for ConfigErrors {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, e) in self.0.iter().enumerate() {
            if i > 0 {
                writeln!(f)?;
            }
            write!(f, "{e}")?;
        }
        Ok(())
    }
}

impl std::error::Error for ConfigErrors {}

impl<'a> IntoIterator for &'a ConfigErrors {
    type Item = &'a ConfigError;
    type IntoIter = std::slice::Iter<'a, ConfigError>;

    fn into_iter(self) -> Self::IntoIter {
        self.0.iter()
    }
}

/// A rule that a typed config breaks: found by `validate()`, placed in the file by `parse()`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Violation {
    /// The key path, e.g. `mcap.chunk_size_kb` or `route[0].allow_msg_ids[2]`.
    pub key: String,
    /// What is wrong, lowercase, no trailing period.
    pub message: String,
}

impl fmt::Display for Violation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.key, self.message)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_error_displays_as_origin_line_key_message() {
        let e = ConfigError {
            origin: "sitl.toml".into(),
            key: "vehicle.address".into(),
            line: Some(7),
            message: "invalid address".into(),
        };
        assert_eq!(
            e.to_string(),
            "sitl.toml:7: vehicle.address: invalid address"
        );
    }

    #[test]
    fn an_error_without_line_or_key_leaves_them_out() {
        let e = ConfigError {
            origin: "missing.toml".into(),
            key: String::new(),
            line: None,
            message: "cannot read the file".into(),
        };
        assert_eq!(e.to_string(), "missing.toml: cannot read the file");
    }

    #[test]
    fn the_error_list_displays_one_line_per_error() {
        let one = |line| ConfigError {
            origin: "a.toml".into(),
            key: "k".into(),
            line: Some(line),
            message: "m".into(),
        };
        let errors = ConfigErrors(vec![one(1), one(2)]);
        assert_eq!(errors.to_string(), "a.toml:1: k: m\na.toml:2: k: m");
    }
}
