//! Zenoh's runtime threads as the stack runs them. By default a message crosses three threads
//! in the receiving process: the socket's reactor (`net` or `acc`, where the link was opened),
//! one of two `rx` workers, and the other `rx` worker, woken to steal. stack-bench's
//! scheduler traces showed each wake-up costing 5–10 µs of a hop; with the reactor handed over
//! to one `rx` worker, the thread that polls the socket is the one that reads it. `tx` keeps
//! its own thread: a blocking put (sim time's congestion control) waits for it to drain, so it
//! must not be the thread that waits.

/// The environment variable Zenoh reads its runtime parameters from (RON), once per process.
pub const ZENOH_RUNTIME: &str = "ZENOH_RUNTIME";

/// The stack's runtime parameters: one `rx` worker, which also runs the link reactors.
pub const STACK_ZENOH_RUNTIME: &str = "(rx: (worker_threads: 1), net: (handover: rx), acc: (handover: rx))";

/// Zenoh's own defaults, spelled out (an empty parameter list), for measuring against them.
pub const DEFAULT_ZENOH_RUNTIME: &str = "()";

/// Sets `ZENOH_RUNTIME` to [`STACK_ZENOH_RUNTIME`] unless the user has set it. Call it first in
/// `main`, before any thread starts: Zenoh reads the variable at its first use, and child
/// processes (the launcher's nodes, a plant in any language) inherit it.
pub fn use_stack_runtime() {
    if std::env::var_os(ZENOH_RUNTIME).is_none() {
        std::env::set_var(ZENOH_RUNTIME, STACK_ZENOH_RUNTIME);
    }
}
