//! The one error type of the simulation core (rapier keeps one error tree per
//! crate; so do we). The Python binding maps each variant to one exception
//! class (`ConfigError`, `ActionError`, `ScenarioError`, ...), once, at the
//! boundary.
//!
//! Panics are bugs, never a way of reporting bad input; but a panic under a
//! public entry point (a batch step, a Python call) must not tear down the
//! caller: the entry point catches it and reports [`TpError::Internal`]
//! naming the call, with the panic's message ([`panic_message`]).

use std::any::Any;
use thiserror::Error;

/// Every failure the simulation core can report. No public function of this
/// crate panics on bad input: it returns one of these.
#[derive(Debug, Clone, Error, PartialEq)]
pub enum TpError {
    /// A configuration value is malformed or out of range. `field` is the
    /// dotted TOML path (`bins.goal.wall_height_m`), `allowed` the accepted
    /// range or set, `got` what was given.
    #[error("invalid config field `{field}`: got {got}, allowed {allowed}")]
    Config {
        /// Dotted path of the offending field.
        field: String,
        /// What was given, rendered as text.
        got: String,
        /// The accepted range or set of values.
        allowed: String,
    },
    /// The TOML could not be parsed or has unknown fields.
    #[error("cannot parse config: {0}")]
    Parse(String),
    /// A scenario that cannot be built or cannot be solved (object larger than
    /// its bin, target arrangement too small for the objects, ...).
    #[error("impossible scenario: {0}")]
    Scenario(String),
    /// A command (tool pose, velocity, action) that is not finite or is out
    /// of range. The state is left untouched.
    #[error("invalid command: {0}")]
    Command(String),
    /// A handle, index or name that does not exist.
    #[error("not found: {0}")]
    NotFound(String),
    /// Reading or writing a file failed.
    #[error("i/o error: {0}")]
    Io(String),
    /// A bug: code under a public entry point panicked, and the panic was
    /// caught there. The message names what panicked (the
    /// env id and index, the call) and the panic's own message, and says
    /// which state needs a reset. Nothing else about the caller's state is
    /// promised beyond what the entry point documents.
    #[error("internal error (a bug in tightpack; please report it): {0}")]
    Internal(String),
}

impl TpError {
    /// Shorthand for [`TpError::Config`].
    pub fn config(
        field: impl Into<String>,
        got: impl std::fmt::Display,
        allowed: impl Into<String>,
    ) -> Self {
        TpError::Config {
            field: field.into(),
            got: got.to_string(),
            allowed: allowed.into(),
        }
    }
}

impl TpError {
    /// [`TpError::Parse`] of a TOML error in `src`, on one line: `line L,
    /// column C (`the line`): message` (the toml crate's own rendering spans
    /// several lines with a source excerpt; a command line prints one).
    pub fn toml(src: &str, e: &toml::de::Error) -> Self {
        let msg = e.message().split_whitespace().collect::<Vec<_>>().join(" ");
        let Some(span) = e.span() else {
            return TpError::Parse(msg);
        };
        let mut start = span.start.min(src.len());
        while !src.is_char_boundary(start) {
            start -= 1;
        }
        let before = &src[..start];
        let line = before.matches('\n').count() + 1;
        let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
        let text: String = src
            .lines()
            .nth(line - 1)
            .unwrap_or("")
            .trim()
            .chars()
            .take(60)
            .collect();
        TpError::Parse(format!("line {line}, column {col} (`{text}`): {msg}"))
    }
}

/// The message of a caught panic's payload: the `&str` or `String` that
/// `panic!` / `unwrap` / `expect` carry; for any other payload type (only
/// `std::panic::panic_any` makes one) the fixed text "a panic with a
/// non-string payload".
pub fn panic_message(payload: &(dyn Any + Send)) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "a panic with a non-string payload".to_string()
    }
}

impl From<std::io::Error> for TpError {
    fn from(e: std::io::Error) -> Self {
        TpError::Io(e.to_string())
    }
}

/// Result alias used across the crate.
pub type TpResult<T> = Result<T, TpError>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn panic_messages_of_str_string_and_other_payloads() {
        let msg = |f: fn()| panic_message(std::panic::catch_unwind(f).unwrap_err().as_ref());
        assert_eq!(msg(|| panic!("static")), "static");
        assert_eq!(msg(|| panic!("formatted {}", 7)), "formatted 7");
        assert_eq!(
            msg(|| std::panic::panic_any(3_u8)),
            "a panic with a non-string payload"
        );
        let e = TpError::Internal("env 1: step panicked: boom".into());
        assert!(
            e.to_string()
                .starts_with("internal error (a bug in tightpack"),
            "{e}"
        );
    }

    #[test]
    fn toml_errors_are_one_line_with_position() {
        let src = "a = 1\nb = = 2\n";
        let e = toml::from_str::<toml::Table>(src).unwrap_err();
        let TpError::Parse(m) = TpError::toml(src, &e) else {
            panic!("not a parse error")
        };
        assert!(m.starts_with("line 2, column "), "{m}");
        assert!(!m.contains('\n'), "{m}");
    }
}
