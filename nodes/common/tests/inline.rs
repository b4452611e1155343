//! Inline delivery (sim time): messages run the machine on Zenoh's thread, in the order they
//! were published across the moment the machine starts, and a deadline an inline message sets
//! still gets its tick from the machine's thread.

use std::thread::ThreadId;
use std::time::Duration;

use timeless_msgs::{Header, Keys, Observation};
use timeless_node::{free_port, Clock, CommonArgs, Event, Machine, Mode, SessionConfig, Shell};
use zenoh::Wait;

const MESSAGES: u64 = 400;

/// Records each message's sequence number and the thread it ran on; ticks once after the last.
struct Recorder {
    seen: Vec<(u64, ThreadId)>,
    tick_at: Option<f64>,
    ticked_on: Option<ThreadId>,
}

impl Machine for Recorder {
    type In = Observation;
    type Out = u64;
    fn handle(&mut self, now: f64, event: Event<Observation>, out: &mut Vec<u64>) {
        match event {
            Event::Input(obs) => {
                self.seen.push((obs.header.seq, std::thread::current().id()));
                out.push(obs.header.seq);
                if self.seen.len() as u64 == MESSAGES {
                    self.tick_at = Some(now + 0.02);
                }
            }
            Event::Tick => self.ticked_on = Some(std::thread::current().id()),
            _ => {}
        }
    }
    fn deadline(&self) -> Option<f64> {
        self.tick_at.filter(|_| self.ticked_on.is_none())
    }
    fn finished(&self) -> bool {
        self.ticked_on.is_some()
    }
}

fn observation(seq: u64) -> Observation {
    Observation {
        header: Header::new(seq, 0.0),
        episode: 0,
        attempt: 0,
        t_capture: 0.0,
        x: vec![0.0; 4],
        u_applied: vec![0.0],
        xdot: vec![0.0; 4],
        t_delivered: 0.0,
    }
}

#[test]
fn inline_messages_keep_their_order_across_the_start_and_a_deadline_they_set_still_ticks() {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port().unwrap());
    let ns = format!("inline{}", std::process::id());
    let args = CommonArgs {
        connect: vec![],
        listen: vec![endpoint.clone()],
        mode: Mode::Peer,
        zenoh_config: None,
        ns: ns.clone(),
        robot: None,
        clock: Clock::Sim,
        nice: None,
        rt_priority: None,
    };
    let topic = Keys::new(&ns).unwrap().obs();
    let mut shell = Shell::open("recorder", &args).unwrap();
    shell.deliver_inline();
    shell.subscribe(&topic, |obs| obs).unwrap();

    let sender = SessionConfig::peer(&[], &[&endpoint]).open().unwrap();
    let publisher = sender.declare_publisher(topic.key().to_string()).wait().unwrap();
    // Declared before the status is read, so a change in between is not missed.
    let matching = publisher.matching_listener().wait().unwrap();
    let mut matched = publisher.matching_status().wait().unwrap().matching();
    while !matched {
        let status = matching.recv_timeout(Duration::from_secs(20)).unwrap();
        matched = status.expect("the subscription never reached the sender").matching();
    }
    // Half before the machine runs (queued), the rest each after the machine has handled the one
    // before (so at least the first of them arrives once the queue is drained: inline).
    let payload = |seq| timeless_msgs::encode(&observation(seq));
    for seq in 0..MESSAGES / 2 {
        publisher.put(payload(seq)).wait().unwrap();
    }
    let (handled_tx, handled) = flume::unbounded();
    let rest = std::thread::spawn(move || {
        for seq in MESSAGES / 2..MESSAGES {
            while handled.recv_timeout(Duration::from_secs(30)).expect("the machine stopped handling") != seq - 1 {}
            publisher.put(payload(seq)).wait().unwrap();
        }
        (publisher, sender)
    });

    let (tx, rx) = flume::bounded(1);
    let runner = std::thread::spawn(move || {
        let machine = Recorder { seen: Vec::new(), tick_at: None, ticked_on: None };
        let machine = shell
            .run_owned(machine, move |seq, _| {
                let _ = handled_tx.send(seq);
                Ok(())
            })
            .unwrap();
        let _ = tx.send((machine, std::thread::current().id()));
    });
    let (machine, machine_thread) =
        rx.recv_timeout(Duration::from_secs(30)).expect("the machine never got its tick (no wake-up?)");
    runner.join().unwrap();
    drop(rest.join().unwrap());

    let seqs: Vec<u64> = machine.seen.iter().map(|s| s.0).collect();
    assert_eq!(seqs, (0..MESSAGES).collect::<Vec<_>>(), "every message once, in order");
    let inline = machine.seen.iter().filter(|s| s.1 != machine_thread).count();
    assert!(inline > 0, "no message ran on Zenoh's thread: delivery was not inline");
    assert_eq!(machine.ticked_on, Some(machine_thread), "ticks come from the machine's thread");
}
