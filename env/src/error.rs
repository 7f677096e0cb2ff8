//! The one error type of the simulation core (rapier keeps one error tree per
//! crate; so do we). The Python binding maps each variant to one exception
//! class (`ConfigError`, `ActionError`, `ScenarioError`, ...), once, at the
//! boundary.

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

impl From<std::io::Error> for TpError {
    fn from(e: std::io::Error) -> Self {
        TpError::Io(e.to_string())
    }
}

/// Result alias used across the crate.
pub type TpResult<T> = Result<T, TpError>;
