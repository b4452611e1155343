//! Typed errors of the core crate.

use thiserror::Error;

/// Everything that can go wrong in `timeless-core`; never a panic on bad input.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum CoreError {
    /// A dimension (n, m, batch, hidden width …) was zero or inconsistent.
    #[error("invalid dimension `{field}`: {reason}")]
    InvalidDimension {
        /// The name of the offending field.
        field: &'static str,
        /// Why it is invalid.
        reason: String,
    },
    /// A name (method, distribution …) that is not one of the known ones.
    #[error("unknown `{field}` value `{value}` (expected {expected})")]
    UnknownName {
        /// The name of the offending field.
        field: &'static str,
        /// The value given.
        value: String,
        /// The accepted values.
        expected: &'static str,
    },
    /// A scalar parameter was out of its range.
    #[error("invalid parameter `{field}` = {value}: {reason}")]
    InvalidParameter {
        /// The name of the offending field.
        field: &'static str,
        /// The value given.
        value: f64,
        /// The allowed range.
        reason: &'static str,
    },
    /// A sample or matrix contained NaN or infinity.
    #[error("non-finite value in `{field}`")]
    NonFinite {
        /// Where the non-finite value was found.
        field: &'static str,
    },
    /// The adaptive solver needed more accepted+rejected steps than allowed.
    #[error("ODE solver exceeded max_steps = {max_steps} at t = {t}")]
    MaxStepsExceeded {
        /// The step budget.
        max_steps: usize,
        /// Where the solver stopped.
        t: f64,
    },
    /// The step size fell below the minimum (stiff or diverging system).
    #[error("ODE step size {h:e} fell below h_min at t = {t}")]
    StepSizeTooSmall {
        /// The rejected step size.
        h: f64,
        /// Where the solver stopped.
        t: f64,
    },
    /// The state became non-finite during a solve (the system diverged).
    #[error("ODE state became non-finite at t = {t}")]
    Diverged {
        /// Where the state blew up.
        t: f64,
    },
    /// A linear system could not be solved.
    #[error("singular matrix in {what}")]
    Singular {
        /// Which solve failed.
        what: &'static str,
    },
    /// A model was asked for before any data was collected.
    #[error("not enough data: {reason}")]
    NotEnoughData {
        /// What is missing.
        reason: String,
    },
}

/// Result alias of the core crate.
pub type Result<T> = std::result::Result<T, CoreError>;

/// Checks a strictly positive, finite parameter.
pub fn positive(field: &'static str, value: f64) -> Result<f64> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(CoreError::InvalidParameter { field, value, reason: "must be finite and > 0" })
    }
}

/// Checks a non-zero dimension.
pub fn nonzero(field: &'static str, value: usize) -> Result<usize> {
    if value == 0 {
        Err(CoreError::InvalidDimension { field, reason: "must be at least 1".into() })
    } else {
        Ok(value)
    }
}

/// Checks that every entry of a slice is finite.
pub fn all_finite(field: &'static str, values: &[f64]) -> Result<()> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(CoreError::NonFinite { field })
    }
}
