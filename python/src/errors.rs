//! The one place where core errors become Python exceptions.
//!
//! Each [`TpError`] variant maps to exactly one class of `tightpack.errors`
//! (defined in Python so that they have docstrings, pickle by name and can
//! also derive from the matching builtin: `ConfigError` is a `ValueError`,
//! `NotFoundError` a `LookupError`, ...). The classes are looked up once and
//! cached.
//!
//! No entry point lets a Rust panic reach Python: pyo3 would raise its
//! `PanicException`, a `BaseException` that escapes `except TightpackError`
//! (and `except Exception`). Every `#[pyfunction]` / `#[pymethods]` body
//! that can reach simulation code runs under [`guard`], which turns a panic
//! into `InternalError` naming the call.

use std::panic::{catch_unwind, AssertUnwindSafe};

use pyo3::exceptions::{PyOverflowError, PyRuntimeError};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::PyType;
use tightpack_env::error::panic_message;
use tightpack_env::TpError;

/// The `tightpack.errors` class name for each core error variant.
pub fn class_name(e: &TpError) -> &'static str {
    match e {
        TpError::Config { .. } | TpError::Parse(_) => "ConfigError",
        TpError::Scenario(_) => "ScenarioError",
        TpError::Command(_) => "ActionError",
        TpError::NotFound(_) => "NotFoundError",
        TpError::Io(_) => "TightpackIOError",
        TpError::Internal(_) => "InternalError",
    }
}

fn error_class<'py>(py: Python<'py>, name: &'static str) -> PyResult<Bound<'py, PyType>> {
    static MODULE: PyOnceLock<Py<PyModule>> = PyOnceLock::new();
    let module =
        MODULE.get_or_try_init(py, || py.import("tightpack.errors").map(|m| m.unbind()))?;
    Ok(module.bind(py).getattr(name)?.cast_into::<PyType>()?)
}

/// Build the Python exception of the class named `name` in `tightpack.errors`.
pub fn py_error(py: Python<'_>, name: &'static str, message: String) -> PyErr {
    match error_class(py, name) {
        Ok(cls) => PyErr::from_type(cls, message),
        // Only reachable when the package is broken (errors.py missing).
        Err(import_err) => PyRuntimeError::new_err(format!("{message} ({import_err})")),
    }
}

/// Convert a core error to its Python exception.
pub fn to_py(e: TpError) -> PyErr {
    Python::attach(|py| py_error(py, class_name(&e), e.to_string()))
}

/// `?`-friendly conversion of core results.
pub trait IntoPy<T> {
    /// Map the error to its Python exception.
    fn py(self) -> PyResult<T>;
}

impl<T> IntoPy<T> for Result<T, TpError> {
    fn py(self) -> PyResult<T> {
        self.map_err(to_py)
    }
}

/// Run the body `f` of a Python entry point; a panic inside it (also one
/// under `py.detach`, which re-acquires the GIL while unwinding) becomes
/// `InternalError` whose message is `call()` (what was called, e.g.
/// `Batch.step (tightpack/PackMotion-v0, 4 envs)`), `panicked:` and the
/// panic's message. Call it holding the GIL, around the whole body, so that
/// the GIL is released exactly where the body releases it.
pub fn guard<T>(call: impl FnOnce() -> String, f: impl FnOnce() -> PyResult<T>) -> PyResult<T> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(r) => r,
        Err(payload) => Err(to_py(internal_panic(&call(), payload.as_ref()))),
    }
}

/// The [`TpError::Internal`] of a panic caught under `call`.
pub fn internal_panic(call: &str, payload: &(dyn std::any::Any + Send)) -> TpError {
    TpError::Internal(format!("{call} panicked: {}", panic_message(payload)))
}

/// Raise `tightpack.errors.ActionError` with `message`.
pub fn action_error(message: String) -> PyErr {
    Python::attach(|py| py_error(py, "ActionError", message))
}

/// Seeds are integers in `[0, 2^63)` everywhere (the gymnasium wrappers, the
/// CLI, the core's entry points): every seed fits an `i64`, and a seed is
/// never reduced silently.
pub const SEED_BOUND: u64 = 1 << 63;

/// A seed argument: a Python int in `[0, 2^63)`. A negative one, or `2^63`
/// or more, raises `ConfigError` naming the range (never a silent wrap);
/// a non-integer raises pyo3's `TypeError` naming the argument.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Seed(pub u64);

fn seed_range_error(py: Python<'_>, shown: &str) -> PyErr {
    py_error(
        py,
        "ConfigError",
        format!("seed {shown} is out of range: allowed integers in [0, 2**63) (0 .. 9223372036854775807)"),
    )
}

impl<'a, 'py> FromPyObject<'a, 'py> for Seed {
    type Error = PyErr;
    fn extract(obj: Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        let py = obj.py();
        match obj.extract::<u64>() {
            Ok(v) if v < SEED_BOUND => Ok(Seed(v)),
            Ok(v) => Err(seed_range_error(py, &v.to_string())),
            Err(e) if e.is_instance_of::<PyOverflowError>(py) => {
                let shown = obj
                    .str()
                    .map(|s| s.to_string())
                    .unwrap_or_else(|_| "?".into());
                Err(seed_range_error(py, &shown))
            }
            Err(e) => Err(e),
        }
    }
}

/// `n` consecutive seeds from `seed` (`seed + k` for `k < n`, the episodes
/// or environments of `what`) must all lie below `2^63`.
pub fn check_seed_span(seed: u64, n: usize, what: &str) -> Result<(), TpError> {
    let last = seed.checked_add((n as u64).saturating_sub(1));
    if last.is_some_and(|l| l < SEED_BOUND) {
        Ok(())
    } else {
        Err(TpError::config(
            "seed",
            seed,
            format!(
                "[0, 2**63 - {n}]: the {n} {what} use seeds seed .. seed + {}, all below 2**63",
                n.saturating_sub(1)
            ),
        ))
    }
}
