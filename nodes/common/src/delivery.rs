//! What the shell and its inline delivery share: the ids a machine's outputs name, the queue's
//! items, the counters, the routing of outputs (`Io`), one event's handling, and the slot where
//! inline subscriptions find the machine.

use std::any::Any;
use std::collections::HashMap;
use std::marker::PhantomData;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Mutex, MutexGuard};
use std::time::Instant;

use anyhow::Result;
use serde::Serialize;
use timeless_msgs::encode;
use zenoh::pubsub::Publisher;
use zenoh::query::Query;
use zenoh::Wait;

use crate::machine::{Event, Machine};

/// A publisher of messages of type `M`, declared on the shell.
pub struct PubId<M>(pub(crate) usize, pub(crate) PhantomData<fn(M)>);

/// A query waiting for the machine's reply, of type `R`.
pub struct QueryId<R>(pub(crate) u64, pub(crate) PhantomData<fn(R)>);

impl<R> QueryId<R> {
    /// A query id for machine tests (no query behind it).
    pub fn for_tests(id: u64) -> Self {
        Self(id, PhantomData)
    }
}

// By hand: the derives would ask the message type for the same traits.
impl<M> Clone for PubId<M> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<M> Copy for PubId<M> {}
impl<R> Clone for QueryId<R> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<R> Copy for QueryId<R> {}
impl<R> PartialEq for QueryId<R> {
    fn eq(&self, other: &Self) -> bool {
        self.0 == other.0
    }
}
impl<R> Eq for QueryId<R> {}
impl<R> std::fmt::Debug for QueryId<R> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "QueryId({})", self.0)
    }
}

/// What the machine's thread takes from the queue.
pub(crate) enum Queued<I> {
    In(I),
    Peer(String, bool),
    /// An inline event changed the deadline or finished the machine: look again.
    Wake,
    Stop,
}

/// What the machine's thread does next.
pub(crate) enum Next<I> {
    /// Hands the machine this event.
    Event(Event<I>),
    /// Looks at the machine's deadline again.
    Wake,
    /// Stops.
    Stop,
}

impl<I> Queued<I> {
    /// What this item asks of the machine's thread.
    pub(crate) fn into_next(self) -> Next<I> {
        match self {
            Self::In(input) => Next::Event(Event::Input(input)),
            Self::Peer(node, up) => Next::Event(Event::Peer { node, up }),
            Self::Wake => Next::Wake,
            Self::Stop => Next::Stop,
        }
    }
}

/// Shared counters the heartbeat reads while the machine runs.
#[derive(Debug, Default)]
pub(crate) struct Counters {
    pub(crate) handled: AtomicU64,
    /// Events dropped because the queue was full (drop-oldest nodes only).
    pub(crate) dropped: AtomicU64,
    pub(crate) malformed: AtomicU64,
    pub(crate) rejected: AtomicU64,
    /// Microseconds since the shell started at which the current event began (0: idle).
    pub(crate) busy_since_us: AtomicU64,
    /// Microseconds spent in events and their outputs so far.
    pub(crate) work_us: AtomicU64,
    /// Microseconds spent in the machine's work ahead, after the outputs were out.
    pub(crate) ahead_us: AtomicU64,
}

/// What a machine's outputs are routed through.
pub struct Io<'a, I: Send + 'static> {
    pub(crate) publishers: &'a [Publisher<'static>],
    pub(crate) pending: &'a std::sync::Mutex<HashMap<u64, Query>>,
    pub(crate) tx: &'a flume::Sender<Queued<I>>,
}

impl<I: Send + 'static> Io<'_, I> {
    /// Publishes a message on the publisher's topic.
    pub fn publish<M: Serialize>(&mut self, id: PubId<M>, msg: &M) {
        let publisher = &self.publishers[id.0];
        if let Err(e) = publisher.put(encode(msg)).wait() {
            tracing::warn!("publishing on {}: {e}", publisher.key_expr());
        }
    }

    /// Replies to a query (once; the query is then finished).
    pub fn reply<R: Serialize>(&mut self, id: QueryId<R>, msg: &R) {
        let query = self.pending.lock().expect("query table").remove(&id.0);
        if let Some(query) = query {
            if let Err(e) = query.reply(query.key_expr().clone(), encode(msg)).wait() {
                tracing::warn!("replying on {}: {e}", query.key_expr());
            }
        }
    }

    /// Runs `job` on its own thread at idle priority (jobs are bookkeeping: they never take a
    /// core from the control loop, whatever priority the node runs at); its result comes back
    /// as an input.
    pub fn spawn(&mut self, job: impl FnOnce() -> I + Send + 'static) {
        let tx = self.tx.clone();
        std::thread::spawn(move || {
            crate::scheduling::set_idle();
            let _ = tx.send(Queued::In(job()));
        });
    }
}

/// One event through the machine: its outputs routed, the counters kept, then its work ahead.
pub(crate) fn handle_event<M: Machine>(
    machine: &mut M,
    route: &mut impl FnMut(M::Out, &mut Io<M::In>) -> Result<()>,
    io: &mut Io<M::In>,
    outs: &mut Vec<M::Out>,
    counters: &Counters,
    now: f64,
    event: Event<M::In>,
) -> Result<()> {
    let began = Instant::now();
    counters.busy_since_us.store(((now * 1e6) as u64).max(1), Ordering::Relaxed);
    machine.handle(now, event, outs);
    counters.busy_since_us.store(0, Ordering::Relaxed);
    counters.handled.fetch_add(1, Ordering::Relaxed);
    counters.rejected.store(machine.rejected(), Ordering::Relaxed);
    for out in outs.drain(..) {
        route(out, io)?;
    }
    counters.work_us.fetch_add(began.elapsed().as_micros() as u64, Ordering::Relaxed);
    let began = Instant::now();
    machine.work_ahead();
    counters.ahead_us.fetch_add(began.elapsed().as_micros() as u64, Ordering::Relaxed);
    Ok(())
}

/// Keeps a machine that leaves a past deadline after its tick from spinning: 1 ms apart.
#[derive(Debug, Default)]
pub(crate) struct TickPacing {
    warned: bool,
}

impl TickPacing {
    /// The deadline to wait for, given the machine's, whether the last event was its tick, and now.
    pub(crate) fn deadline(&mut self, deadline: Option<f64>, ticked: bool, now: f64) -> Option<f64> {
        if ticked && deadline.is_some_and(|d| d <= now) {
            if !self.warned {
                tracing::warn!("the machine kept a past deadline after its tick; pacing ticks at 1 ms");
                self.warned = true;
            }
            return Some(now + 1e-3);
        }
        deadline
    }
}

/// A machine with its route and outputs, as the slot holds it (its types erased).
pub(crate) trait Deliver<I>: Send {
    /// Handles one event; a failure is kept (and stops the node).
    fn deliver(&mut self, event: Event<I>);
    /// The machine's deadline.
    fn deadline(&self) -> Option<f64>;
    /// Finished, or failed.
    fn done(&self) -> bool;
    /// For handing the machine back at the end.
    fn into_any(self: Box<Self>) -> Box<dyn Any>;
}

/// Where inline subscriptions find the machine, once [`crate::Shell::run_owned`] has put it there.
pub(crate) struct InlineSlot<I> {
    pub(crate) runner: Mutex<Option<Box<dyn Deliver<I>>>>,
}

impl<I: Send + 'static> InlineSlot<I> {
    pub(crate) fn lock(&self) -> MutexGuard<'_, Option<Box<dyn Deliver<I>>>> {
        self.runner.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    /// A subscription's message: through the machine now if it runs, else onto the queue.
    pub(crate) fn deliver_or_queue(&self, input: I, tx: &flume::Sender<Queued<I>>) {
        let mut runner = self.lock();
        match runner.as_mut() {
            Some(r) => {
                let before = r.deadline();
                // A machine that panics ends the process, as on its own thread (where the panic
                // reaches `main`), instead of leaving Zenoh's thread dead and the node mute.
                let delivered =
                    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| r.deliver(Event::Input(input))));
                if delivered.is_err() {
                    std::process::exit(101);
                }
                // The machine's thread may sleep on the old deadline, or not know it is done.
                if r.done() || r.deadline() != before {
                    let _ = tx.try_send(Queued::Wake);
                }
            }
            None => {
                // Queued under the lock, so the drain before the machine is put in sees it first;
                // only a full queue waits without the lock (back-pressure, as without inline).
                if let Err(flume::TrySendError::Full(item)) = tx.try_send(Queued::In(input)) {
                    drop(runner);
                    let _ = tx.send(item);
                }
            }
        }
    }
}
