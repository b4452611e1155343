//! One test per transition of the launcher's machine.

use super::*;
use timeless_msgs::Header;

const NODES: [&str; 5] = ["plant", "perception", "controller", "learner", "viz"];

fn plan(local: &[&str]) -> LaunchPlan {
    LaunchPlan {
        local: local.iter().map(|n| (n.to_string(), Restart::OnFailure(2))).collect(),
        expected: NODES.iter().map(|n| n.to_string()).collect(),
        run_dir: "runs/t-1".into(),
        start_timeout: START_TIMEOUT,
        plants: vec!["plant".into()],
    }
}

/// A machine of the whole stack, started at t = 0, every node spawned with pid 100 + i.
fn started(local: &[&str]) -> LaunchMachine {
    let mut m = LaunchMachine::new(plan(local));
    let out = step(&mut m, 0.0, Event::Start);
    let spawned: Vec<&str> = out
        .iter()
        .filter_map(|o| match o {
            LaunchOut::Spawn { node, restarted: false } => Some(node.as_str()),
            _ => None,
        })
        .collect();
    assert_eq!(spawned, local, "Start spawns every local node, in order");
    for (i, node) in local.iter().enumerate() {
        input(&mut m, 0.0, LaunchIn::Spawned { node: node.to_string(), pid: 100 + i as u32 });
    }
    m
}

fn step(m: &mut LaunchMachine, now: f64, event: Event<LaunchIn>) -> Vec<LaunchOut> {
    let mut out = Vec::new();
    m.handle(now, event, &mut out);
    out
}

fn input(m: &mut LaunchMachine, now: f64, input: LaunchIn) -> Vec<LaunchOut> {
    step(m, now, Event::Input(input))
}

fn exited(m: &mut LaunchMachine, now: f64, node: &str, code: Option<i32>) -> Vec<LaunchOut> {
    input(m, now, LaunchIn::Exited { node: node.into(), code })
}

fn all_up(m: &mut LaunchMachine, now: f64) -> Vec<LaunchOut> {
    NODES.iter().flat_map(|n| step(m, now, Event::Peer { node: n.to_string(), up: true })).collect()
}

fn beat(node: &str, pid: u32, busy_ms: u64) -> LaunchIn {
    LaunchIn::Heartbeat(Heartbeat {
        header: Header::new(0, 0.0),
        node: node.into(),
        pid,
        handled: 0,
        queued: 0,
        malformed: 0,
        rejected: 0,
        busy_ms,
        max_busy_ms: Some(1000),
        work_us: 0,
    })
}

fn logs(out: &[LaunchOut]) -> Vec<&str> {
    out.iter().filter_map(|o| if let LaunchOut::Log(l) = o { Some(l.as_str()) } else { None }).collect()
}

fn signals(out: &[LaunchOut], which: Sig) -> Vec<&str> {
    out.iter()
        .filter_map(|o| match o {
            LaunchOut::Signal { node, signal, .. } if *signal == which => Some(node.as_str()),
            _ => None,
        })
        .collect()
}

fn exit_code(out: &[LaunchOut]) -> Option<u8> {
    out.iter().find_map(|o| if let LaunchOut::Exit(c) = o { Some(*c) } else { None })
}

/// Every remaining node exits (after a SIGTERM); returns the last step's output.
fn all_exit(m: &mut LaunchMachine, now: f64, nodes: &[&str]) -> Vec<LaunchOut> {
    nodes.iter().flat_map(|n| exited(m, now, n, Some(0))).collect()
}

#[test]
fn liveliness_is_announced_once_when_every_node_is_up_and_a_lost_token_is_logged() {
    let mut m = started(&NODES);
    let out = all_up(&mut m, 1.0);
    assert_eq!(logs(&out), ["all 5 nodes alive"]);
    assert_eq!(
        logs(&step(&mut m, 2.0, Event::Peer { node: "plant".into(), up: false })),
        ["plant lost its liveliness token"]
    );
    assert!(logs(&step(&mut m, 2.5, Event::Peer { node: "plant".into(), up: true })).is_empty(), "announced once");
    assert!(
        logs(&step(&mut m, 2.5, Event::Peer { node: "probe".into(), up: true })).is_empty(),
        "not a node of the file"
    );
    assert_eq!(m.deadline(), Some(0.1), "only the stuck check is due once everyone is up");
}

#[test]
fn a_node_that_never_comes_up_stops_the_stack_naming_it() {
    let mut m = started(&NODES);
    for n in ["plant", "perception", "controller", "learner"] {
        step(&mut m, 1.0, Event::Peer { node: n.into(), up: true });
    }
    assert_eq!(m.deadline(), Some(0.1));
    assert!(step(&mut m, 119.9, Event::Tick).iter().all(|o| !matches!(o, LaunchOut::Signal { .. })));
    let out = step(&mut m, START_TIMEOUT, Event::Tick);
    assert_eq!(signals(&out, Sig::Term).len(), 5, "SIGTERM to every child");
    let out = all_exit(&mut m, START_TIMEOUT + 0.1, &NODES);
    assert_eq!(exit_code(&out), Some(1));
    assert!(logs(&out).iter().any(|l| l.contains("not every node came up") && l.ends_with("from viz)")), "{out:?}");
    assert!(m.finished());
}

#[test]
fn a_dead_node_restarts_within_its_budget_then_stops_the_stack_with_the_others_that_died() {
    let mut m = started(&NODES);
    all_up(&mut m, 1.0);
    for k in 1..=2 {
        let out = exited(&mut m, 2.0, "controller", Some(1));
        assert_eq!(out[1], LaunchOut::Spawn { node: "controller".into(), restarted: true });
        assert_eq!(logs(&out), [format!("controller died (Some(1)); restart {k}/2")]);
        input(&mut m, 2.0, LaunchIn::Spawned { node: "controller".into(), pid: 200 + k });
    }
    let out = exited(&mut m, 3.0, "controller", Some(1));
    assert!(out.is_empty(), "past its budget: the others' deaths are gathered first: {out:?}");
    exited(&mut m, 3.1, "perception", None);
    let out = step(&mut m, 3.0 + GATHER, Event::Tick);
    assert_eq!(signals(&out, Sig::Term), ["learner", "plant", "viz"]);
    let out = all_exit(&mut m, 3.5, &["learner", "plant", "viz"]);
    assert_eq!(
        logs(&out),
        ["node `controller` died (exit code 1); stopped the stack", "node `perception` died too (killed by a signal)"]
    );
    assert_eq!(exit_code(&out), Some(1));
}

#[test]
fn bad_input_is_never_restarted_and_is_the_launchers_exit_code() {
    let mut m = started(&NODES);
    assert!(exited(&mut m, 0.5, "perception", Some(2)).is_empty());
    step(&mut m, 0.5 + GATHER, Event::Tick);
    let out = all_exit(&mut m, 1.0, &["plant", "controller", "learner", "viz"]);
    assert_eq!(exit_code(&out), Some(2));
}

#[test]
fn a_program_that_cannot_start_fails_at_once() {
    let mut m = LaunchMachine::new(plan(&["plant", "learner"]));
    step(&mut m, 0.0, Event::Start);
    input(&mut m, 0.0, LaunchIn::Spawned { node: "learner".into(), pid: 7 });
    let out =
        input(&mut m, 0.0, LaunchIn::SpawnFailed { node: "plant".into(), why: "starting ./nope: not found".into() });
    assert_eq!(logs(&out), ["starting ./nope: not found"]);
    assert!(!out.iter().any(|o| matches!(o, LaunchOut::Spawn { .. })), "no restart of a missing program");
    step(&mut m, GATHER, Event::Tick);
    let out = exited(&mut m, 0.4, "learner", Some(0));
    assert_eq!(exit_code(&out), Some(1));
}

#[test]
fn a_silent_heartbeat_gets_its_node_killed_for_a_restart() {
    let mut m = started(&NODES);
    all_up(&mut m, 0.0);
    input(&mut m, 0.05, beat("plant", 100, 0));
    input(&mut m, 0.05, beat("controller", 999, 0)); // not the process the launcher started
    assert!(signals(&step(&mut m, 0.5, Event::Tick), Sig::Kill).is_empty());
    input(&mut m, 0.8, beat("learner", 103, 0)); // the others still beat: the plant is silent alone
    let out = step(&mut m, 0.9, Event::Tick);
    assert_eq!(signals(&out, Sig::Kill), ["plant"]);
    assert!(logs(&out)[0].starts_with("plant is stuck (no heartbeat for"), "{out:?}");
    assert!(signals(&step(&mut m, 1.0, Event::Tick), Sig::Kill).is_empty(), "killed once");
    let out = exited(&mut m, 1.0, "plant", None);
    assert!(out.contains(&LaunchOut::Spawn { node: "plant".into(), restarted: true }));
}

#[test]
fn a_node_busy_past_its_limit_is_stuck_and_an_exited_one_is_not() {
    let mut m = started(&NODES);
    input(&mut m, 0.2, beat("perception", 101, 1500));
    input(&mut m, 0.2, beat("controller", 102, 0));
    exited(&mut m, 0.25, "controller", Some(1));
    let out = step(&mut m, 0.3, Event::Tick);
    assert_eq!(signals(&out, Sig::Kill), ["perception"]);
    assert!(logs(&out)[0].contains("busy in one event for 1500 ms"), "{out:?}");
}

#[test]
fn sigterm_during_start_up_stops_every_child_and_kills_the_ones_that_hang() {
    let mut m = started(&NODES);
    step(&mut m, 0.5, Event::Peer { node: "plant".into(), up: true });
    let out = input(&mut m, 1.0, LaunchIn::Signal);
    assert_eq!(signals(&out, Sig::Term).len(), 5);
    assert!(input(&mut m, 1.1, LaunchIn::Signal).is_empty(), "a second signal changes nothing");
    all_exit(&mut m, 1.2, &["plant", "perception", "controller", "learner"]);
    assert!(!m.finished());
    assert_eq!(m.deadline(), Some(1.0 + TERM_GRACE));
    let out = step(&mut m, 1.0 + TERM_GRACE, Event::Tick);
    assert_eq!(signals(&out, Sig::Kill), ["viz"]);
    assert_eq!(logs(&out), ["viz did not stop: SIGKILL", "stopped"]);
    assert_eq!(exit_code(&out), Some(130));
}

#[test]
fn the_learners_end_gives_the_others_time_to_exit_then_stops_the_rest() {
    let mut m = started(&NODES);
    all_up(&mut m, 1.0);
    assert!(exited(&mut m, 5.0, "learner", Some(0)).is_empty());
    assert_eq!(m.deadline(), Some(5.0 + SETTLE));
    all_exit(&mut m, 5.2, &["plant", "perception", "controller"]);
    let out = step(&mut m, 5.0 + SETTLE, Event::Tick);
    assert_eq!(signals(&out, Sig::Term), ["viz"]);
    let out = exited(&mut m, 6.1, "viz", Some(0));
    assert_eq!(logs(&out), ["done: runs/t-1"]);
    assert_eq!(exit_code(&out), Some(0));
}

#[test]
fn when_every_node_exits_on_the_shutdown_the_run_is_done_at_once() {
    let mut m = started(&NODES);
    exited(&mut m, 5.0, "learner", Some(0));
    let out = all_exit(&mut m, 5.1, &["plant", "perception", "controller", "viz"]);
    assert_eq!(exit_code(&out), Some(0));
}

#[test]
fn the_recorder_failing_for_good_does_not_stop_the_run() {
    let mut m = started(&NODES);
    for _ in 0..2 {
        exited(&mut m, 1.0, "viz", Some(1));
    }
    let out = exited(&mut m, 1.0, "viz", Some(1));
    assert_eq!(logs(&out), ["viz failed for good (Some(1)); the run goes on without a recording"]);
    assert_eq!(m.deadline(), Some(0.1), "still running");
}

#[test]
fn without_a_local_learner_the_run_ends_when_every_local_node_has_exited() {
    let mut m = started(&["plant", "perception"]);
    assert!(exited(&mut m, 3.0, "plant", Some(0)).is_empty());
    let out = exited(&mut m, 3.1, "perception", Some(0));
    assert_eq!(exit_code(&out), Some(0));
}

#[test]
fn a_plant_coming_up_has_its_spec_checked_each_time_and_only_plants_do() {
    let mut m = started(&NODES);
    let out = all_up(&mut m, 1.0);
    let checks: Vec<&LaunchOut> = out.iter().filter(|o| matches!(o, LaunchOut::CheckSpec { .. })).collect();
    assert_eq!(checks, [&LaunchOut::CheckSpec { node: "plant".into() }]);
    let again = step(&mut m, 1.5, Event::Peer { node: "plant".into(), up: true });
    assert!(!again.iter().any(|o| matches!(o, LaunchOut::CheckSpec { .. })), "a repeated token is not a new plant");
    step(&mut m, 2.0, Event::Peer { node: "plant".into(), up: false });
    let back = step(&mut m, 2.5, Event::Peer { node: "plant".into(), up: true });
    assert!(back.contains(&LaunchOut::CheckSpec { node: "plant".into() }), "a restarted plant is checked again");
}

#[test]
fn an_invalid_spec_stops_the_stack_at_once_blaming_the_plant_not_the_node_that_died_of_it() {
    let mut m = started(&NODES);
    all_up(&mut m, 1.0);
    // The controller read the spec first and died for good (budget spent) just before the answer.
    for (i, t) in [1.1, 1.2, 1.3].into_iter().enumerate() {
        exited(&mut m, t, "controller", Some(1));
        if i < 2 {
            input(&mut m, t, LaunchIn::Spawned { node: "controller".into(), pid: 200 + i as u32 });
        }
    }
    let why = "malformed message: `q` has 4 entries, expected 9 (n×n, n = 3)".to_string();
    let out = input(&mut m, 1.35, LaunchIn::SpecInvalid { node: "plant".into(), why });
    assert_eq!(signals(&out, Sig::Term).len(), 4, "SIGTERM at once to every node still running");
    let out = all_exit(&mut m, 1.4, &["plant", "perception", "learner", "viz"]);
    assert_eq!(exit_code(&out), Some(3));
    let lines = logs(&out);
    assert!(
        lines[0].contains("the plant `plant` answers plant/spec with an invalid spec") && lines[0].contains("`q`"),
        "{lines:?}"
    );
    assert!(lines.iter().any(|l| l.contains("`controller` died of it")), "{lines:?}");
}
