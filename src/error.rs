//! The error of a problem that cannot be used: the bottom floor of the crate (it imports none
//! of it), so that every module can name the field a user got wrong.

use std::fmt;

/// A problem that cannot be used, with the field it is about.
#[derive(Debug, Clone, PartialEq)]
pub struct ConfigError {
    /// Dotted path of the field, e.g. `robot.time_constant` or `planner.waypoints[1]`;
    /// `(document)` when the whole document is wrong.
    pub field: String,
    /// What is wrong with it.
    pub message: String,
    /// 1-based line in the YAML source, where the parser knows it.
    pub line: Option<usize>,
}

impl ConfigError {
    /// An error about `field`.
    pub fn new(field: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            message: message.into(),
            line: None,
        }
    }
}

/// `s` with control characters (newlines in a key, ...) escaped: an error stays one line.
fn one_line(s: &str) -> std::borrow::Cow<'_, str> {
    if s.chars().any(char::is_control) {
        s.chars()
            .map(|c| {
                if c.is_control() {
                    c.escape_default().to_string()
                } else {
                    c.to_string()
                }
            })
            .collect::<String>()
            .into()
    } else {
        s.into()
    }
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", one_line(&self.field), one_line(&self.message))?;
        if let Some(line) = self.line {
            write!(f, " (line {line})")?;
        }
        Ok(())
    }
}

impl std::error::Error for ConfigError {}
