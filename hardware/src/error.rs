//! The error type of the hardware adapter. It mirrors the simulation core's
//! `TpError` (one enum, `field`/`got`/`allowed` for configuration errors) so
//! that the integration layer can map one onto the other variant by variant;
//! the crate is kept free of the simulator dependency for now.

use thiserror::Error;

/// Every failure the hardware adapter can report. No public function of this
/// crate panics on bad input: it returns one of these.
#[derive(Debug, Clone, Error, PartialEq)]
pub enum HwError {
    /// A parameter is malformed or out of range.
    #[error("invalid parameter `{field}`: got {got}, allowed {allowed}")]
    Config {
        /// Name of the offending parameter.
        field: String,
        /// What was given, rendered as text.
        got: String,
        /// The accepted range or set of values.
        allowed: String,
    },
    /// No inverse-kinematics solution within the joint limits.
    #[error("unreachable: {0}")]
    Unreachable(String),
    /// Bytes that do not decode as the expected protobuf message.
    #[error("decode error: {0}")]
    Decode(String),
    /// A protocol rule was broken (wrong message identifier, wrong joint count, ...).
    #[error("protocol error: {0}")]
    Protocol(String),
    /// A command that is not finite or violates the safety envelope.
    #[error("command rejected: {0}")]
    Command(String),
    /// An operation that the current lifecycle state does not allow.
    #[error("not allowed in lifecycle state {state}: {what}")]
    Lifecycle {
        /// The lifecycle state at the time of the call.
        state: String,
        /// What was attempted.
        what: String,
    },
    /// Socket or file I/O failed.
    #[error("i/o error: {0}")]
    Io(String),
}

impl HwError {
    /// Shorthand for [`HwError::Config`].
    pub fn config(
        field: impl Into<String>,
        got: impl std::fmt::Display,
        allowed: impl Into<String>,
    ) -> Self {
        HwError::Config {
            field: field.into(),
            got: got.to_string(),
            allowed: allowed.into(),
        }
    }
}

impl From<std::io::Error> for HwError {
    fn from(e: std::io::Error) -> Self {
        HwError::Io(e.to_string())
    }
}

/// Result alias used across the crate.
pub type HwResult<T> = Result<T, HwError>;
