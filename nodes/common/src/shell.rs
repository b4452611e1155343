//! The one Zenoh shell: runs any [`Machine`] over Zenoh. Typed subscriptions and queryables
//! feed one bounded queue; one thread runs the machine (in sim time, subscriptions may run it
//! where they arrive: `inline`); publishers are declared once; one liveliness token, one
//! heartbeat, one shutdown path.

use std::collections::HashMap;
use std::marker::PhantomData;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use serde::de::DeserializeOwned;
use serde::Serialize;
use timeless_msgs::{decode, encode, ClockMode, Header, Heartbeat, Keys, Message, Service, Topic};
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::query::{Query, Queryable};
use zenoh::sample::SampleKind;
use zenoh::{Session, Wait};

use crate::delivery::{handle_event, Counters, InlineSlot, Io, Next, PubId, QueryId, Queued, TickPacing};
use crate::machine::{Event, Machine};
use crate::CommonArgs;

/// Events waiting for the machine; a full queue blocks Zenoh's delivery (back-pressure).
const QUEUE: usize = 4096;

/// How a publisher's messages travel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Lane {
    /// The control path: express (never batched), high priority, so a flood on the default
    /// priority does not queue in front of it.
    Control,
    /// Everything else: Zenoh's defaults.
    Bulk,
}

/// A node's shell, generic over its machine's input type.
pub struct Shell<I: Send + 'static> {
    /// The node's name.
    pub name: String,
    /// Key expressions of the namespace.
    pub keys: Keys,
    /// The stack's clock.
    pub clock: ClockMode,
    session: Session,
    pub(crate) tx: flume::Sender<Queued<I>>,
    pub(crate) rx: flume::Receiver<Queued<I>>,
    subscribers: Vec<Subscriber<()>>,
    queryables: Vec<Queryable<()>>,
    pub(crate) publishers: Vec<Publisher<'static>>,
    pub(crate) pending: Arc<std::sync::Mutex<HashMap<u64, Query>>>,
    next_query: Arc<AtomicU64>,
    pub(crate) counters: Arc<Counters>,
    max_busy: Option<Duration>,
    drop_oldest: bool,
    pub(crate) started: Instant,
    /// Sim time: subscriptions hand their messages to the machine on Zenoh's thread.
    pub(crate) slot: Option<Arc<InlineSlot<I>>>,
}

/// What `run` set up and tears down: the stop flag, the liveliness token, the heartbeat.
pub(crate) struct Running {
    pub(crate) stop: Arc<AtomicBool>,
    token: zenoh::liveliness::LivelinessToken,
    beating: Arc<AtomicBool>,
    beat: std::thread::JoinHandle<()>,
}

fn decode_or_count<T: DeserializeOwned + Message>(what: &str, bytes: &[u8], malformed: &AtomicU64) -> Option<T> {
    match decode::<T>(bytes) {
        Ok(msg) => Some(msg),
        Err(err) => {
            let count = malformed.fetch_add(1, Ordering::Relaxed) + 1;
            if count <= 10 || count % 1000 == 0 {
                tracing::warn!(what, count, "dropped malformed message: {err}");
            }
            None
        }
    }
}

impl<I: Send + 'static> Shell<I> {
    /// Opens the node's session. Declare subscriptions, queryables and publishers, then `run`.
    pub fn open(name: &str, args: &CommonArgs) -> Result<Self> {
        let stack = Keys::new(&args.ns).map_err(|e| crate::UsageError::new("ns", e.to_string()))?;
        let keys = match args.robot {
            Some(robot) => stack.robot(robot),
            None => stack,
        };
        // Before Zenoh starts its threads, so they all inherit it.
        if let Some(nice) = args.nice {
            if let Err(e) = crate::scheduling::set_niceness(nice) {
                tracing::warn!(nice, "could not set the niceness: {e}");
            }
        }
        if let Some(priority) = args.rt_priority {
            if let Err(e) = crate::scheduling::set_realtime(priority) {
                tracing::warn!(priority, "could not set real-time priority: {e}");
            }
        }
        let session = args.session().open()?;
        let (tx, rx) = flume::bounded(QUEUE);
        Ok(Self {
            name: name.to_string(),
            keys,
            clock: args.clock.into(),
            session,
            tx,
            rx,
            subscribers: Vec::new(),
            queryables: Vec::new(),
            publishers: Vec::new(),
            pending: Default::default(),
            next_query: Default::default(),
            counters: Default::default(),
            max_busy: Some(Duration::from_secs(1)),
            drop_oldest: false,
            started: Instant::now(),
            slot: None,
        })
    }

    /// The session (for what the shell does not wrap).
    pub fn session(&self) -> &Session {
        &self.session
    }

    /// Above this time in one event the launcher counts the node as stuck (`None`: never).
    pub fn max_busy(&mut self, limit: Option<Duration>) {
        self.max_busy = limit;
    }

    /// Subscriptions declared after this drop the oldest queued event when the queue is full
    /// (and count it) instead of holding Zenoh back: for observers such as viz, which must never
    /// slow anything down.
    pub fn drop_oldest_when_full(&mut self) {
        self.drop_oldest = true;
    }

    /// Delivers every decodable message on `topic` to the machine as `wrap(msg)`; counts the rest.
    pub fn subscribe<T>(&mut self, topic: &Topic<T>, wrap: impl Fn(T) -> I + Send + Sync + 'static) -> Result<()>
    where
        T: DeserializeOwned + Message + Send + 'static,
    {
        let key = topic.key();
        timeless_msgs::may_read(&self.name, key)?;
        let (tx, counters, what) = (self.tx.clone(), self.counters.clone(), key.to_string());
        let (rx, drop_oldest) = (self.rx.clone(), self.drop_oldest);
        // An observer that drops the oldest keeps the queue, inline or not: it must never hold
        // Zenoh's thread for the machine.
        let slot = self.slot.clone().filter(|_| !drop_oldest);
        let sub = self
            .session
            .declare_subscriber(key)
            .callback(move |sample| {
                if let Some(msg) = decode_or_count::<T>(&what, &sample.payload().to_bytes(), &counters.malformed) {
                    if let Some(slot) = &slot {
                        slot.deliver_or_queue(wrap(msg), &tx);
                        return;
                    }
                    let mut item = Queued::In(wrap(msg));
                    if !drop_oldest {
                        let _ = tx.send(item);
                        return;
                    }
                    while let Err(flume::TrySendError::Full(back)) = tx.try_send(item) {
                        item = back;
                        if rx.try_recv().is_ok() {
                            counters.dropped.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                }
            })
            .wait()
            .map_err(|e| anyhow!("{e}"))
            .with_context(|| format!("subscribing to {key}"))?;
        self.subscribers.push(sub);
        Ok(())
    }

    /// Delivers every decodable query on `key` as `wrap(request, id)`; the machine replies with
    /// [`Io::reply`]. Undecodable queries get an error reply and are counted.
    pub fn serve<Q, R>(&mut self, service: &Service<Q, R>, wrap: fn(Q, QueryId<R>) -> I) -> Result<()>
    where
        Q: DeserializeOwned + Message + Send + 'static,
        R: 'static,
    {
        let key = service.key();
        let (tx, counters, what) = (self.tx.clone(), self.counters.clone(), key.to_string());
        let (pending, next) = (self.pending.clone(), self.next_query.clone());
        let queryable = self
            .session
            .declare_queryable(key)
            .callback(move |query| {
                let bytes = query.payload().map(|p| p.to_bytes().into_owned()).unwrap_or_default();
                match decode_or_count::<Q>(&what, &bytes, &counters.malformed) {
                    Some(req) => {
                        let id = next.fetch_add(1, Ordering::Relaxed);
                        let mut table = pending.lock().expect("query table");
                        // A machine that never answers must not make the table grow without bound.
                        if table.len() > 1024 {
                            table.clear();
                        }
                        table.insert(id, query);
                        drop(table);
                        let _ = tx.send(Queued::In(wrap(req, QueryId(id, PhantomData))));
                    }
                    None => {
                        let _ = query.reply_err("malformed request").wait();
                    }
                }
            })
            .wait()
            .map_err(|e| anyhow!("{e}"))
            .with_context(|| format!("serving {key}"))?;
        self.queryables.push(queryable);
        Ok(())
    }

    /// Declares a publisher once.
    pub fn publisher<M>(&mut self, topic: &Topic<M>, lane: Lane) -> Result<PubId<M>> {
        let key = topic.key();
        let builder = self.session.declare_publisher(key.to_string());
        // Wall clock: a message that cannot go out now is dropped, as a robot's would be, so a
        // slow reader never stalls the control loop. Sim time: every message is part of the
        // deterministic record, and lockstep already waits, so the sender waits too (a fleet's
        // twelve processes on two cores lost observations to the learner otherwise).
        let congestion = match self.clock {
            ClockMode::WallClock => CongestionControl::Drop,
            ClockMode::SimTime => CongestionControl::Block,
        };
        let builder = match lane {
            Lane::Control => builder.express(true).priority(Priority::DataHigh).congestion_control(congestion),
            Lane::Bulk => builder,
        };
        let publisher = builder.wait().map_err(|e| anyhow!("{e}")).with_context(|| format!("declaring {key}"))?;
        self.publishers.push(publisher);
        Ok(PubId(self.publishers.len() - 1, PhantomData))
    }

    /// Delivers the other nodes' liveliness changes as [`Event::Peer`].
    pub fn watch_peers(&mut self) -> Result<()> {
        let (tx, keys, me) = (self.tx.clone(), self.keys.clone(), self.name.clone());
        let sub = self
            .session
            .liveliness()
            .declare_subscriber(self.keys.alive_fleet())
            .history(true)
            .callback(move |sample| {
                if let Some(node) = keys.fleet_node_of(sample.key_expr().as_str()) {
                    if node != me {
                        let _ = tx.send(Queued::Peer(node, sample.kind() == SampleKind::Put));
                    }
                }
            })
            .wait()
            .map_err(|e| anyhow!("{e}"))?;
        self.subscribers.push(sub);
        Ok(())
    }

    /// Sends a query before the machine runs and decodes the first good reply, retrying until
    /// `patience` has passed (a node started before the one it asks keeps asking). A node that
    /// answers three times with a reply that does not decode is reported at once, with why.
    pub fn query<Q: Serialize, R: DeserializeOwned + Message>(
        &self,
        service: &Service<Q, R>,
        request: &Q,
        patience: Duration,
    ) -> Result<R> {
        let key = service.key();
        timeless_msgs::may_read(&self.name, key)?;
        let deadline = Instant::now() + patience;
        let mut bad_replies = 0;
        loop {
            let replies = self
                .session
                .get(key)
                .payload(encode(request))
                .timeout(Duration::from_millis(500))
                .wait()
                .map_err(|e| anyhow!("{e}"))
                .with_context(|| format!("querying {key}"))?;
            while let Ok(reply) = replies.recv() {
                if let Ok(sample) = reply.result() {
                    let bytes = sample.payload().to_bytes();
                    if let Some(msg) = decode_or_count::<R>(key, &bytes, &self.counters.malformed) {
                        return Ok(msg);
                    }
                    bad_replies += 1;
                    if bad_replies >= 3 {
                        let why = decode::<R>(&bytes).err().map_or_else(String::new, |e| e.to_string());
                        bail!("{key} answered with a malformed reply ({why}): does that node keep the contract (docs/plant-contract.md)?");
                    }
                }
            }
            if Instant::now() >= deadline {
                bail!("no reply from {key} within {patience:?} (is that node running?)");
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// Asks the plant for its specification (waiting for it to start, up to 2.5 minutes).
    pub fn plant_spec(&self) -> Result<timeless_msgs::PlantSpec> {
        self.plant_spec_at(&self.keys)
    }

    /// Asks the plant under `keys` (a fleet robot's) for its specification.
    pub fn plant_spec_at(&self, keys: &Keys) -> Result<timeless_msgs::PlantSpec> {
        let req = timeless_msgs::EpisodeRequest { header: Header::new(0, 0.0), episode: 0 };
        self.query(&keys.spec(), &req, Duration::from_secs(150))
    }

    /// Asks perception under `keys` for its specification (its interval distribution).
    pub fn perception_spec_at(&self, keys: &Keys) -> Result<timeless_msgs::PerceptionSpec> {
        let req = timeless_msgs::EpisodeRequest { header: Header::new(0, 0.0), episode: 0 };
        self.query(&keys.perception_spec(), &req, Duration::from_secs(150))
    }

    /// Asks the controller under `keys` for its specification.
    pub fn controller_spec_at(&self, keys: &Keys) -> Result<timeless_msgs::ControllerSpec> {
        let req = timeless_msgs::EpisodeRequest { header: Header::new(0, 0.0), episode: 0 };
        self.query(&keys.controller_spec(), &req, Duration::from_secs(150))
    }

    /// Runs `machine` until it finishes, SIGINT or SIGTERM; `route` turns its outputs into I/O
    /// (an error there stops the node with that error).
    pub fn run<M: Machine<In = I>>(
        self,
        machine: &mut M,
        mut route: impl FnMut(M::Out, &mut Io<I>) -> Result<()>,
    ) -> Result<()> {
        let running = self.start()?;
        let mut io = Io { publishers: &self.publishers, pending: &self.pending, tx: &self.tx };
        let mut outs = Vec::new();
        let mut event = Some(Event::Start);
        let mut failure = None;
        let mut pacing = TickPacing::default();
        loop {
            let now = self.started.elapsed().as_secs_f64();
            let ticked = matches!(event, Some(Event::Tick));
            if let Some(ev) = event.take() {
                if let Err(e) = handle_event(machine, &mut route, &mut io, &mut outs, &self.counters, now, ev) {
                    failure = Some(e);
                    break;
                }
            }
            if machine.finished() || running.stop.load(Ordering::Relaxed) {
                break;
            }
            let deadline = pacing.deadline(machine.deadline(), ticked, now);
            event = match self.next_event(deadline) {
                Next::Event(e) => Some(e),
                Next::Wake => None,
                Next::Stop => break,
            };
        }
        self.finish(running, machine.rejected(), failure)
    }

    /// Waits for the next queued item, or until `deadline` (node time) has passed: then a tick.
    pub(crate) fn next_event(&self, deadline: Option<f64>) -> Next<I> {
        let queued = match deadline {
            Some(d) if d <= self.started.elapsed().as_secs_f64() => return Next::Event(Event::Tick),
            Some(d) => match self.rx.recv_deadline(self.started + Duration::from_secs_f64(d)) {
                Ok(queued) => queued,
                Err(flume::RecvTimeoutError::Timeout) => return Next::Event(Event::Tick),
                Err(flume::RecvTimeoutError::Disconnected) => return Next::Stop,
            },
            None => match self.rx.recv() {
                Ok(queued) => queued,
                Err(_) => return Next::Stop,
            },
        };
        queued.into_next()
    }

    /// Signals, the liveliness token and the heartbeat, before the first event.
    pub(crate) fn start(&self) -> Result<Running> {
        let stop = Arc::new(AtomicBool::new(false));
        watch_signals(self.tx.clone(), stop.clone())?;
        let token = self
            .session
            .liveliness()
            .declare_token(self.keys.alive(&self.name))
            .wait()
            .map_err(|e| anyhow!("{e}"))
            .context("declaring the liveliness token")?;
        // The heartbeat goes on until the loop has ended: a node that is stopping is not stuck.
        let beating = Arc::new(AtomicBool::new(false));
        let beat = self.heartbeat(beating.clone())?;
        tracing::info!(node = self.name, "up");
        Ok(Running { stop, token, beating, beat })
    }

    /// After the last event: the heartbeat stops, the exit line, the session closes.
    pub(crate) fn finish(self, running: Running, rejected: u64, failure: Option<anyhow::Error>) -> Result<()> {
        running.stop.store(true, Ordering::Relaxed);
        running.beating.store(true, Ordering::Relaxed);
        let _ = running.beat.join();
        tracing::info!(
            node = self.name,
            malformed = self.counters.malformed.load(Ordering::Relaxed),
            rejected,
            handled = self.counters.handled.load(Ordering::Relaxed),
            work_us = self.counters.work_us.load(Ordering::Relaxed),
            ahead_us = self.counters.ahead_us.load(Ordering::Relaxed),
            dropped = self.counters.dropped.load(Ordering::Relaxed),
            "shutting down"
        );
        drop(running.token);
        let Self { session, subscribers, queryables, publishers, .. } = self;
        drop((subscribers, queryables, publishers));
        let _ = session.close().wait();
        failure.map_or(Ok(()), Err)
    }

    /// Publishes `heartbeat/<name>` ten times a second from its own thread, so a busy machine
    /// still reports, and a stopped process (SIGSTOP, a deadlock) falls silent.
    fn heartbeat(&self, stop: Arc<AtomicBool>) -> Result<std::thread::JoinHandle<()>> {
        // `stop`: set once the machine's loop has ended.
        let publisher = self
            .session
            .declare_publisher(self.keys.heartbeat(&self.name).key().to_string())
            .priority(Priority::InteractiveLow)
            .wait()
            .map_err(|e| anyhow!("{e}"))?;
        let (counters, rx, name, started) = (self.counters.clone(), self.rx.clone(), self.name.clone(), self.started);
        let max_busy_ms = self.max_busy.map(|d| d.as_millis() as u64);
        Ok(std::thread::Builder::new().name("heartbeat".into()).spawn(move || {
            let mut seq = 0u64;
            while !stop.load(Ordering::Relaxed) {
                let since = counters.busy_since_us.load(Ordering::Relaxed);
                let now_us = started.elapsed().as_micros() as u64;
                let beat = Heartbeat {
                    header: Header::new(seq, 0.0),
                    node: name.clone(),
                    pid: std::process::id(),
                    handled: counters.handled.load(Ordering::Relaxed),
                    queued: rx.len() as u64,
                    malformed: counters.malformed.load(Ordering::Relaxed),
                    rejected: counters.rejected.load(Ordering::Relaxed),
                    busy_ms: if since == 0 { 0 } else { now_us.saturating_sub(since) / 1000 },
                    max_busy_ms,
                    work_us: counters.work_us.load(Ordering::Relaxed),
                };
                let _ = publisher.put(encode(&beat)).wait();
                seq += 1;
                std::thread::sleep(Duration::from_millis(100));
            }
        })?)
    }
}

/// SIGINT and SIGTERM stop the machine; if it does not return within 1.5 s (stuck in an
/// event), the process exits anyway, so every node stops within 2 s in every state.
fn watch_signals<I: Send + 'static>(tx: flume::Sender<Queued<I>>, stop: Arc<AtomicBool>) -> Result<()> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    let mut signals = signal_hook::iterator::Signals::new([SIGTERM, SIGINT]).context("watching SIGINT and SIGTERM")?;
    std::thread::Builder::new().name("signals".into()).spawn(move || {
        if signals.forever().next().is_none() {
            return;
        }
        stop.store(true, Ordering::Relaxed);
        let _ = tx.try_send(Queued::Stop);
        std::thread::sleep(Duration::from_millis(1500));
        tracing::warn!("did not stop within 1.5 s of the signal: exiting");
        std::process::exit(0);
    })?;
    Ok(())
}
