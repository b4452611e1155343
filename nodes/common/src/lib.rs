//! timeless-node: what every timeless node shares (Zenoh's `CommonArgs` pattern).
//!
//! Opening a session on explicit loopback endpoints with multicast scouting off, the
//! liveliness token that makes a node's presence and death visible, typed publishing and
//! decoding that logs and counts malformed messages instead of panicking, and the conversion
//! from wire policies to `timeless-core` policies.

mod args;
mod node;
mod policy;

pub use args::{ClockArg, CommonArgs};
pub use node::{init_logging, Node};
pub use policy::{interpolate as interpolate_gain, ControlLaw, PolicyError};

/// Maps a node's result to its exit code: 0, 2 for invalid input (a message naming the field), 1 otherwise.
pub fn exit_code(result: anyhow::Result<()>) -> std::process::ExitCode {
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(err) => {
            let text = format!("{err:#}");
            eprintln!("error: {text}");
            if text.starts_with("invalid value for") || err.downcast_ref::<timeless_core::CoreError>().is_some() {
                std::process::ExitCode::from(2)
            } else {
                std::process::ExitCode::FAILURE
            }
        }
    }
}
