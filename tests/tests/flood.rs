//! An outside client on the router floods every key and queryable of a running stack with
//! random, truncated, NaN-filled and well-formed-but-wrong messages; the run still finishes
//! every episode with the same final eval as without the flood. The stack runs without
//! authentication here: its access control would drop the flood at the router (tests/tests/
//! least_privilege.rs), and what this tests is every node's own checks.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use timeless_e2e::*;
use timeless_msgs::*;
use zenoh::Wait;

const PER_KEY: usize = 10_000;

/// Deterministic pseudo-random numbers (xorshift).
struct Noise(u64);

impl Noise {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn bytes(&mut self) -> Vec<u8> {
        let len = (self.next() % 200) as usize;
        (0..len).map(|_| self.next() as u8).collect()
    }
}

fn header() -> Header {
    Header::new(0, 0.0)
}

/// For one key: a valid message, the same with NaN, and one that is well formed but wrong
/// for a stack of (4, 2) (foreign episode, stale attempt, wrong dimension, foreign version).
fn messages(key: &str, i: u64) -> [Vec<u8>; 3] {
    let far = 1_000_000 + i;
    let state = |x: Vec<f64>, episode| PlantState {
        header: header(),
        episode,
        attempt: i,
        index: Some(i % 50),
        t: 0.1,
        x,
        u: vec![0.0; 2],
        xdot: vec![0.0; 4],
    };
    let obs = |x: Vec<f64>, episode| Observation {
        header: Header::new(i % 50, 0.0),
        episode,
        attempt: i,
        t_capture: 0.0,
        x,
        u_applied: vec![0.0; 2],
        xdot: vec![0.0; 4],
        t_delivered: 0.0,
    };
    let cmd = |u: Vec<f64>, episode| Command {
        header: header(),
        episode,
        attempt: i,
        obs_seq: Some(i % 50),
        t: 0.0,
        u,
        policy_version: 0,
    };
    let policy = |params: Vec<f64>, n, version| PolicyMsg {
        header: header(),
        version,
        kind: PolicyKind::Linear { n, m: 2, bias: false },
        params,
        exploration_std: 0.0,
        model: None,
    };
    let event =
        |kind, episode| EpisodeEvent { header: header(), episode, attempt: i, kind, policy_version: far, samples: 3 };
    let eval = |cost| Eval {
        header: header(),
        episode: far,
        policy_version: far,
        eval_cost: cost,
        optimum: Some(1.0),
        static_optimum: Some(1.0),
        zero_cost: Some(1.0),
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
    let schedule = |at: f64, episode| Schedule {
        header: header(),
        episode,
        attempt: i,
        due: vec![Due { index: 0, sample_at: at, deliver_at: at }],
    };
    let kinds = [EpisodeKind::Start, EpisodeKind::End, EpisodeKind::Shutdown];
    match key.rsplit_once("timeless/").map(|(_, k)| k.split_once('/').map_or(k, |(_, rest)| rest)).unwrap() {
        "plant/state" => {
            [encode(&state(vec![0.0; 4], 0)), encode(&state(vec![f64::NAN; 4], 0)), encode(&state(vec![1.0; 4], far))]
        }
        "perception/obs" => {
            [encode(&obs(vec![0.0; 4], 0)), encode(&obs(vec![f64::NAN; 4], 0)), encode(&obs(vec![1.0; 7], 0))]
        }
        "controller/cmd" => {
            [encode(&cmd(vec![0.0; 2], 0)), encode(&cmd(vec![f64::NAN; 2], 0)), encode(&cmd(vec![1.0; 2], far))]
        }
        "learner/policy" => [
            encode(&policy(vec![0.0; 8], 4, 0)),
            encode(&policy(vec![f64::NAN; 8], 4, 0)),
            encode(&policy(vec![-1.0; 8], 4, far)),
        ],
        "episode" | "perception/end" => [
            encode(&event(kinds[(i % 3) as usize], 0)),
            encode(&event(EpisodeKind::Start, far)),
            encode(&event(kinds[(i % 3) as usize], far)),
        ],
        "eval" => [encode(&eval(1.0)), encode(&eval(f64::NAN)), encode(&eval(2.0))],
        "perception/schedule" => {
            [encode(&schedule(0.0, 0)), encode(&schedule(f64::NAN, 0)), encode(&schedule(0.5, far))]
        }
        other if other.starts_with("heartbeat/") => {
            let beat = |busy| Heartbeat {
                header: header(),
                node: "plant".into(),
                pid: 1,
                handled: 0,
                queued: 0,
                malformed: 0,
                rejected: 0,
                busy_ms: busy,
                max_busy_ms: Some(1),
                work_us: 0,
            };
            [encode(&beat(0)), encode(&beat(u64::MAX)), encode(&beat(10_000))]
        }
        other => panic!("no messages for {other}"),
    }
}

/// Floods every key and queryable until each got `PER_KEY` payloads; returns the count per key.
fn flood(router: &Router, keys: &Keys, stop: &AtomicBool) -> usize {
    // Admitted as the run's probe: a buggy tool of the user's, not an intruder.
    let session = router.probe_client();
    let topics = vec![
        keys.plant_state().key().to_string(),
        keys.obs().key().to_string(),
        keys.cmd().key().to_string(),
        keys.policy().key().to_string(),
        keys.episode().key().to_string(),
        keys.episode_end().key().to_string(),
        keys.eval().key().to_string(),
        keys.schedule().key().to_string(),
        keys.heartbeat("plant").key().to_string(),
        keys.heartbeat("controller").key().to_string(),
    ];
    let mut noise = Noise(0x9e37_79b9_7f4a_7c15);
    let mut sent = 0;
    while sent < PER_KEY && !stop.load(Ordering::Relaxed) {
        for topic in &topics {
            let [valid, nan, wrong] = messages(topic, sent as u64);
            let payload = match sent % 4 {
                0 => noise.bytes(),
                1 => valid[..(noise.next() as usize % valid.len()).max(1)].to_vec(),
                2 => nan,
                _ => wrong,
            };
            let _ = session.put(topic.as_str(), payload).wait();
        }
        for queryable in [keys.spec().key().to_string(), keys.position().key().to_string()] {
            let payload = if sent % 2 == 0 { noise.bytes() } else { vec![0xff, 0x00, 0x13] };
            let _ = session.get(queryable.as_str()).payload(payload).timeout(Duration::from_millis(50)).wait();
        }
        sent += 1;
    }
    let _ = session.close().wait();
    sent
}

#[test]
fn an_outside_client_flooding_every_key_and_queryable_changes_nothing() {
    let (dir, ns) = scratch("flood");
    let spec = small_stack("flood", Clock::Sim).set("learner", "episodes", 40);
    let file = write_launch(&dir, &spec);
    let base = dir.join("base");
    run_to_end(&file, &format!("{ns}-base"), &base, &["--no-auth"]);

    let runs = dir.join("runs");
    let mut run = Launched::start(&file, &ns, &runs, &["--no-auth"]);
    let router = run.embedded_router();
    run.wait_for("all 4 nodes alive", Duration::from_secs(120));
    let keys = Keys::new(&ns).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let flooder = {
        let (router, keys, stop) = (router.clone(), keys.clone(), stop.clone());
        std::thread::spawn(move || flood(&router, &keys, &stop))
    };
    let status = run.finish(Duration::from_secs(600));
    stop.store(true, Ordering::Relaxed);
    let sent = flooder.join().unwrap();
    let out = run.output();
    assert!(status.success(), "{out}");
    assert!(sent >= PER_KEY, "the run ended before the flood did: {sent} payloads per key");
    let (with, without) = (curve(&runs), curve(&base));
    assert_eq!(with.len(), 40, "every episode ran");
    let (a, b) = (with.last().unwrap(), without.last().unwrap());
    assert!((a / b - 1.0).abs() <= 0.01, "final eval {a} under the flood, {b} without");
    eprintln!("final eval {a} under the flood, {b} without; identical curve: {}", with == without);
    let counted = |field: &str| -> Vec<u64> {
        out.lines()
            .filter(|l| l.contains("shutting down"))
            .filter_map(|l| l.split(&format!("{field}=")).nth(1)?.split_whitespace().next()?.parse().ok())
            .collect()
    };
    let (malformed, rejected) = (counted("malformed"), counted("rejected"));
    assert_eq!(malformed.len(), 4, "{out}");
    assert!(malformed.iter().all(|&c| c > 0), "every node counted malformed payloads: {malformed:?}");
    assert!(rejected.iter().all(|&c| c > 0), "every node rejected well-formed misfits: {rejected:?}");
    eprintln!("malformed per node {malformed:?}, rejected per node {rejected:?}");
}
