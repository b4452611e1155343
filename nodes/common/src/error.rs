//! Exit codes from error types: 2 for bad input (naming the field), 1 for everything else.

use thiserror::Error;

/// Bad input from the user: a flag, a launch-file value, a namespace.
#[derive(Debug, Error)]
#[error("invalid value for `{field}`: {reason}")]
pub struct UsageError {
    /// The flag or field at fault.
    pub field: String,
    /// What is wrong with it.
    pub reason: String,
}

impl UsageError {
    /// An error naming `field`.
    pub fn new(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self { field: field.into(), reason: reason.into() }
    }
}

/// Whether an error chain is the user's input at fault.
pub fn is_usage(err: &anyhow::Error) -> bool {
    err.chain().any(|e| {
        e.is::<UsageError>()
            || e.is::<timeless_msgs::KeyError>()
            || matches!(
                e.downcast_ref::<timeless_core::CoreError>(),
                Some(
                    timeless_core::CoreError::InvalidDimension { .. }
                        | timeless_core::CoreError::InvalidParameter { .. }
                        | timeless_core::CoreError::UnknownName { .. }
                )
            )
    })
}

/// Maps a binary's result to its exit code, printing the error.
pub fn exit_code(result: anyhow::Result<()>) -> std::process::ExitCode {
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            if is_usage(&err) {
                std::process::ExitCode::from(2)
            } else {
                std::process::ExitCode::FAILURE
            }
        }
    }
}
