//! Sim time's inline delivery: a subscription's message goes through the machine on the Zenoh
//! thread that received it instead of through the queue to the machine's thread, which saves
//! one thread hand-off (a wake-up and a context switch) per hop of the lockstep chain. The
//! machine's thread keeps what is not a subscription's: ticks, jobs' results, queries, peers.

use std::any::Any;
use std::collections::HashMap;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use anyhow::Result;
use timeless_msgs::ClockMode;
use zenoh::pubsub::Publisher;
use zenoh::query::Query;

use crate::delivery::{handle_event, Counters, Deliver, InlineSlot, Io, Next, Queued, TickPacing};
use crate::machine::{Event, Machine};
use crate::shell::Shell;

/// The machine with its route and what routing needs, as inline delivery runs it.
struct Runner<M: Machine, R> {
    machine: M,
    route: R,
    outs: Vec<M::Out>,
    publishers: Vec<Publisher<'static>>,
    pending: Arc<Mutex<HashMap<u64, Query>>>,
    tx: flume::Sender<Queued<M::In>>,
    counters: Arc<Counters>,
    started: Instant,
    failure: Option<anyhow::Error>,
}

impl<M, R> Deliver<M::In> for Runner<M, R>
where
    M: Machine + Send + 'static,
    M::Out: Send + 'static,
    R: FnMut(M::Out, &mut Io<M::In>) -> Result<()> + Send + 'static,
{
    fn deliver(&mut self, event: Event<M::In>) {
        if self.failure.is_some() {
            return;
        }
        let now = self.started.elapsed().as_secs_f64();
        let mut io = Io { publishers: &self.publishers, pending: &self.pending, tx: &self.tx };
        let (machine, route, outs) = (&mut self.machine, &mut self.route, &mut self.outs);
        if let Err(e) = handle_event(machine, route, &mut io, outs, &self.counters, now, event) {
            self.failure = Some(e);
        }
    }
    fn deadline(&self) -> Option<f64> {
        self.machine.deadline()
    }
    fn done(&self) -> bool {
        self.failure.is_some() || self.machine.finished()
    }
    fn into_any(self: Box<Self>) -> Box<dyn Any> {
        self
    }
}

impl<I: Send + 'static> Shell<I> {
    /// In sim time, subscriptions declared after this run the machine on Zenoh's thread (see
    /// the module); [`Shell::run_owned`] then runs it. Wall clock keeps the queue: its 1 kHz
    /// figures were measured with the machine on its own thread at the control path's priority.
    pub fn deliver_inline(&mut self) {
        if self.clock == ClockMode::SimTime && self.slot.is_none() {
            self.slot = Some(Arc::new(InlineSlot { runner: Mutex::new(None) }));
        }
    }

    /// Runs `machine` as [`Shell::run`] does and hands it back; after [`Shell::deliver_inline`]
    /// in sim time, subscriptions' messages go through it on the thread that received them.
    pub fn run_owned<M, R>(mut self, mut machine: M, route: R) -> Result<M>
    where
        M: Machine<In = I> + Send + 'static,
        M::Out: Send + 'static,
        R: FnMut(M::Out, &mut Io<I>) -> Result<()> + Send + 'static,
    {
        let Some(slot) = self.slot.clone() else {
            self.run(&mut machine, route)?;
            return Ok(machine);
        };
        let running = self.start()?;
        let (pending, tx, counters) = (self.pending.clone(), self.tx.clone(), self.counters.clone());
        let publishers = std::mem::take(&mut self.publishers);
        let mut runner: Box<Runner<M, R>> = Box::new(Runner {
            machine,
            route,
            outs: Vec::new(),
            publishers,
            pending,
            tx,
            counters,
            started: self.started,
            failure: None,
        });
        // Start, then what came before, in order, under the lock: no inline message overtakes.
        let mut guard = slot.lock();
        runner.deliver(Event::Start);
        let mut stopped = false;
        while let Ok(queued) = self.rx.try_recv() {
            match queued.into_next() {
                Next::Event(event) => runner.deliver(event),
                Next::Wake => {}
                Next::Stop => stopped = true,
            }
        }
        *guard = Some(runner);
        drop(guard);
        if !stopped {
            self.serve_queue(&slot, &running.stop);
        }
        let runner = slot.lock().take().expect("the runner put in above");
        let runner = runner.into_any().downcast::<Runner<M, R>>().expect("the runner's own type");
        let Runner { machine, failure, publishers, .. } = *runner;
        drop(publishers);
        let rejected = machine.rejected();
        self.finish(running, rejected, failure)?;
        Ok(machine)
    }

    /// The machine's thread while inline messages run: ticks, jobs, queries, peers, until done.
    fn serve_queue(&self, slot: &InlineSlot<I>, stop: &std::sync::atomic::AtomicBool) {
        let mut pacing = TickPacing::default();
        let mut ticked = false;
        while !stop.load(Ordering::Relaxed) {
            let Some((deadline, done)) = slot.lock().as_ref().map(|r| (r.deadline(), r.done())) else { return };
            if done {
                return;
            }
            let now = self.started.elapsed().as_secs_f64();
            let deadline = pacing.deadline(deadline, std::mem::take(&mut ticked), now);
            let event = match self.next_event(deadline) {
                Next::Event(event) => event,
                Next::Wake => continue,
                Next::Stop => return,
            };
            let mut runner = slot.lock();
            let Some(r) = runner.as_mut() else { return };
            if matches!(event, Event::Tick) {
                // An inline message may have moved the deadline since it was read (its Wake queued).
                let now = self.started.elapsed().as_secs_f64();
                if !r.deadline().is_some_and(|d| d <= now) {
                    continue;
                }
                ticked = true;
            }
            r.deliver(event);
        }
    }
}
