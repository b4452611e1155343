//! Every transition of perception's machine, without Zenoh.

use timeless_core::intervals::{IntervalDistribution, IntervalKind};
use timeless_msgs::*;
use timeless_node::{Event, Machine};

use crate::{PerceptionIn, PerceptionMachine, PerceptionOut};

fn machine(clock: ClockMode, latency: f64, drop: f64) -> PerceptionMachine {
    let intervals = IntervalDistribution::new(IntervalKind::Uniform, 0.1, 2.0).unwrap();
    PerceptionMachine::new(clock, intervals, latency, drop, 4, 1.0, (2, 1))
}

fn event(kind: EpisodeKind, episode: u64, attempt: u64) -> PerceptionIn {
    PerceptionIn::Episode(EpisodeEvent {
        header: Header::new(0, 0.0),
        episode,
        attempt,
        kind,
        policy_version: episode,
        samples: 0,
    })
}

fn state(episode: u64, attempt: u64, index: Option<u64>, t: f64) -> PerceptionIn {
    PerceptionIn::State(
        PlantState {
            header: Header::new(0, t),
            episode,
            attempt,
            index,
            t,
            x: vec![t, -t],
            u: vec![0.0],
            xdot: vec![1.0, -1.0],
        },
        0.0,
    )
}

fn feed(p: &mut PerceptionMachine, now: f64, input: PerceptionIn) -> Vec<PerceptionOut> {
    let mut out = Vec::new();
    p.handle(now, Event::Input(input), &mut out);
    out
}

#[test]
fn sim_time_sends_the_seeded_schedule_turns_samples_into_observations_and_ends_on_the_final_state() {
    let mut p = machine(ClockMode::SimTime, 0.02, 0.5);
    let out = feed(&mut p, 0.0, event(EpisodeKind::Start, 0, 1));
    let [PerceptionOut::Schedule(s)] = out.as_slice() else { panic!("{out:?}") };
    assert_eq!(s.due, p.draw_schedule(0), "the schedule is the seeded stream's");
    assert!(s.due.len() > 2 && s.due.last().unwrap().deliver_at < 1.0);
    let gaps: Vec<u64> = s.due.windows(2).map(|w| w[1].index - w[0].index).collect();
    assert!(gaps.iter().any(|&g| g > 1), "drops leave gaps in the indices: {gaps:?}");
    for w in s.due.windows(2) {
        let h = w[1].deliver_at - w[0].deliver_at;
        assert!(h >= 0.05 - 1e-12, "interval {h} below dt/e");
    }
    assert_eq!(s.due[1].sample_at, s.due[1].deliver_at - 0.02);
    let due = s.due.clone();
    for d in &due {
        let out = feed(&mut p, 0.0, state(0, 1, Some(d.index), d.sample_at));
        let [PerceptionOut::Obs(o)] = out.as_slice() else { panic!("{out:?}") };
        assert_eq!((o.header.seq, o.t_sample), (d.index, d.sample_at));
        assert!((o.t_sample + o.latency - d.deliver_at).abs() < 1e-12);
    }
    let out = feed(&mut p, 0.0, state(0, 1, None, 1.0));
    let [PerceptionOut::End(e)] = out.as_slice() else { panic!("{out:?}") };
    assert_eq!((e.kind, e.samples), (EpisodeKind::End, due.len() as u64));
    assert_eq!(p.rejected(), 0);
}

#[test]
fn a_retry_draws_the_same_schedule_and_old_attempts_samples_are_rejected() {
    let mut p = machine(ClockMode::SimTime, 0.0, 0.0);
    let first = feed(&mut p, 0.0, event(EpisodeKind::Start, 2, 1));
    let again = feed(&mut p, 0.0, event(EpisodeKind::Start, 2, 9));
    let (PerceptionOut::Schedule(a), PerceptionOut::Schedule(b)) = (&first[0], &again[0]) else { panic!() };
    assert_eq!(a.due, b.due);
    assert_eq!(b.attempt, 9);
    assert!(feed(&mut p, 0.0, event(EpisodeKind::Start, 2, 9)).is_empty(), "a re-sent Start changes nothing");
    assert!(feed(&mut p, 0.0, state(2, 1, Some(0), 0.0)).is_empty());
    assert!(feed(&mut p, 0.0, state(77, 9, Some(0), 0.0)).is_empty());
    assert!(feed(&mut p, 0.0, state(2, 9, Some(5), 0.0)).is_empty(), "out of order");
    assert!(feed(&mut p, 0.0, state(2, 9, None, 1.0)).is_empty(), "final state before every sample");
    let mut wide = state(2, 9, Some(0), 0.0);
    if let PerceptionIn::State(s, _) = &mut wide {
        s.x.push(1.0);
    }
    assert!(feed(&mut p, 0.0, wide).is_empty(), "wrong dimension");
    assert_eq!(p.rejected(), 5);
    assert_eq!(feed(&mut p, 0.0, state(2, 9, Some(0), 0.0)).len(), 1);
}

#[test]
fn foreign_starts_and_shutdowns_are_rejected() {
    let mut p = machine(ClockMode::SimTime, 0.0, 0.0);
    feed(&mut p, 0.0, event(EpisodeKind::Shutdown, 0, 0));
    assert!(!p.finished());
    feed(&mut p, 0.0, event(EpisodeKind::Start, 5, 1));
    assert!(feed(&mut p, 0.0, event(EpisodeKind::Start, 50, 1)).is_empty());
    feed(&mut p, 0.0, event(EpisodeKind::Shutdown, 500, 0));
    assert!(!p.finished());
    assert_eq!(p.rejected(), 3, "both Shutdowns and the foreign Start");
    feed(&mut p, 0.0, event(EpisodeKind::Shutdown, 6, 0));
    assert!(p.finished());
}

#[test]
fn wall_clock_delivers_the_freshest_state_after_its_latency_and_ends_at_t() {
    let mut p = machine(ClockMode::WallClock, 0.005, 0.0);
    assert!(feed(&mut p, 100.0, event(EpisodeKind::Start, 0, 1)).is_empty());
    assert_eq!(p.deadline(), Some(100.0));
    let mut out = Vec::new();
    p.handle(100.0, Event::Tick, &mut out);
    assert!(out.is_empty(), "no state yet");
    feed(&mut p, 100.001, state(0, 1, None, 0.0));
    let mut late = state(0, 1, None, 0.001);
    if let PerceptionIn::State(_, age) = &mut late {
        *age = 0.0005; // already half a millisecond old on arrival
    }
    feed(&mut p, 100.002, late);
    let next = p.deadline().unwrap();
    assert!((100.05..=100.2).contains(&next), "{next}");
    p.handle(next, Event::Tick, &mut out);
    assert!(out.is_empty(), "held for its latency");
    assert!((p.deadline().unwrap() - (next + 0.005)).abs() < 1e-12);
    p.handle(next + 0.005, Event::Tick, &mut out);
    let [PerceptionOut::Obs(o)] = out.as_slice() else { panic!("{out:?}") };
    assert_eq!(o.t_sample, 0.001, "the freshest state");
    assert!((o.latency - (next - 100.002 + 0.0005 + 0.005)).abs() < 1e-9);
    out.clear();
    feed(&mut p, 101.0, state(0, 1, None, 1.0));
    let d = p.deadline().unwrap();
    p.handle(d, Event::Tick, &mut out);
    assert!(matches!(out.as_slice(), [PerceptionOut::End(e)] if e.samples == 1), "{out:?}");
    assert_eq!(p.deadline(), None);
}
