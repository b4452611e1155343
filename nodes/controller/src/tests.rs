//! Every transition of the controller's machine, without Zenoh.

use timeless_msgs::*;
use timeless_node::{Event, Machine, QueryId};

use crate::{ControllerIn, ControllerMachine, ControllerOut};

fn policy(version: u64, gain: f64, n: usize, std: f64) -> ControllerIn {
    ControllerIn::Policy(PolicyMsg {
        header: Header::new(0, 0.0),
        version,
        kind: PolicyKind::Linear { n, m: 1, bias: false },
        params: vec![gain; n],
        exploration_std: std,
        model: None,
    })
}

fn event(kind: EpisodeKind, episode: u64, attempt: u64, version: u64) -> ControllerIn {
    ControllerIn::Episode(EpisodeEvent {
        header: Header::new(0, 0.0),
        episode,
        attempt,
        kind,
        policy_version: version,
        samples: 0,
    })
}

fn obs(episode: u64, attempt: u64, k: u64, x: Vec<f64>) -> ControllerIn {
    ControllerIn::Obs(Observation {
        header: Header::new(k, 0.1),
        episode,
        attempt,
        t_capture: 0.1,
        x,
        u_applied: vec![0.0],
        xdot: vec![0.0, 0.0],
        t_delivered: 0.11,
    })
}

fn feed(c: &mut ControllerMachine, now: f64, input: ControllerIn) -> Vec<Command> {
    let mut out = Vec::new();
    c.handle(now, Event::Input(input), &mut out);
    out.into_iter()
        .filter_map(|o| match o {
            ControllerOut::Cmd(c) => Some(c),
            ControllerOut::Spec(..) => None,
        })
        .collect()
}

#[test]
fn the_episode_runs_with_the_version_its_start_names() {
    let mut c = ControllerMachine::new(ClockMode::SimTime, 2, 1, 0, 0.05);
    feed(&mut c, 0.0, policy(3, -1.0, 2, 0.0));
    feed(&mut c, 0.0, event(EpisodeKind::Start, 3, 1, 3));
    feed(&mut c, 0.0, policy(4, -2.0, 2, 0.0));
    let cmds = feed(&mut c, 0.0, obs(3, 1, 0, vec![1.0, 2.0]));
    assert_eq!(cmds.len(), 1);
    assert_eq!(cmds[0].u, vec![-3.0], "version 3, not the newer 4");
    assert_eq!((cmds[0].policy_version, cmds[0].obs_seq, cmds[0].t), (3, Some(0), 0.11));
    feed(&mut c, 0.0, event(EpisodeKind::Start, 4, 2, 4));
    assert_eq!(feed(&mut c, 0.0, obs(4, 2, 0, vec![1.0, 2.0]))[0].u, vec![-6.0]);
    assert_eq!(c.rejected(), 0);
}

#[test]
fn sim_time_holds_an_observation_until_its_policy_arrives() {
    let mut c = ControllerMachine::new(ClockMode::SimTime, 2, 1, 0, 0.05);
    feed(&mut c, 0.0, event(EpisodeKind::Start, 0, 1, 0));
    assert!(feed(&mut c, 0.0, obs(0, 1, 0, vec![1.0, 2.0])).is_empty(), "no policy: no command yet");
    let cmds = feed(&mut c, 0.0, policy(0, 0.5, 2, 0.0));
    assert_eq!(cmds.len(), 1, "the held observation is answered when its policy arrives");
    assert_eq!((cmds[0].u.clone(), cmds[0].obs_seq), (vec![1.5], Some(0)));
    assert_eq!(c.rejected(), 0);
}

#[test]
fn sim_time_answers_an_observation_that_overtook_its_start() {
    let mut c = ControllerMachine::new(ClockMode::SimTime, 2, 1, 0, 0.05);
    feed(&mut c, 0.0, policy(0, 0.5, 2, 0.0));
    feed(&mut c, 0.0, event(EpisodeKind::Start, 0, 1, 0));
    assert!(feed(&mut c, 0.0, obs(0, 2, 0, vec![1.0, 2.0])).is_empty(), "the retry's Start is not in yet");
    assert!(feed(&mut c, 0.0, obs(0, 0, 0, vec![1.0, 2.0])).is_empty(), "a stale attempt is not held");
    assert_eq!(c.rejected(), 1);
    let cmds = feed(&mut c, 0.0, event(EpisodeKind::Start, 0, 2, 0));
    assert_eq!((cmds.len(), cmds[0].attempt, cmds[0].u.clone()), (1, 2, vec![1.5]));
    assert_eq!(c.rejected(), 1);
}

#[test]
fn exploration_noise_is_a_function_of_seed_episode_and_observation_only() {
    let run = |seed, attempt| {
        let mut c = ControllerMachine::new(ClockMode::SimTime, 2, 1, seed, 0.05);
        feed(&mut c, 0.0, policy(0, 0.0, 2, 1.0));
        feed(&mut c, 0.0, event(EpisodeKind::Start, 0, attempt, 0));
        (0..3).map(|k| feed(&mut c, 0.0, obs(0, attempt, k, vec![0.0, 0.0]))[0].u[0]).collect::<Vec<_>>()
    };
    assert_eq!(run(1, 1), run(1, 99), "a retried attempt draws the same noise");
    assert_ne!(run(1, 1), run(2, 1));
    let u = run(1, 1);
    assert!(u[0] != u[1] && u.iter().all(|v| v.abs() < 6.0));
}

#[test]
fn foreign_stale_and_wrong_dimension_inputs_are_rejected() {
    let mut c = ControllerMachine::new(ClockMode::SimTime, 2, 1, 0, 0.05);
    feed(&mut c, 0.0, policy(0, 1.0, 2, 0.0));
    feed(&mut c, 0.0, event(EpisodeKind::Start, 0, 1, 0));
    assert!(feed(&mut c, 0.0, obs(0, 0, 0, vec![1.0, 2.0])).is_empty(), "stale attempt");
    assert!(feed(&mut c, 0.0, obs(9, 1, 0, vec![1.0, 2.0])).is_empty(), "foreign episode");
    assert!(feed(&mut c, 0.0, obs(0, 1, 0, vec![1.0])).is_empty(), "wrong dimension");
    feed(&mut c, 0.0, policy(0, 1.0, 3, 0.0));
    feed(&mut c, 0.0, policy(1_000, 1.0, 2, 0.0));
    feed(&mut c, 0.0, event(EpisodeKind::Start, 1_000, 1, 1_000));
    feed(&mut c, 0.0, event(EpisodeKind::Shutdown, 77, 0, 0));
    // The foreign episode 9 is ahead of the gate: held (in case its Start is on the way), not
    // rejected, and never answered.
    assert_eq!(c.rejected(), 6);
    assert!(!c.finished());
    assert_eq!(feed(&mut c, 0.0, obs(0, 1, 0, vec![1.0, 2.0]))[0].u, vec![3.0], "still the run's policy");
    feed(&mut c, 0.0, event(EpisodeKind::Shutdown, 1, 0, 0));
    assert!(c.finished());
}

#[test]
fn a_non_finite_control_becomes_the_safe_command() {
    let mut c = ControllerMachine::new(ClockMode::WallClock, 2, 1, 0, 0.05);
    feed(&mut c, 0.0, policy(0, 1e308, 2, 0.0));
    feed(&mut c, 0.0, event(EpisodeKind::Start, 0, 1, 0));
    assert_eq!(feed(&mut c, 0.0, obs(0, 1, 0, vec![1e308, 1e308]))[0].u, vec![0.0]);
}

#[test]
fn the_wall_clock_watchdog_trips_once_per_silence_and_only_during_an_episode() {
    let mut c = ControllerMachine::new(ClockMode::WallClock, 2, 1, 0, 0.05);
    assert_eq!(c.deadline(), None);
    feed(&mut c, 1.0, event(EpisodeKind::Start, 0, 1, 0));
    assert_eq!(c.deadline(), Some(1.05));
    let cmds = feed(&mut c, 1.02, obs(0, 1, 0, vec![1.0, 2.0]));
    assert_eq!(cmds[0].u, vec![0.0], "no policy yet on the wall clock: zero");
    assert_eq!(c.deadline(), Some(1.07));
    let mut out = Vec::new();
    c.handle(1.07, Event::Tick, &mut out);
    let [ControllerOut::Cmd(safe)] = out.as_slice() else { panic!("{out:?}") };
    assert_eq!((safe.obs_seq, &safe.u), (None, &vec![0.0]));
    assert_eq!(c.deadline(), None, "tripped: once per silence");
    feed(&mut c, 1.2, obs(0, 1, 1, vec![1.0, 2.0]));
    assert_eq!(c.deadline(), Some(1.25));
    feed(&mut c, 1.21, event(EpisodeKind::End, 0, 1, 0));
    assert_eq!(c.deadline(), None, "no watchdog between episodes");
}

#[test]
fn the_safe_command_is_the_plants_control_set_point() {
    let mut c = ControllerMachine::new(ClockMode::WallClock, 2, 1, 0, 0.05).with_safe_command(&[0.75]);
    feed(&mut c, 1.0, event(EpisodeKind::Start, 0, 1, 0));
    let mut out = Vec::new();
    c.handle(1.06, Event::Tick, &mut out);
    let [ControllerOut::Cmd(safe)] = out.as_slice() else { panic!("{out:?}") };
    assert_eq!((safe.obs_seq, &safe.u), (None, &vec![0.75]));
    // A set point of the wrong size is ignored: the safe command stays zero.
    let mut d = ControllerMachine::new(ClockMode::WallClock, 2, 1, 0, 0.05).with_safe_command(&[1.0, 2.0]);
    feed(&mut d, 1.0, event(EpisodeKind::Start, 0, 1, 0));
    let mut out = Vec::new();
    d.handle(1.06, Event::Tick, &mut out);
    let [ControllerOut::Cmd(safe)] = out.as_slice() else { panic!("{out:?}") };
    assert_eq!(safe.u, vec![0.0]);
}

#[test]
fn with_compensation_the_controller_acts_on_the_models_prediction_at_delivery() {
    // ẋ = u (n = m = 1) and u = −x: a stale x = 1 captured at 0.1, delivered at 0.2, after the
    // command u = 2 sent at 0.15, is predicted to 1 + 2·0.05 = 1.1.
    let model = LinearModelMsg { n: 1, m: 1, wx: vec![0.0], wu: vec![1.0], bias: vec![0.0] };
    let policy = |model: Option<LinearModelMsg>| {
        ControllerIn::Policy(PolicyMsg {
            header: Header::new(0, 0.0),
            version: 0,
            kind: PolicyKind::Linear { n: 1, m: 1, bias: false },
            params: vec![-1.0],
            exploration_std: 0.0,
            model,
        })
    };
    let observe = |c: &mut ControllerMachine, seq: u64, t_capture: f64, latency: f64, x: f64| {
        feed(
            c,
            0.0,
            ControllerIn::Obs(Observation {
                header: Header::new(seq, t_capture),
                episode: 0,
                attempt: 1,
                t_capture,
                x: vec![x],
                u_applied: vec![0.0],
                xdot: vec![0.0],
                t_delivered: t_capture + latency,
            }),
        )
    };
    for (compensate, expected) in [(true, -1.1), (false, -1.0)] {
        let mut c = ControllerMachine::new(ClockMode::SimTime, 1, 1, 0, 1.0).with_compensation(compensate);
        feed(&mut c, 0.0, policy(Some(model.clone())));
        feed(&mut c, 0.0, event(EpisodeKind::Start, 0, 1, 0));
        // A first frame, fresh: x = −2 at 0.15 → u = 2 from 0.15 on.
        assert_eq!(observe(&mut c, 0, 0.15, 0.0, -2.0)[0].u, vec![2.0]);
        let cmds = observe(&mut c, 1, 0.1, 0.1, 1.0);
        assert!((cmds[0].u[0] - expected).abs() < 1e-9, "compensate {compensate}: {:?}", cmds[0].u);
    }
    // A policy without a model: no compensation possible, the observed state is used.
    let mut c = ControllerMachine::new(ClockMode::SimTime, 1, 1, 0, 1.0).with_compensation(true);
    feed(&mut c, 0.0, policy(None));
    feed(&mut c, 0.0, event(EpisodeKind::Start, 0, 1, 0));
    observe(&mut c, 0, 0.15, 0.0, -2.0);
    assert_eq!(observe(&mut c, 1, 0.1, 0.1, 1.0)[0].u, vec![-1.0]);
}

#[test]
fn the_spec_answers_with_the_compensation_in_use() {
    for (on, name) in [(false, "none"), (true, "model")] {
        let mut c = ControllerMachine::new(ClockMode::SimTime, 1, 1, 0, 0.05).with_compensation(on);
        let mut out = Vec::new();
        c.handle(0.0, Event::Input(ControllerIn::Spec(QueryId::for_tests(7))), &mut out);
        let [ControllerOut::Spec(q, spec)] = out.as_slice() else { panic!("{out:?}") };
        assert_eq!((*q, spec.compensate.as_str(), spec.watchdog), (QueryId::for_tests(7), name, 0.05));
    }
}
