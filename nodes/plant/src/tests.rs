//! Every transition of the plant's machine, without Zenoh.

use timeless_core::lqr::LqrTask;
use timeless_core::sim::simulator::{LqrSimulator, Simulator};
use timeless_msgs::*;
use timeless_node::{Event, Machine, QueryId};

use crate::{Job, PlantIn, PlantMachine, PlantOut};

fn sim_plant() -> PlantMachine {
    let task = LqrTask::random(2, 1, 3).unwrap();
    let sim = LqrSimulator::new(task.clone(), 0.1).unwrap();
    PlantMachine::new(Box::new(sim), Some(std::sync::Arc::new(task)), ClockMode::SimTime, 5, 1000.0)
}

fn start(episode: u64, attempt: u64, version: u64) -> PlantIn {
    PlantIn::Episode(EpisodeEvent {
        header: Header::new(0, 0.0),
        episode,
        attempt,
        kind: EpisodeKind::Start,
        policy_version: version,
        samples: 0,
    })
}

fn schedule(episode: u64, attempt: u64) -> PlantIn {
    let due = (0..4).map(|k| Due { index: k, sample_at: 0.2 * k as f64, deliver_at: 0.2 * k as f64 }).collect();
    PlantIn::Schedule(Schedule { header: Header::new(0, 0.0), episode, attempt, due })
}

fn cmd(episode: u64, attempt: u64, k: u64, u: f64) -> PlantIn {
    PlantIn::Cmd(Command {
        header: Header::new(0, 0.0),
        episode,
        attempt,
        obs_seq: Some(k),
        t: 0.0,
        u: vec![u],
        policy_version: 0,
    })
}

fn feed(p: &mut PlantMachine, now: f64, input: PlantIn) -> Vec<PlantOut> {
    let mut out = Vec::new();
    p.handle(now, Event::Input(input), &mut out);
    out
}

fn states(out: &[PlantOut]) -> Vec<PlantState> {
    out.iter().filter_map(|o| if let PlantOut::State(s) = o { Some(s.clone()) } else { None }).collect()
}

#[test]
fn sim_time_pushes_each_due_sample_once_its_commands_are_in_then_the_final_state() {
    let mut p = sim_plant();
    assert!(feed(&mut p, 0.0, start(0, 1, 0)).is_empty());
    let out = feed(&mut p, 0.0, schedule(0, 1));
    let s = states(&out);
    assert_eq!(s.len(), 1);
    assert_eq!((s[0].index, s[0].t), (Some(0), 0.0));
    // The same plant stepped by hand: x0 from the seeded stream, commands held 0.2 s each.
    let mut reference = LqrSimulator::new(LqrTask::random(2, 1, 3).unwrap(), 0.1).unwrap();
    reference.reset(&s[0].x);
    for k in 0..4u64 {
        let out = feed(&mut p, 0.0, cmd(0, 1, k, 0.5 - k as f64));
        let s = states(&out);
        assert_eq!(s.len(), 1, "one state per command");
        reference.set_control(&[0.5 - k as f64]);
        reference.advance(if k < 3 { 0.2 } else { 1.0 - 0.6 }).unwrap();
        assert_eq!(s[0].index, if k < 3 { Some(k + 1) } else { None });
        assert!((s[0].t - if k < 3 { 0.2 * (k + 1) as f64 } else { 1.0 }).abs() < 1e-12);
        for (a, b) in s[0].x.iter().zip(reference.state()) {
            assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        }
    }
    assert_eq!(p.rejected(), 0);
}

#[test]
fn a_schedule_that_arrives_before_its_start_is_kept() {
    let mut p = sim_plant();
    feed(&mut p, 0.0, start(0, 1, 0));
    assert!(feed(&mut p, 0.0, schedule(1, 2)).is_empty(), "next episode's schedule: kept, not used yet");
    let s = states(&feed(&mut p, 0.0, start(1, 2, 1)));
    assert_eq!(s.len(), 1);
    assert_eq!((s[0].episode, s[0].attempt, s[0].index), (1, 2, Some(0)));
}

#[test]
fn wrong_episode_stale_attempt_wrong_dimension_and_out_of_order_commands_are_rejected() {
    let mut p = sim_plant();
    feed(&mut p, 0.0, start(0, 1, 0));
    feed(&mut p, 0.0, schedule(0, 1));
    assert!(feed(&mut p, 0.0, cmd(7, 1, 0, 1.0)).is_empty());
    assert!(feed(&mut p, 0.0, cmd(0, 0, 0, 1.0)).is_empty(), "stale attempt");
    assert!(feed(&mut p, 0.0, cmd(0, 1, 2, 1.0)).is_empty(), "sample 2 was never published");
    let mut wide = cmd(0, 1, 0, 1.0);
    if let PlantIn::Cmd(c) = &mut wide {
        c.u.push(2.0);
    }
    assert!(feed(&mut p, 0.0, wide).is_empty());
    assert_eq!(p.rejected(), 4);
    assert_eq!(states(&feed(&mut p, 0.0, cmd(0, 1, 0, 1.0))).len(), 1, "the right command still works");
    assert!(feed(&mut p, 0.0, cmd(0, 1, 0, 1.0)).is_empty(), "a re-sent command is not applied twice");
    assert_eq!(p.rejected(), 4);
}

#[test]
fn a_retry_resets_to_the_same_initial_state_and_drops_the_old_attempt() {
    let mut p = sim_plant();
    feed(&mut p, 0.0, start(3, 1, 3));
    let first = states(&feed(&mut p, 0.0, schedule(3, 1)));
    feed(&mut p, 0.0, cmd(3, 1, 0, 4.0));
    feed(&mut p, 0.0, start(3, 2, 3));
    let again = states(&feed(&mut p, 0.0, schedule(3, 2)));
    assert_eq!(first[0].x, again[0].x, "x0 depends on the episode only");
    assert!(feed(&mut p, 0.0, cmd(3, 1, 0, 4.0)).is_empty());
    assert_eq!(p.rejected(), 1);
}

#[test]
fn foreign_starts_and_shutdowns_are_rejected_and_a_real_shutdown_finishes() {
    let mut p = sim_plant();
    let shutdown = |episode| {
        PlantIn::Episode(EpisodeEvent {
            header: Header::new(0, 0.0),
            episode,
            attempt: 0,
            kind: EpisodeKind::Shutdown,
            policy_version: 0,
            samples: 0,
        })
    };
    feed(&mut p, 0.0, shutdown(0));
    assert!(!p.finished(), "a node that follows no episode ignores Shutdown");
    feed(&mut p, 0.0, start(2, 1, 2));
    feed(&mut p, 0.0, start(1_000_000, 1, 2));
    feed(&mut p, 0.0, shutdown(99));
    assert_eq!(p.rejected(), 3);
    assert!(!p.finished());
    feed(&mut p, 0.0, shutdown(3));
    assert!(p.finished());
}

/// A linear policy u = −0.5·Σx of version `version` for a state of dimension `n`.
fn linear_policy(version: u64, n: usize) -> PlantIn {
    PlantIn::Policy(PolicyMsg {
        header: Header::new(0, 0.0),
        version,
        kind: PolicyKind::Linear { n, m: 1, bias: false },
        params: vec![-0.5; n],
        exploration_std: 0.0,
        model: None,
    })
}

#[test]
fn a_plant_without_evaluation_computes_no_references_and_scores_nothing() {
    let mut p = sim_plant().without_evaluation();
    let mut out = Vec::new();
    p.handle(0.0, Event::Start, &mut out);
    assert!(out.is_empty(), "no references job: {out:?}");
    assert!(feed(&mut p, 0.0, linear_policy(0, 2)).is_empty(), "no evaluation job");
}

#[test]
fn policies_are_evaluated_off_the_loop_cached_and_checked() {
    let mut p = sim_plant();
    let mut out = Vec::new();
    p.handle(0.0, Event::Start, &mut out);
    let refs_job = match out.pop() {
        Some(PlantOut::Job(job)) => job,
        other => panic!("expected the references job, got {other:?}"),
    };
    let policy = linear_policy;
    let out = feed(&mut p, 0.0, policy(0, 2));
    let PlantOut::Job(job) = out.into_iter().next().expect("an evaluation job") else { panic!() };
    let evaluated = (job.0)();
    assert!(feed(&mut p, 0.0, evaluated).is_empty(), "no eval before the references are known");
    let out = feed(&mut p, 0.0, (refs_job.0)());
    let Some(PlantOut::Eval(e)) = out.first() else { panic!("{out:?}") };
    assert_eq!(e.policy_version, 0);
    let (opt, st) = (e.optimum.unwrap(), e.static_optimum.unwrap());
    assert!(opt <= st && st <= e.eval_cost.max(st) && e.reference_cost == Some(opt));
    let again = feed(&mut p, 0.0, policy(0, 2));
    assert!(matches!(again.as_slice(), [PlantOut::Eval(_)]), "a re-sent policy is answered from the cache");
    assert!(feed(&mut p, 0.0, policy(1, 3)).is_empty(), "wrong dimension");
    feed(&mut p, 0.0, start(0, 1, 0));
    assert!(feed(&mut p, 0.0, policy(5, 2)).is_empty(), "a version that is not this run's");
    assert_eq!(p.rejected(), 2);
    let out = feed(&mut p, 0.0, PlantIn::Spec(QueryId::for_tests(1)));
    assert!(matches!(&out[..], [PlantOut::Spec(_, s)] if s.n == 2 && s.m == 1 && s.mode == ClockMode::SimTime));
}

#[test]
fn wall_clock_ticks_publish_the_state_until_t_and_commands_apply_on_arrival() {
    let sim = LqrSimulator::new(LqrTask::random(2, 1, 3).unwrap(), 0.1).unwrap().with_time_quantum(1e-6).unwrap();
    let mut p = PlantMachine::new(Box::new(sim), None, ClockMode::WallClock, 5, 100.0);
    assert_eq!(p.deadline(), None);
    feed(&mut p, 10.0, start(0, 1, 0));
    assert_eq!(p.deadline(), Some(10.0));
    let mut out = Vec::new();
    p.handle(10.0, Event::Tick, &mut out);
    assert_eq!(states(&out).len(), 1);
    assert!((p.deadline().unwrap() - 10.01).abs() < 1e-12);
    let mut c = cmd(0, 1, 0, 1.0);
    if let PlantIn::Cmd(c) = &mut c {
        c.t = 0.25;
    }
    assert!(feed(&mut p, 10.3, c).is_empty());
    assert!((p.delays[0] - 0.05).abs() < 1e-9);
    let mut out = Vec::new();
    p.handle(11.5, Event::Tick, &mut out);
    let s = states(&out);
    assert_eq!(s[0].t, 1.0, "clamped at T");
    assert_eq!(s[0].u, vec![1.0]);
    assert_eq!(p.deadline(), None, "the episode is over");
}

/// The quick references (J*, J(0)) come from their own job, so a policy's evaluation is
/// published before the best static gain is known; the complete ones then neither re-send it nor
/// give way to a quick answer that comes late.
#[test]
fn the_first_evaluation_waits_only_for_the_quick_references() {
    let mut p = sim_plant();
    let mut out = Vec::new();
    p.handle(0.0, Event::Start, &mut out);
    let jobs: Vec<Job> = out
        .into_iter()
        .map(|o| match o {
            PlantOut::Job(job) => job,
            other => panic!("expected the references jobs, got {other:?}"),
        })
        .collect();
    let [quick, complete]: [Job; 2] = jobs.try_into().expect("a quick and a complete references job");
    let (quick, complete) = ((quick.0)(), (complete.0)());
    let PlantIn::References { refs: Ok(quick_refs), seconds } = quick else { panic!("{quick:?}") };
    assert!(quick_refs.static_optimum.is_none() && quick_refs.optimum.is_some() && seconds >= 0.0);
    let quick = || PlantIn::References { refs: Ok(quick_refs), seconds };
    let policy = || linear_policy(0, 2);
    let out = feed(&mut p, 0.0, policy());
    let PlantOut::Job(job) = out.into_iter().next().expect("an evaluation job") else { panic!() };
    assert!(feed(&mut p, 0.0, (job.0)()).is_empty(), "no references yet");
    let out = feed(&mut p, 0.0, quick());
    let [PlantOut::Eval(first)] = out.as_slice() else { panic!("{out:?}") };
    assert!(first.optimum.is_some() && first.static_optimum.is_none() && first.references_seconds.is_some());
    assert!(feed(&mut p, 0.0, complete).is_empty(), "the evaluation is not sent twice");
    assert!(feed(&mut p, 0.0, quick()).is_empty(), "a late quick answer changes nothing");
    let out = feed(&mut p, 0.0, policy());
    let [PlantOut::Eval(again)] = out.as_slice() else { panic!("{out:?}") };
    assert_eq!(again.optimum, first.optimum);
    assert!(again.static_optimum.is_some(), "asked again, it carries the complete references");
}

/// An exact simulator that logs what it is asked to prepare and to advance by.
struct Logged {
    sim: LqrSimulator,
    log: std::sync::Arc<std::sync::Mutex<Vec<(bool, f64)>>>,
}

impl Simulator for Logged {
    fn name(&self) -> &str {
        self.sim.name()
    }
    fn spec(&self) -> &timeless_core::sim::task::TaskSpec {
        self.sim.spec()
    }
    fn set_nominal_dt(&mut self, dt: f64) {
        self.sim.set_nominal_dt(dt)
    }
    fn reset(&mut self, x0: &[f64]) {
        self.sim.reset(x0)
    }
    fn set_control(&mut self, u: &[f64]) {
        self.sim.set_control(u)
    }
    fn advance(&mut self, h: f64) -> timeless_core::Result<()> {
        if h > 0.0 {
            self.log.lock().unwrap().push((false, h));
        }
        self.sim.advance(h)
    }
    fn prepare(&mut self, h: f64) {
        if h > 0.0 {
            self.log.lock().unwrap().push((true, h));
        }
        self.sim.prepare(h)
    }
    fn state(&self) -> &[f64] {
        self.sim.state()
    }
    fn control(&self) -> &[f64] {
        self.sim.control()
    }
    fn derivative(&self) -> Vec<f64> {
        self.sim.derivative()
    }
}

#[test]
fn work_ahead_prepares_exactly_the_intervals_the_next_command_steps_by_and_changes_no_state() {
    // Deliveries that fall before, on and after the next sample time, so a round holds zero,
    // one or two deliveries.
    let at = [(0.0, 0.05), (0.1, 0.25), (0.2, 0.27), (0.3, 0.3), (0.45, 0.61)];
    let due: Vec<Due> =
        at.iter().enumerate().map(|(k, &(s, d))| Due { index: k as u64, sample_at: s, deliver_at: d }).collect();
    let task = LqrTask::random(2, 1, 3).unwrap();
    let log = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let logged = Logged { sim: LqrSimulator::new(task.clone(), 0.1).unwrap(), log: log.clone() };
    let mut ahead = PlantMachine::new(Box::new(logged), None, ClockMode::SimTime, 5, 1000.0);
    let mut plain = sim_plant();
    let sched =
        || PlantIn::Schedule(Schedule { header: Header::new(0, 0.0), episode: 0, attempt: 1, due: due.clone() });
    let mut inputs = vec![start(0, 1, 0), sched()];
    inputs.extend((0..at.len() as u64).map(|k| cmd(0, 1, k, 0.3 * k as f64 - 0.5)));
    let mut rounds = 0;
    for input in inputs {
        let again = match &input {
            PlantIn::Episode(_) => start(0, 1, 0),
            PlantIn::Schedule(_) => sched(),
            PlantIn::Cmd(c) => cmd(0, 1, c.obs_seq.unwrap(), c.u[0]),
            _ => unreachable!(),
        };
        let prepared: Vec<f64> = log.lock().unwrap().drain(..).filter(|e| e.0).map(|e| e.1).collect();
        let (a, b) = (feed(&mut ahead, 0.0, input), feed(&mut plain, 0.0, again));
        let advanced: Vec<f64> = log.lock().unwrap().drain(..).map(|e| e.1).collect();
        if !prepared.is_empty() {
            assert_eq!(
                prepared.iter().map(|h| h.to_bits()).collect::<Vec<_>>(),
                advanced.iter().map(|h| h.to_bits()).collect::<Vec<_>>(),
                "round {rounds}: prepared {prepared:?}, stepped {advanced:?}"
            );
            rounds += 1;
        }
        let (sa, sb) = (states(&a), states(&b));
        assert_eq!(sa.len(), sb.len());
        for (x, y) in sa.iter().zip(&sb) {
            assert_eq!((x.index, &x.x), (y.index, &y.x));
        }
        ahead.work_ahead();
    }
    // One round per command (the last one to T).
    assert_eq!(rounds, at.len());
}
