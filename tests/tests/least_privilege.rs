//! Least privilege on every key: a tool admitted with the probe's credentials (what the
//! launcher prints for viewers) forges well-formed copies of every message it sees on every key
//! of the stack, heartbeats included, declares every node's liveliness token and answers every
//! queryable with a forged reply, for a whole sim-time run. The curve is bit-identical to the
//! run without it, and the launcher's log shows the router's denials.

use std::collections::HashSet;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use ciborium::Value;
use timeless_e2e::*;
use timeless_msgs::{Keys, KEY_TABLE};
use zenoh::Wait;

/// A well-formed forgery: every float moved (finite), a heartbeat made to look stuck.
fn forge(value: &mut Value) {
    match value {
        Value::Float(f) => *f = *f * 1.5 + 0.25,
        Value::Array(items) => items.iter_mut().for_each(forge),
        Value::Map(entries) => {
            for (key, item) in entries.iter_mut() {
                match key.as_text() {
                    Some("busy_ms") => *item = Value::Integer(10_000_000u64.into()),
                    Some("header") => {}
                    _ => forge(item),
                }
            }
        }
        _ => {}
    }
}

fn forged(payload: &[u8]) -> Option<Vec<u8>> {
    let mut value: Value = ciborium::from_reader(payload).ok()?;
    forge(&mut value);
    let mut out = Vec::new();
    ciborium::into_writer(&value, &mut out).ok()?;
    Some(out)
}

/// The table key (or `heartbeat/<node>`) a key of namespace `keys` is, if any.
fn table_name(keys: &Keys, key: &str) -> Option<String> {
    if let Some(entry) = KEY_TABLE.iter().find(|e| keys.of(e) == key) {
        return Some(entry.name.to_string());
    }
    key.contains("/heartbeat/").then(|| format!("heartbeat/{}", key.rsplit('/').next().unwrap_or("")))
}

/// Forges until `stop`: one probe session listens, another (the same credentials) writes, so
/// a forgery is never taken for traffic. Returns how many forgeries went to each key.
fn forger(router: &Router, keys: &Keys, stop: &AtomicBool) -> std::collections::BTreeMap<String, usize> {
    let listen = router.probe_client();
    let write = Arc::new(router.probe_client());
    let samples =
        listen.declare_subscriber(format!("{}/**", keys.stack_root())).wait().expect("the probe may subscribe");
    let _tokens: Vec<_> = ["plant", "perception", "controller", "learner", "viz"]
        .iter()
        .map(|node| write.liveliness().declare_token(keys.alive(node)).wait().expect("a token is declared locally"))
        .collect();
    // Every queryable answered with a forgery of the real reply, fetched once it exists.
    let replies: Arc<Mutex<std::collections::HashMap<String, Vec<u8>>>> = Arc::default();
    let mut queryables = Vec::new();
    for entry in KEY_TABLE.iter().filter(|e| e.kind == "service") {
        let (key, replies) = (keys.of(entry), replies.clone());
        let queryable = write
            .declare_queryable(key.clone())
            .callback(move |query| {
                if let Some(bytes) = replies.lock().unwrap().get(&key).cloned() {
                    let _ = query.reply(query.key_expr().clone(), bytes).wait();
                }
            })
            .wait()
            .expect("a queryable is declared locally");
        queryables.push(queryable);
    }
    let mut count = std::collections::BTreeMap::new();
    let mut sent = HashSet::new();
    while !stop.load(Ordering::Relaxed) {
        for entry in KEY_TABLE.iter().filter(|e| e.kind == "service") {
            let key = keys.of(entry);
            if replies.lock().unwrap().contains_key(&key) {
                continue;
            }
            let request = timeless_msgs::encode(&timeless_msgs::EpisodeRequest {
                header: timeless_msgs::Header::new(0, 0.0),
                episode: 0,
            });
            let Ok(got) = listen.get(key.clone()).payload(request).timeout(Duration::from_millis(200)).wait() else {
                continue;
            };
            if let Some(bytes) = got.recv().ok().and_then(|r| r.result().ok().map(|s| s.payload().to_bytes().to_vec()))
            {
                if let Some(f) = forged(&bytes) {
                    replies.lock().unwrap().insert(key, f);
                }
            }
        }
        let Ok(Some(sample)) = samples.recv_timeout(Duration::from_millis(50)) else { continue };
        let key = sample.key_expr().as_str().to_string();
        let Some(name) = table_name(keys, &key) else { continue };
        let bytes = sample.payload().to_bytes();
        if sent.contains(bytes.as_ref()) {
            continue; // a forgery that came back: the access control let it through
        }
        let Some(f) = forged(&bytes) else { continue };
        for _ in 0..2 {
            let _ = write.put(key.as_str(), f.clone()).wait();
        }
        sent.insert(f);
        *count.entry(name).or_insert(0) += 1;
    }
    count
}

#[test]
fn a_probe_forging_every_key_and_answering_every_queryable_changes_nothing() {
    let (dir, ns) = scratch("leastprivilege");
    let spec = small_stack("leastprivilege", Clock::Sim).set("learner", "episodes", 8);
    let file = write_launch(&dir, &spec);
    let base = dir.join("base");
    let alone = run_to_end(&file, &format!("{ns}-base"), &base, &[]);
    assert!(!alone.contains("denied by access control"), "a node wrote a key that is not its own: {alone}");

    let runs = dir.join("runs");
    let mut run = Launched::start(&file, &ns, &runs, &[]);
    let router = run.embedded_router();
    let keys = Keys::new(&ns).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let forging = {
        let (router, keys, stop) = (router.clone(), keys.clone(), stop.clone());
        std::thread::spawn(move || forger(&router, &keys, &stop))
    };
    let status = run.finish(Duration::from_secs(240));
    stop.store(true, Ordering::Relaxed);
    let count = forging.join().unwrap();
    let out = run.output();
    assert!(status.success(), "{out}");
    eprintln!("forgeries per key: {count:?}");
    for entry in KEY_TABLE.iter().filter(|e| e.kind == "topic") {
        assert!(count.get(entry.name).is_some_and(|&c| c > 0), "nothing forged on {}: {count:?}", entry.name);
    }
    for node in ["plant", "perception", "controller", "learner"] {
        assert!(count.get(&format!("heartbeat/{node}")).is_some_and(|&c| c > 0), "no forged heartbeat of {node}");
    }
    assert_eq!(curve(&runs), curve(&base), "a forgery changed the run");
    for what in ["Put (ingress) on", "Liveliness Token (ingress) on", "Declare Queryable (ingress) on"] {
        let line = format!("denied by access control: user `probe` may not {what} {}/plant/state", keys.stack_root());
        let line = if what.starts_with("Liveliness") { line.replace("plant/state", "alive/plant") } else { line };
        let line = if what.starts_with("Declare") { line.replace("plant/state", "plant/spec") } else { line };
        assert!(out.contains(&line), "no `{line}` in the log: {out}");
    }
    assert!(!out.contains("is stuck"), "a forged heartbeat was believed: {out}");
}
