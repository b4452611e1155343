//! Every transition of the learner's machine, without Zenoh.

use timeless_core::learner::{Learner, LearnerConfig, Method};
use timeless_core::sim::intervals::IntervalDistribution;
use timeless_msgs::*;
use timeless_node::{Event, Machine};

use crate::{LearnerIn, LearnerMachine, LearnerOut, RobotIn};

fn learner(method: Method) -> Learner {
    let mut config = LearnerConfig::new(method, IntervalDistribution::consistent(0.1).unwrap());
    config.policy_steps = 3;
    Learner::new(config, timeless_core::lqr::LqrTask::random(2, 1, 0).unwrap().task_spec(0.01).unwrap()).unwrap()
}

fn machine(episodes: u64) -> LearnerMachine {
    LearnerMachine::new(learner(Method::Ct), ClockMode::SimTime, episodes, 0, 3.0, 1000)
}

fn up(l: &mut LearnerMachine, now: f64, node: &str, is_up: bool) -> Vec<LearnerOut> {
    let mut out = Vec::new();
    l.handle(now, Event::Peer { node: node.into(), up: is_up }, &mut out);
    out
}

/// Everything the machine emits for `input`.
fn feed_all(l: &mut LearnerMachine, now: f64, input: LearnerIn) -> Vec<LearnerOut> {
    let mut out = Vec::new();
    l.handle(now, Event::Input(input), &mut out);
    out
}

/// The same without the learner's reports (checked on their own).
fn feed(l: &mut LearnerMachine, now: f64, input: LearnerIn) -> Vec<LearnerOut> {
    feed_all(l, now, input).into_iter().filter(|o| !matches!(o, LearnerOut::Report(_))).collect()
}

/// The attempt a Start names, checking the policy came first.
fn started(out: &[LearnerOut]) -> (u64, u64, u64) {
    match out {
        [LearnerOut::Policy(p), LearnerOut::Episode(e)] if e.kind == EpisodeKind::Start => {
            assert_eq!(p.version, e.policy_version, "the policy is published before the Start that names it");
            (e.episode, e.attempt, e.policy_version)
        }
        other => panic!("expected policy + Start, got {other:?}"),
    }
}

fn obs(episode: u64, attempt: u64, k: u64) -> LearnerIn {
    let t = 0.1 * k as f64;
    LearnerIn::Robot(
        0,
        RobotIn::Obs(Observation {
            header: Header::new(k, t),
            episode,
            attempt,
            t_capture: t,
            x: vec![1.0 + t, (3.0 * t).sin()],
            u_applied: vec![(7.0 * t).cos()],
            xdot: vec![0.5 - t, 2.0 * t],
            t_delivered: t,
        }),
    )
}

fn cmd(episode: u64, attempt: u64, k: u64) -> LearnerIn {
    LearnerIn::Robot(
        0,
        RobotIn::Cmd(Command {
            header: Header::new(k, 0.0),
            episode,
            attempt,
            obs_seq: Some(k),
            t: 0.1 * k as f64,
            u: vec![(7.0 * k as f64 * 0.1).cos()],
            policy_version: 0,
        }),
    )
}

fn end(episode: u64, attempt: u64, samples: u64) -> LearnerIn {
    LearnerIn::Robot(
        0,
        RobotIn::Episode(EpisodeEvent {
            header: Header::new(0, 1.0),
            episode,
            attempt,
            kind: EpisodeKind::End,
            policy_version: 0,
            samples,
        }),
    )
}

fn eval(version: u64) -> LearnerIn {
    let evaluation = timeless_core::eval::Evaluation { cost: 2.0, max_deviation: None, success_rate: None };
    let refs = timeless_record::References {
        optimum: Some(1.0),
        static_optimum: Some(1.5),
        zero_cost: Some(4.0),
        reference_cost: Some(1.0),
    };
    LearnerIn::Eval(timeless_node::wire::eval_msg(Header::new(0, 0.0), version, &evaluation, &refs, None))
}

fn all_up(l: &mut LearnerMachine) -> (u64, u64, u64) {
    assert!(up(l, 0.0, "plant", true).is_empty());
    assert!(up(l, 0.0, "perception", true).is_empty());
    assert!(up(l, 0.0, "viz", true).is_empty(), "a node the episode does not need changes nothing");
    started(&up(l, 0.0, "controller", true))
}

/// Feeds a whole attempt's samples and its End; returns the last output.
fn collect(l: &mut LearnerMachine, episode: u64, attempt: u64, samples: u64) -> Vec<LearnerOut> {
    let mut last = Vec::new();
    for k in 0..samples {
        assert!(feed(l, 0.1, obs(episode, attempt, k)).is_empty());
        last = feed(l, 0.1, cmd(episode, attempt, k));
    }
    assert!(last.is_empty());
    feed(l, 0.2, end(episode, attempt, samples))
}

#[test]
fn an_episode_goes_start_collect_train_policy_eval_checkpoint_next_start() {
    let mut l = machine(2);
    let (e, a, v) = all_up(&mut l);
    assert_eq!((e, v), (0, 0));
    for k in 0..7 {
        feed(&mut l, 0.1, obs(e, a, k));
        feed(&mut l, 0.1, cmd(e, a, k));
    }
    feed(&mut l, 0.1, obs(e, a, 7));
    let all = feed_all(&mut l, 0.1, cmd(e, a, 7));
    assert!(all.is_empty(), "nothing before the End");
    let all = feed_all(&mut l, 0.2, end(e, a, 8));
    let Some(LearnerOut::Report(report)) = all.first() else { panic!("a report first: {all:?}") };
    assert_eq!((report.episode, report.policy_version), (0, 1));
    let error = report.model_error.expect("a model error");
    assert!((error - 1.0).abs() < 1e-12, "the zero prior predicts nothing of ẋ: {error}");
    let phases = report.phases.expect("the report says where the update's time went");
    let parts = phases.fit + phases.policy + phases.selection;
    // One clock reading ends the selection and the total: equal up to the sum's rounding.
    assert!(
        (parts - report.train_seconds).abs() <= 1e-12 * report.train_seconds,
        "{phases:?} of {}",
        report.train_seconds
    );
    assert!(phases.prepare > 0.0 && phases.policy > 0.0, "{phases:?}");
    let out: Vec<LearnerOut> = all.into_iter().skip(1).collect();
    let [LearnerOut::Policy(p)] = out.as_slice() else { panic!("{out:?}") };
    assert_eq!(p.version, 1);
    assert!(p.params.iter().any(|&w| w != 0.0), "the policy trained");
    assert!(feed(&mut l, 0.3, eval(7)).is_empty(), "another version's evaluation is not ours");
    let out = feed(&mut l, 0.3, eval(1));
    let [LearnerOut::Completed(done), rest @ ..] = out.as_slice() else { panic!("{out:?}") };
    assert_eq!((done.row.episode, done.row.samples, done.row.attempts, done.version), (0, Some(8), Some(1), 1));
    assert_eq!(done.row.eval_cost, 2.0);
    assert_eq!(done.transitions.len(), 8, "CT keeps every sample");
    let steps = done.row.policy_steps.expect("a tally").steps as u64;
    assert_eq!((done.row.phases, phases.policy_steps), (Some(phases), steps), "the row records the report's phases");
    assert_eq!(done.snapshot.episodes, 1);
    let (e, a2, v) = started(rest);
    assert_eq!((e, v), (1, 1));
    assert_ne!(a2, a);
    collect(&mut l, 1, a2, 8);
    let out = feed(&mut l, 0.5, eval(2));
    assert!(
        matches!(&out[..], [LearnerOut::Completed(_), LearnerOut::Episode(s)] if s.kind == EpisodeKind::Shutdown && s.episode == 2),
        "{out:?}"
    );
    assert!(l.finished());
    assert_eq!(l.rejected(), 0);
}

#[test]
fn messages_of_other_attempts_and_episodes_are_rejected_and_duplicates_ignored() {
    let mut l = machine(3);
    let (e, a, _) = all_up(&mut l);
    assert!(feed(&mut l, 0.1, obs(e, a + 5, 0)).is_empty());
    assert!(feed(&mut l, 0.1, obs(e + 9, a, 0)).is_empty());
    assert!(feed(&mut l, 0.1, cmd(e, a - 1, 0)).is_empty());
    assert!(feed(&mut l, 0.1, end(e + 1, a, 8)).is_empty());
    let mut wide = obs(e, a, 0);
    if let LearnerIn::Robot(0, RobotIn::Obs(o)) = &mut wide {
        o.x.push(0.0);
    }
    assert!(feed(&mut l, 0.1, wide).is_empty(), "wrong dimension");
    let mut wide = cmd(e, a, 0);
    if let LearnerIn::Robot(0, RobotIn::Cmd(c)) = &mut wide {
        c.u.push(0.0);
    }
    assert!(feed(&mut l, 0.1, wide).is_empty(), "wrong dimension");
    assert_eq!(l.rejected(), 6);
    for _ in 0..3 {
        feed(&mut l, 0.1, obs(e, a, 0));
    }
    // End counts 2 samples: one observation (three times) is not enough.
    assert!(feed(&mut l, 0.1, end(e, a, 2)).is_empty());
    assert!(feed(&mut l, 0.1, cmd(e, a, 0)).is_empty());
    feed(&mut l, 0.1, obs(e, a, 1));
    let out = feed(&mut l, 0.1, cmd(e, a, 1));
    assert!(matches!(&out[..], [LearnerOut::Policy(p)] if p.version == 1), "{out:?}");
}

#[test]
fn a_stalled_attempt_is_retried_and_the_old_attempt_no_longer_counts() {
    let mut l = machine(3);
    let (e, a, _) = all_up(&mut l);
    feed(&mut l, 1.0, obs(e, a, 0));
    assert_eq!(l.deadline(), Some(4.0), "retry_after after the last progress");
    let mut out = Vec::new();
    l.handle(3.9, Event::Tick, &mut out);
    assert!(out.is_empty());
    l.handle(4.0, Event::Tick, &mut out);
    let (e2, a2, v2) = started(&out);
    assert_eq!((e2, v2), (e, 0));
    assert_ne!(a2, a);
    assert!(feed(&mut l, 4.1, obs(e, a, 1)).is_empty());
    assert_eq!(l.rejected(), 1);
    let out = collect(&mut l, e, a2, 4);
    assert!(matches!(&out[..], [LearnerOut::Policy(_)]));
}

#[test]
fn a_node_that_goes_away_pauses_the_episode_until_it_is_back_then_the_episode_is_retried() {
    let mut l = machine(3);
    let (e, a, _) = all_up(&mut l);
    feed(&mut l, 0.1, obs(e, a, 0));
    assert!(up(&mut l, 0.2, "controller", false).is_empty());
    assert_eq!(l.deadline(), None, "no retry while a needed node is missing");
    let (e2, a2, _) = started(&up(&mut l, 100.5, "controller", true));
    assert_eq!(e2, e);
    assert_ne!(a2, a);
}

#[test]
fn a_missing_evaluation_is_asked_for_again() {
    let mut l = machine(3);
    let (e, a, _) = all_up(&mut l);
    collect(&mut l, e, a, 5);
    assert_eq!(l.deadline(), Some(2.2));
    let mut out = Vec::new();
    l.handle(2.2, Event::Tick, &mut out);
    assert!(matches!(&out[..], [LearnerOut::Policy(p)] if p.version == 1), "{out:?}");
    up(&mut l, 2.5, "plant", false);
    let out = up(&mut l, 2.6, "plant", true);
    assert!(matches!(&out[..], [LearnerOut::Policy(p)] if p.version == 1), "a restarted plant is asked again");
}

#[test]
fn wall_clock_waits_briefly_for_commands_still_in_flight_after_the_end() {
    let mut l = LearnerMachine::new(learner(Method::Dt), ClockMode::WallClock, 3, 0, 3.0, 1000);
    let (e, a, _) = all_up(&mut l);
    for k in 0..6 {
        feed(&mut l, 0.1, obs(e, a, k));
        if k != 3 {
            feed(&mut l, 0.1, cmd(e, a, k));
        }
    }
    assert!(feed(&mut l, 1.0, end(e, a, 6)).is_empty());
    assert!((l.deadline().unwrap() - 1.2).abs() < 1e-12);
    let mut out = Vec::new();
    l.handle(1.2, Event::Tick, &mut out);
    out.retain(|o| !matches!(o, LearnerOut::Report(_)));
    assert!(matches!(&out[..], [LearnerOut::Policy(_)]), "{out:?}");
}

#[test]
fn a_resumed_learner_continues_exactly_where_the_first_stopped() {
    // Episode 0 on one machine; its snapshot and buffer restored into a fresh one; episode 1 on both.
    let mut a = machine(3);
    let (e, at, _) = all_up(&mut a);
    collect(&mut a, e, at, 8);
    let out = feed(&mut a, 0.3, eval(1));
    let LearnerOut::Completed(done) = &out[0] else { panic!() };
    let mut resumed = learner(Method::Ct);
    resumed.resume(done.snapshot.clone(), done.transitions.clone()).unwrap();
    let mut b = LearnerMachine::new(resumed, ClockMode::SimTime, 3, 1, 3.0, 5000);
    let (e_b, at_b, v_b) = all_up(&mut b);
    assert_eq!((e_b, v_b), (1, 1));
    let (_, at_a, _) = started(&out[1..]);
    let pa = collect(&mut a, 1, at_a, 8);
    let pb = collect(&mut b, 1, at_b, 8);
    let (LearnerOut::Policy(pa), LearnerOut::Policy(pb)) = (&pa[0], &pb[0]) else { panic!() };
    assert_eq!(pa.params, pb.params, "bit for bit");
}

#[test]
fn wall_clock_trains_on_what_arrived_when_an_observation_was_lost() {
    let mut l = LearnerMachine::new(learner(Method::Ct), ClockMode::WallClock, 3, 0, 3.0, 1000);
    let (e, a, _) = all_up(&mut l);
    for k in [0, 1, 2, 4, 5] {
        feed(&mut l, 0.1, obs(e, a, k));
        feed(&mut l, 0.1, cmd(e, a, k));
    }
    assert!(feed(&mut l, 1.0, end(e, a, 6)).is_empty(), "6 delivered, 5 arrived: wait out the grace");
    let mut out = Vec::new();
    l.handle(1.2, Event::Tick, &mut out);
    out.retain(|o| !matches!(o, LearnerOut::Report(_)));
    assert!(matches!(&out[..], [LearnerOut::Policy(p)] if p.version == 1), "{out:?}");
    assert_eq!(l.deadline(), Some(3.2), "now waiting for the evaluation, not spinning");
}
