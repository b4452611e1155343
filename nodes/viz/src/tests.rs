//! The viz machine's transitions, without a viewer.

use timeless_msgs::*;
use timeless_node::{Event, Machine};

use crate::{histogram, Record, RobotIn, VizIn, VizMachine, BINS};

fn one(input: RobotIn) -> VizIn {
    VizIn::Robot(None, input)
}

fn state(episode: u64, t: f64) -> VizIn {
    state_of(None, episode, t)
}

fn state_of(robot: Option<u64>, episode: u64, t: f64) -> VizIn {
    VizIn::Robot(
        robot,
        RobotIn::State(PlantState {
            header: Header::new(0, t),
            episode,
            attempt: 1,
            index: None,
            t,
            x: vec![t, -t, 0.5],
            u: vec![1.0],
            xdot: vec![0.0; 3],
        }),
    )
}

fn feed(v: &mut VizMachine, input: VizIn) -> Vec<Record> {
    let mut out = Vec::new();
    v.handle(0.0, Event::Input(input), &mut out);
    out
}

#[test]
fn states_become_one_series_per_component_and_episode_styled_once() {
    let mut v = VizMachine::new();
    let first = feed(&mut v, state(2, 0.0));
    let styles = first.iter().filter(|r| matches!(r, Record::Style { .. })).count();
    assert_eq!(styles, 4, "x0, x1, x2, u0 styled once");
    let paths: Vec<&str> = first
        .iter()
        .filter_map(|r| if let Record::Scalar { path, .. } = r { Some(path.as_str()) } else { None })
        .collect();
    assert_eq!(paths, ["state/ep002/x0", "state/ep002/x1", "state/ep002/x2", "control/ep002/u0"]);
    assert!(first.iter().any(|r| matches!(r, Record::Strip { path, .. } if path == "phase/ep002")));
    let second = feed(&mut v, state(2, 0.01));
    assert!(second.iter().all(|r| !matches!(r, Record::Style { .. })), "styles are logged once");
    let other = feed(&mut v, state(3, 0.0));
    assert!(other.iter().any(|r| matches!(r, Record::Scalar { path, .. } if path == "state/ep003/x0")));
}

#[test]
fn an_episode_end_logs_the_interval_histogram_and_the_whole_phase_portrait() {
    let mut v = VizMachine::new();
    for k in 0..5 {
        feed(&mut v, state(0, 0.01 * k as f64));
        let out = feed(
            &mut v,
            one(RobotIn::Obs(Observation {
                header: Header::new(k, 0.0),
                episode: 0,
                attempt: 1,
                t_capture: 0.01 * k as f64 * (1.0 + 0.3 * (k % 2) as f64),
                x: vec![0.0; 3],
                u_applied: vec![0.0],
                xdot: vec![0.0; 3],
                t_delivered: 0.01 * k as f64 * (1.0 + 0.3 * (k % 2) as f64) + 0.001,
            })),
        );
        assert_eq!(out.iter().filter(|r| matches!(r, Record::Scalar { .. })).count(), if k == 0 { 1 } else { 2 });
        let styles = out.iter().filter(|r| matches!(r, Record::Style { .. })).count();
        assert_eq!(styles, if k < 2 { 1 } else { 0 }, "latency, then interval, styled once");
    }
    let end = EpisodeEvent {
        header: Header::new(0, 1.0),
        episode: 0,
        attempt: 1,
        kind: EpisodeKind::End,
        policy_version: 0,
        samples: 5,
    };
    let out = feed(&mut v, one(RobotIn::Episode(end)));
    let Some(Record::Bars { counts, .. }) = out.iter().find(|r| matches!(r, Record::Bars { .. })) else {
        panic!("{out:?}")
    };
    assert_eq!(counts.iter().sum::<f64>(), 4.0, "one count per interval");
    assert!(out.iter().any(|r| matches!(r, Record::Strip { points, .. } if points.len() == 5)));
}

#[test]
fn evaluations_policies_and_node_events_are_logged() {
    let mut v = VizMachine::new();
    let eval = Eval {
        header: Header::new(0, 0.0),
        episode: 4,
        policy_version: 5,
        eval_cost: 2.0,
        optimum: Some(1.0),
        static_optimum: Some(1.5),
        zero_cost: Some(9.0),
        reference_cost: Some(1.0),
        max_deviation: None,
        success_rate: None,
        eval_latency: None,
        eval_latency_se: None,
        eval_latency_compensated: None,
        eval_no_latency: None,
        method: String::new(),
        references_seconds: None,
    };
    let out = feed(&mut v, VizIn::Eval(eval));
    let costs: Vec<(&str, f64)> = out
        .iter()
        .filter_map(|r| if let Record::Scalar { path, value, .. } = r { Some((path.as_str(), *value)) } else { None })
        .collect();
    assert_eq!(costs, [("cost/eval", 2.0), ("cost/optimum", 1.0), ("cost/static_optimum", 1.5)]);
    let mut out = Vec::new();
    v.handle(0.0, Event::Peer { node: "plant".into(), up: false }, &mut out);
    assert!(matches!(&out[..], [Record::Text { text, .. }] if text == "node plant down"));
}

#[test]
fn the_histogram_counts_every_interval_in_its_bins() {
    let counts = histogram(&[0.005, 0.01, 0.015, 0.02, 1.0]);
    assert_eq!(counts.len(), BINS);
    assert_eq!(counts.iter().sum::<f64>(), 5.0);
    assert_eq!(counts[BINS - 1], 1.0, "outliers land in the last bin");
}

#[test]
fn the_learners_report_becomes_the_model_error_and_ensemble_spread_curves() {
    let mut v = VizMachine::new();
    let report = |model_error, model_spread| {
        VizIn::Report(LearnerReport {
            header: Header::new(0, 0.0),
            episode: 3,
            policy_version: 4,
            model_error,
            train_seconds: 0.01,
            model_spread,
            phases: None,
        })
    };
    let out = feed(&mut v, report(Some(0.25), Some(0.04)));
    assert!(out.iter().any(|r| matches!(r, Record::Scalar { path, value, stamp }
        if path == "model/prediction_error" && *value == 0.25 && stamp.episode == 3)));
    assert!(out.iter().any(|r| matches!(r, Record::Scalar { path, value, .. }
        if path == "model/ensemble_spread" && *value == 0.04)));
    assert!(feed(&mut v, report(None, None)).is_empty(), "no error, nothing logged");
}

#[test]
fn a_cart_pole_a_pendulum_and_an_acrobot_are_drawn_and_their_series_carry_the_plant_names() {
    let spec = PlantSpec {
        header: Header::new(0, 0.0),
        n: 4,
        m: 1,
        horizon: 3.0,
        q: vec![0.0; 16],
        r: vec![1.0],
        x_star: vec![0.0; 4],
        u_star: vec![0.0],
        x0: X0Distribution::Uniform { low: vec![-0.1; 4], high: vec![0.1; 4] },
        dt: 0.02,
        simulator: "mujoco-cartpole".into(),
        mode: ClockMode::SimTime,
        state_names: ["p", "theta", "p_dot", "theta_dot"].map(String::from).to_vec(),
        control_names: vec!["force".into()],
        u_max: None,
        region: None,
        robot: None,
        periodic: None,
    };
    let mut v = VizMachine::for_plant(&spec);
    let s = PlantState {
        header: Header::new(0, 0.5),
        episode: 1,
        attempt: 1,
        index: None,
        t: 0.5,
        x: vec![0.3, -0.1, 0.0, 0.0],
        u: vec![2.0],
        xdot: vec![0.0; 4],
    };
    let out = feed(&mut v, one(RobotIn::State(s.clone())));
    assert!(out.iter().any(|r| matches!(r, Record::Style { name, .. } if name == "theta")));
    assert!(out.iter().any(|r| matches!(r, Record::Style { name, .. } if name == "force")));
    assert!(out.iter().any(
        |r| matches!(r, Record::CartPole { path, cart, angle, .. } if path == "drawing/ep001" && *cart == 0.3 && *angle == -0.1)
    ));
    // A pendulum (n = 2) is drawn as one, from its angle.
    let pendulum = PlantSpec { n: 2, simulator: "pendulum-swingup".into(), ..spec.clone() };
    let swing = PlantState { x: vec![3.0, 0.5], xdot: vec![0.0; 2], ..s.clone() };
    let out = feed(&mut VizMachine::for_plant(&pendulum), one(RobotIn::State(swing)));
    assert!(out
        .iter()
        .any(|r| matches!(r, Record::Pendulum { path, angle, .. } if path == "drawing/ep001" && *angle == 3.0)));
    // An acrobot (n = 4, named so) as two links, from its two angles.
    let acrobot = PlantSpec { n: 4, simulator: "acrobot-swingup".into(), ..spec.clone() };
    let swing = PlantState { x: vec![3.0, 0.5, 0.0, 0.0], xdot: vec![0.0; 4], ..s.clone() };
    let out = feed(&mut VizMachine::for_plant(&acrobot), one(RobotIn::State(swing)));
    assert!(out.iter().any(
        |r| matches!(r, Record::Acrobot { path, link1, link2, .. } if path == "drawing/ep001" && *link1 == 3.0 && *link2 == 0.5)
    ));
    // Any other plant is not drawn.
    let mut lqr = VizMachine::for_plant(&PlantSpec { simulator: "lqr".into(), ..spec });
    assert!(!feed(&mut lqr, one(RobotIn::State(s)))
        .iter()
        .any(|r| matches!(r, Record::CartPole { .. } | Record::Pendulum { .. } | Record::Acrobot { .. })));
}

#[test]
fn a_fleet_robot_gets_its_own_entity_tree_styled_per_robot() {
    let mut v = VizMachine::new();
    let scalars = |out: &[Record]| -> Vec<String> {
        out.iter().filter_map(|r| if let Record::Scalar { path, .. } = r { Some(path.clone()) } else { None }).collect()
    };
    let first = feed(&mut v, state_of(Some(0), 2, 0.0));
    assert_eq!(scalars(&first)[0], "robot/0/state/ep002/x0");
    assert!(first.iter().any(|r| matches!(r, Record::Style { path, .. } if path == "robot/0/state/ep002/x0")));
    let other = feed(&mut v, state_of(Some(3), 2, 0.0));
    assert_eq!(scalars(&other)[0], "robot/3/state/ep002/x0");
    assert_eq!(other.iter().filter(|r| matches!(r, Record::Style { .. })).count(), 4, "robot 3 styles its own series");
}
