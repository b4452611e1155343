//! What a node is: a synchronous state machine. Events and the time in, messages out, no I/O.

/// What a machine reacts to.
#[derive(Debug, Clone, PartialEq)]
pub enum Event<I> {
    /// The shell is up: delivered once, first.
    Start,
    /// A decoded message, a query, or the result of a job, as the node's own input type.
    Input(I),
    /// The machine's deadline passed.
    Tick,
    /// Another node of the namespace came up or went away (its liveliness token).
    Peer {
        /// The node's name.
        node: String,
        /// Up or down.
        up: bool,
    },
}

/// A node's logic, run by the shell in either clock and unit-tested without Zenoh.
pub trait Machine {
    /// Inputs: the node's decoded messages, queries and job results.
    type In: Send + 'static;
    /// Outputs: messages to publish, replies, jobs.
    type Out;
    /// Handles one event at node time `now` (seconds since the shell started).
    fn handle(&mut self, now: f64, event: Event<Self::In>, out: &mut Vec<Self::Out>);
    /// Work the next event will need, done once this event's outputs are out, so it is off the
    /// path the other nodes wait on (the shell calls it after every event; it changes no output).
    fn work_ahead(&mut self) {}
    /// When the machine next wants a [`Event::Tick`], in node time.
    fn deadline(&self) -> Option<f64> {
        None
    }
    /// Whether the node is done (the shell then stops).
    fn finished(&self) -> bool {
        false
    }
    /// Well-formed messages rejected because they did not fit the machine's state.
    fn rejected(&self) -> u64 {
        0
    }
}

/// Counts rejections and logs the first few and then every thousandth, with the reason.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct Rejections {
    count: u64,
}

impl Rejections {
    /// Records a rejected message.
    pub fn reject(&mut self, what: &str, why: std::fmt::Arguments<'_>) {
        self.count += 1;
        if self.count <= 10 || self.count % 1000 == 0 {
            tracing::warn!(count = self.count, "rejected {what}: {why}");
        }
    }

    /// Rejections so far.
    pub fn count(&self) -> u64 {
        self.count
    }
}
