//! The wire contract: round trips, malformed input, key expressions.

use timeless_msgs::*;

fn obs() -> Observation {
    Observation {
        header: Header::new(7, 0.25),
        episode: 3,
        attempt: 9,
        t_capture: 0.25,
        x: vec![1.0, -2.0, 0.5],
        u_applied: vec![0.1],
        xdot: vec![0.0, 1.0, 2.0],
        t_delivered: 0.254,
    }
}

fn policy() -> PolicyMsg {
    PolicyMsg {
        header: Header::new(1, 0.0),
        version: 4,
        kind: PolicyKind::Linear { n: 3, m: 1, bias: false },
        params: vec![0.1, 0.2, 0.3],
        exploration_std: 1.0,
        model: None,
    }
}

#[test]
fn every_message_round_trips() {
    let o = obs();
    assert_eq!(decode::<Observation>(&encode(&o)).unwrap(), o);
    let p = policy();
    assert_eq!(decode::<PolicyMsg>(&encode(&p)).unwrap(), p);
    let c = Command {
        header: Header::new(2, 0.3),
        episode: 3,
        attempt: 9,
        obs_seq: Some(7),
        t: 0.3,
        u: vec![0.5],
        policy_version: 4,
    };
    assert_eq!(decode::<Command>(&encode(&c)).unwrap(), c);
    let e = EpisodeEvent {
        header: Header::new(0, 0.0),
        episode: 1,
        attempt: 5,
        kind: EpisodeKind::Start,
        policy_version: 2,
        samples: 0,
    };
    assert_eq!(decode::<EpisodeEvent>(&encode(&e)).unwrap(), e);
    let s = schedule();
    assert_eq!(decode::<Schedule>(&encode(&s)).unwrap(), s);
    let h = Heartbeat {
        header: Header::new(3, 0.0),
        node: "plant".into(),
        pid: 42,
        handled: 10,
        queued: 1,
        malformed: 2,
        rejected: 3,
        busy_ms: 0,
        max_busy_ms: Some(1000),
        work_us: 0,
    };
    assert_eq!(decode::<Heartbeat>(&encode(&h)).unwrap(), h);
}

fn schedule() -> Schedule {
    Schedule {
        header: Header::new(0, 0.0),
        episode: 1,
        attempt: 5,
        due: vec![
            Due { index: 0, sample_at: 0.0, deliver_at: 0.0 },
            Due { index: 2, sample_at: 0.01, deliver_at: 0.012 },
        ],
    }
}

#[test]
fn a_schedule_out_of_order_or_delivering_before_sampling_is_rejected() {
    let mut s = schedule();
    s.due.swap(0, 1);
    assert!(matches!(decode::<Schedule>(&encode(&s)), Err(DecodeError::Malformed(_))));
    let mut s = schedule();
    s.due[1].deliver_at = 0.005;
    assert!(matches!(decode::<Schedule>(&encode(&s)), Err(DecodeError::Malformed(_))));
    let mut s = schedule();
    s.due[1].sample_at = f64::INFINITY;
    assert!(decode::<Schedule>(&encode(&s)).is_err());
}

#[test]
fn random_and_truncated_bytes_are_errors_never_panics() {
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    for len in 0..200 {
        let bytes: Vec<u8> = (0..len).map(|_| next() as u8).collect();
        let _ = decode::<Observation>(&bytes);
        let _ = decode::<PolicyMsg>(&bytes);
        let _ = decode::<Command>(&bytes);
        let _ = decode::<PlantSpec>(&bytes);
    }
    let good = encode(&obs());
    for cut in 0..good.len() {
        assert!(decode::<Observation>(&good[..cut]).is_err(), "prefix of {cut} bytes decoded");
    }
    // A different message type with the same bytes is rejected, not misread.
    assert!(decode::<PolicyMsg>(&good).is_err());
}

#[test]
fn schema_mismatch_and_non_finite_values_are_rejected() {
    let mut o = obs();
    o.header.schema = SCHEMA_VERSION + 1;
    assert!(matches!(decode::<Observation>(&encode(&o)), Err(DecodeError::Schema { .. })));
    let mut o = obs();
    o.x[1] = f64::NAN;
    assert!(matches!(decode::<Observation>(&encode(&o)), Err(DecodeError::NonFinite("x"))));
    let mut p = policy();
    p.params.push(1.0);
    assert!(matches!(decode::<PolicyMsg>(&encode(&p)), Err(DecodeError::Malformed(_))));
    let phases = TrainPhases { prepare: 0.01, fit: 0.2, policy: 1.5, selection: 0.0, policy_steps: 250 };
    let mut r = LearnerReport {
        header: Header::new(1, 2.0),
        episode: 3,
        policy_version: 4,
        model_error: Some(0.1),
        train_seconds: 1.7,
        model_spread: None,
        phases: Some(phases),
    };
    assert_eq!(decode::<LearnerReport>(&encode(&r)).unwrap(), r);
    r.phases = Some(TrainPhases { policy: f64::INFINITY, ..phases });
    assert!(matches!(decode::<LearnerReport>(&encode(&r)), Err(DecodeError::NonFinite("phases"))));
}

#[test]
fn key_expressions_live_under_one_namespace() {
    let keys = Keys::new("lab/run1").unwrap();
    assert_eq!(keys.obs().key(), "timeless/lab/run1/perception/obs");
    assert_eq!(keys.alive("plant"), "timeless/lab/run1/alive/plant");
    assert_eq!(keys.fleet_node_of(&keys.alive("learner")).as_deref(), Some("learner"));
    assert_eq!(keys.fleet_node_of("timeless/other/alive/learner"), None);
    assert_eq!(keys.fleet_node_of_heartbeat(keys.heartbeat("plant").key()).as_deref(), Some("plant"));
    let robot = keys.robot(3);
    assert_eq!(robot.obs().key(), "timeless/lab/run1/robot/3/perception/obs");
    // The learner's keys stay at the namespace: every robot follows the one policy.
    assert_eq!(robot.policy(), keys.policy());
    assert_eq!(robot.report().key(), "timeless/lab/run1/learner/report");
    assert_eq!(keys.fleet_node_of(&robot.alive("plant")).as_deref(), Some("robot/3/plant"));
    assert_eq!(keys.fleet_node_of(&keys.alive("learner")).as_deref(), Some("learner"));
    assert_eq!(
        keys.fleet_node_of_heartbeat(robot.heartbeat("controller").key()).as_deref(),
        Some("robot/3/controller")
    );
    for bad in
        ["timeless/lab/run1/robot/x/alive/plant", "timeless/lab/run1/robot/3/alive/a/b", "timeless/other/alive/p"]
    {
        assert_eq!(keys.fleet_node_of(bad), None, "{bad}");
    }
    for bad in ["", "/a", "a/", "a//b", "a*", "a b", "$x"] {
        assert!(Keys::new(bad).is_err(), "{bad:?} accepted");
    }
}

/// docs/plant-contract.md's example payloads decode to the message each heading names.
#[test]
fn the_contract_documents_payloads_that_decode() {
    let doc = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/plant-contract.md")).unwrap();
    let mut checked = 0;
    let mut kind = String::new();
    let mut lines = doc.lines();
    while let Some(line) = lines.next() {
        if let Some(h) = line.strip_prefix("### `") {
            // `key (Type)`, `key (reply: Type)` or `key (Type, variant)`.
            let inside = h.split_once('(').map_or("", |(_, rest)| rest.trim_end_matches(")`"));
            let typed = inside.rsplit(": ").next().unwrap_or("");
            kind = typed.split(',').next().unwrap_or("").trim().to_string();
        }
        if line == "```hex" {
            let hex = lines.next().unwrap();
            let bytes: Vec<u8> =
                (0..hex.len()).step_by(2).map(|i| u8::from_str_radix(&hex[i..i + 2], 16).unwrap()).collect();
            let ok = match kind.as_str() {
                "EpisodeRequest" => decode::<EpisodeRequest>(&bytes).is_ok(),
                "PlantSpec" => decode::<PlantSpec>(&bytes).is_ok(),
                "EpisodeEvent" => decode::<EpisodeEvent>(&bytes).is_ok(),
                "Schedule" => decode::<Schedule>(&bytes).is_ok(),
                "PlantState" => decode::<PlantState>(&bytes).is_ok(),
                "Command" => decode::<Command>(&bytes).is_ok(),
                "PolicyMsg" => decode::<PolicyMsg>(&bytes).is_ok(),
                "Eval" => decode::<Eval>(&bytes).is_ok(),
                "Heartbeat" => decode::<Heartbeat>(&bytes).is_ok(),
                other => panic!("the contract names an unknown message `{other}`"),
            };
            assert!(ok, "the documented {kind} payload does not decode");
            checked += 1;
        }
    }
    assert_eq!(checked, 9, "every message of the contract has an example");
}

/// The Python plant reads the key table from the keys.json msgs writes: the committed file is
/// today's (regenerate it with `cargo run -p timeless-msgs --example key_table`).
#[test]
fn the_python_key_table_is_this_builds() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../nodes/plant-sdk/src/timeless_plant/keys.json");
    let committed = std::fs::read_to_string(path).expect("keys.json");
    assert_eq!(committed, key_table_json(), "keys.json is stale: cargo run -p timeless-msgs --example key_table");
    let keys = Keys::new("ns").unwrap();
    for entry in KEY_TABLE {
        assert!(committed.contains(&format!("\"{}\": {{\"suffix\": \"{}\"", entry.name, entry.suffix)));
    }
    assert_eq!(KEY_TABLE.iter().find(|e| e.name == "cmd").unwrap().suffix, &keys.cmd().key()["timeless/ns/".len()..]);
}
