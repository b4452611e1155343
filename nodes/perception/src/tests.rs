//! Every transition of perception's machine, without Zenoh.

use timeless_core::sim::intervals::{IntervalDistribution, IntervalKind};
use timeless_core::sim::latency::{DeliveryPolicy, LatencyDistribution};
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

/// The machine's outputs for one input, without the spec it republishes at every Start
/// (checked on its own below).
fn feed(p: &mut PerceptionMachine, now: f64, input: PerceptionIn) -> Vec<PerceptionOut> {
    let mut out = Vec::new();
    p.handle(now, Event::Input(input), &mut out);
    out.retain(|o| !matches!(o, PerceptionOut::Info(_)));
    out
}

#[test]
fn every_start_republishes_the_spec_with_its_pipeline() {
    let mut p = pipeline(ClockMode::SimTime, "lognormal:0.005,0.5", DeliveryPolicy::Freshest);
    let mut out = Vec::new();
    p.handle(0.0, Event::Input(event(EpisodeKind::Start, 0, 1)), &mut out);
    let [PerceptionOut::Info(spec), PerceptionOut::Schedule(_)] = out.as_slice() else { panic!("{out:?}") };
    assert_eq!(spec.latency_dist.as_deref(), Some("lognormal:0.005,0.5"));
    assert_eq!(spec.delivery.as_deref(), Some("freshest"));
    assert_eq!(spec.dt, 0.01);
}

#[test]
fn sim_time_sends_the_seeded_schedule_turns_samples_into_observations_and_ends_on_the_final_state() {
    let mut p = machine(ClockMode::SimTime, 0.02, 0.5);
    let out = feed(&mut p, 0.0, event(EpisodeKind::Start, 0, 1));
    let [PerceptionOut::Schedule(s)] = out.as_slice() else { panic!("{out:?}") };
    assert_eq!(s.due, p.draw_schedule(0).0, "the schedule is the seeded stream's");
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
        assert_eq!((o.header.seq, o.t_capture), (d.index, d.sample_at));
        assert!((o.t_delivered - d.deliver_at).abs() < 1e-12);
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
    assert_eq!(o.t_capture, 0.001, "the freshest state");
    assert!((o.latency() - (next - 100.002 + 0.0005 + 0.005)).abs() < 1e-9);
    out.clear();
    feed(&mut p, 101.0, state(0, 1, None, 1.0));
    let d = p.deadline().unwrap();
    p.handle(d, Event::Tick, &mut out);
    assert!(matches!(out.as_slice(), [PerceptionOut::End(e)] if e.samples == 1), "{out:?}");
    assert_eq!(p.deadline(), None);
}

/// A 100 Hz camera whose frames take `latency` to process, delivered by `policy`.
fn pipeline(clock: ClockMode, latency: &str, policy: DeliveryPolicy) -> PerceptionMachine {
    let capture = IntervalDistribution::consistent(0.01).unwrap();
    PerceptionMachine::new(clock, capture, 0.0, 0.0, 4, 1.0, (2, 1))
        .with_pipeline(LatencyDistribution::parse(latency).unwrap(), policy)
}

#[test]
fn sim_time_ages_follow_the_configured_latency_distribution_and_the_seed() {
    let p = pipeline(ClockMode::SimTime, "lognormal:0.005,0.5", DeliveryPolicy::Fifo);
    let mut ages: Vec<f64> = (0..100).flat_map(|e| p.draw_schedule(e).0).map(|d| d.deliver_at - d.sample_at).collect();
    assert!(ages.len() > 9_000);
    ages.sort_by(f64::total_cmp);
    let q = |p: f64| ages[(p * (ages.len() - 1) as f64) as usize];
    // Quantiles of exp(N(ln 5 ms, 0.5²)): median·e^{σ z_p}; FIFO only ever delays the ≈1 % of
    // frames overtaken by a faster successor, so the quantiles stay within sampling error.
    for (p, z) in [(0.25, -0.6745), (0.5, 0.0), (0.75, 0.6745)] {
        let expected = 0.005 * (0.5f64 * z).exp();
        assert!((q(p) / expected - 1.0).abs() < 0.03, "quantile {p}: {} vs {expected}", q(p));
    }
    assert_eq!(p.draw_schedule(7), p.draw_schedule(7), "the same seed, the same schedule");
    let other = PerceptionMachine::new(
        ClockMode::SimTime,
        IntervalDistribution::consistent(0.01).unwrap(),
        0.0,
        0.0,
        5,
        1.0,
        (2, 1),
    )
    .with_pipeline(LatencyDistribution::parse("lognormal:0.005,0.5").unwrap(), DeliveryPolicy::Fifo);
    assert_ne!(p.draw_schedule(7), other.draw_schedule(7), "another seed, another schedule");
}

#[test]
fn a_latency_longer_than_the_period_keeps_several_frames_in_flight_in_sim_time() {
    let mut p = pipeline(ClockMode::SimTime, "const:0.035", DeliveryPolicy::Fifo);
    let out = feed(&mut p, 0.0, event(EpisodeKind::Start, 0, 1));
    let [PerceptionOut::Schedule(s)] = out.as_slice() else { panic!("{out:?}") };
    // Frame k+3 is captured before frame k is delivered: three in flight.
    assert!(s.due.windows(4).all(|w| w[3].sample_at < w[0].deliver_at));
    assert!(s.due.iter().all(|d| (d.deliver_at - d.sample_at - 0.035).abs() < 1e-12));
    assert!(timeless_msgs::Message::validate(s).is_ok(), "the plant accepts it");
}

/// Runs a wall-clock pipeline for 0.5 s of plant time: a state every 1 ms, ticks at every deadline.
fn run_wall(p: &mut PerceptionMachine) -> Vec<Observation> {
    feed(p, 0.0, event(EpisodeKind::Start, 0, 1));
    let (mut t, mut obs, mut out) = (0.0, Vec::new(), Vec::new());
    while t < 0.5 {
        out.extend(feed(p, t, state(0, 1, None, t)));
        let next = t + 0.001;
        while let Some(d) = p.deadline().filter(|d| *d < next) {
            p.handle(d.max(t), Event::Tick, &mut out);
            if p.deadline() == Some(d) {
                break;
            }
        }
        t = next;
    }
    for o in out {
        if let PerceptionOut::Obs(o) = o {
            obs.push(o);
        }
    }
    obs
}

#[test]
fn wall_clock_freshest_never_delivers_an_older_frame_after_a_newer_one_and_fifo_delivers_all() {
    // Processing up to four capture periods: several frames in flight, often overtaken.
    let mut fresh = pipeline(ClockMode::WallClock, "uniform:0.0,0.04", DeliveryPolicy::Freshest);
    let delivered = run_wall(&mut fresh);
    assert!(delivered.windows(2).all(|w| w[0].t_capture < w[1].t_capture), "an older frame came after a newer one");
    assert!(fresh.stale_dropped > 5, "dropped {}", fresh.stale_dropped);
    let mut fifo = pipeline(ClockMode::WallClock, "uniform:0.0,0.04", DeliveryPolicy::Fifo);
    let all = run_wall(&mut fifo);
    assert!(all.windows(2).all(|w| w[0].t_capture < w[1].t_capture));
    assert_eq!(fifo.stale_dropped, 0);
    assert!(all.len() > delivered.len(), "fifo {} vs freshest {}", all.len(), delivered.len());
    assert!(all.iter().any(|o| o.latency() > 0.02), "a frame older than two periods was delivered");
}

#[test]
fn an_empirical_latency_file_is_resampled() {
    use clap::Parser;
    #[derive(Debug, Parser)]
    struct Cli {
        #[command(flatten)]
        config: crate::PerceptionConfig,
    }
    let path = std::env::temp_dir().join(format!("latencies-{}.csv", std::process::id()));
    std::fs::write(&path, "latency_s\n0.004\n0.006,camera\n0.012\n").unwrap();
    let cli = Cli::parse_from(["p", &format!("--latency-dist=empirical:{}", path.display())]);
    let dist = cli.config.latency_dist().unwrap().unwrap();
    assert_eq!(dist, LatencyDistribution::Empirical(vec![0.004, 0.006, 0.012]), "header skipped, first column read");
    let mut rng = rand::SeedableRng::seed_from_u64(1);
    let draws: Vec<f64> = (0..300).map(|_| dist.sample::<rand_chacha::ChaCha8Rng>(&mut rng)).collect();
    for v in [0.004, 0.006, 0.012] {
        assert!(draws.contains(&v), "{v} never drawn");
    }
    std::fs::remove_file(path).unwrap();
}
