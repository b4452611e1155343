//! Prints one example payload of every message of the plant contract, CBOR in hex, as
//! docs/plant-contract.md shows them: `cargo run --release -p timeless-msgs --example contract_payloads`.

use timeless_msgs::*;

fn header(seq: u64, t: f64) -> Header {
    Header { schema: SCHEMA_VERSION, seq, sim_time: t, wall_time_ns: 1_765_500_000_000_000_000 }
}

fn show<T: serde::Serialize + std::fmt::Debug>(key: &str, msg: &T) {
    let hex: String = encode(msg).iter().map(|b| format!("{b:02x}")).collect();
    println!("### `{key}`\n\n```text\n{msg:?}\n```\n\n```hex\n{hex}\n```\n");
}

fn main() {
    let ep = EpisodeRequest { header: header(1, 0.0), episode: 0 };
    show("plant/spec (query payload: EpisodeRequest)", &ep);
    show(
        "plant/spec (reply: PlantSpec)",
        &PlantSpec {
            header: header(1, 0.0),
            n: 4,
            m: 1,
            horizon: 3.0,
            q: vec![1.0, 0.0, 0.0, 0.0, 0.0, 10.0, 0.0, 0.0, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0, 0.0, 0.1],
            r: vec![0.1],
            x_star: vec![0.0; 4],
            u_star: vec![0.0],
            x0: X0Distribution::Uniform { low: vec![-0.1; 4], high: vec![0.1; 4] },
            dt: 0.02,
            simulator: "cartpole".into(),
            mode: ClockMode::SimTime,
            state_names: ["cart_position", "pole_angle", "cart_velocity", "pole_angular_velocity"]
                .map(String::from)
                .to_vec(),
            control_names: vec!["force".into()],
            u_max: Some(vec![30.0]),
            region: Some(vec![2.4, 0.5, 5.0, 5.0]),
            robot: None,
            periodic: None,
        },
    );
    show(
        "episode (EpisodeEvent, Start)",
        &EpisodeEvent {
            header: header(7, 0.0),
            episode: 3,
            attempt: 9,
            kind: EpisodeKind::Start,
            policy_version: 3,
            samples: 0,
        },
    );
    show(
        "perception/schedule (Schedule)",
        &Schedule {
            header: header(8, 0.0),
            episode: 3,
            attempt: 9,
            due: vec![
                Due { index: 0, sample_at: 0.0, deliver_at: 0.0 },
                Due { index: 1, sample_at: 0.031, deliver_at: 0.031 },
            ],
        },
    );
    show(
        "plant/state (PlantState)",
        &PlantState {
            header: header(12, 0.031),
            episode: 3,
            attempt: 9,
            index: Some(1),
            t: 0.031,
            x: vec![0.01, -0.05, 0.2, 0.4],
            u: vec![1.5],
            xdot: vec![0.2, 0.4, 1.3, -1.1],
        },
    );
    show(
        "controller/cmd (Command)",
        &Command {
            header: header(5, 0.031),
            episode: 3,
            attempt: 9,
            obs_seq: Some(1),
            t: 0.031,
            u: vec![-2.25],
            policy_version: 3,
        },
    );
    show(
        "learner/policy (PolicyMsg)",
        &PolicyMsg {
            header: header(4, 0.0),
            version: 3,
            kind: PolicyKind::Linear { n: 4, m: 1, bias: false },
            params: vec![3.1, 42.2, 4.3, 10.2],
            exploration_std: 1.0,
            model: None,
        },
    );
    show(
        "eval (Eval)",
        &Eval {
            header: header(2, 0.0),
            episode: 2,
            policy_version: 3,
            eval_cost: 0.1182,
            optimum: None,
            static_optimum: None,
            zero_cost: Some(564.67),
            reference_cost: Some(0.1147),
            max_deviation: Some(vec![0.31, 0.097, 0.52, 0.61]),
            success_rate: None,
            eval_latency: None,
            eval_latency_se: None,
            eval_latency_compensated: None,
            eval_no_latency: None,
            method: String::new(),
            references_seconds: None,
        },
    );
    show(
        "heartbeat/plant (Heartbeat)",
        &Heartbeat {
            header: header(30, 0.0),
            node: "plant".into(),
            pid: 4242,
            handled: 1200,
            queued: 0,
            malformed: 0,
            rejected: 0,
            busy_ms: 0,
            max_busy_ms: Some(700),
            work_us: 54_000,
        },
    );
}
