//! The stack authenticates by default: the embedded router and every node admit only the run's
//! own sessions, and the probe the launcher announces. A client without credentials, or with a
//! wrong password, is refused and the launcher's log says so; an intruder publishing a
//! destabilising policy with a far-ahead version for the whole run changes nothing, and an
//! admitted probe that forges every policy the learner publishes (same version) changes nothing
//! either: policies are taken from the learner's user only. Over TLS, a certificate of another
//! authority is refused.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use timeless_e2e::*;
use timeless_msgs::*;
use zenoh::Wait;

fn intruder(endpoint: &str, keys: &Keys, stop: &AtomicBool, started: std::sync::mpsc::Sender<()>) -> usize {
    // A peer opens even when every link is refused (it keeps retrying in the background), and
    // then publishes into nothing.
    let mut config = timeless_node::SessionConfig::peer(&[], &[endpoint]).build().expect("config");
    config.insert_json5("connect/timeout_ms", "0").expect("timeout");
    config.insert_json5("connect/exit_on_failure", "false").expect("exit_on_failure");
    let session = zenoh::open(config).wait().expect("a peer session opens");
    let policy = PolicyMsg {
        header: Header::new(0, 0.0),
        version: 1_000_000,
        kind: PolicyKind::Linear { n: 4, m: 2, bias: false },
        params: vec![50.0; 8],
        exploration_std: 0.0,
        model: None,
    };
    let mut sent = 0;
    while !stop.load(Ordering::Relaxed) {
        let _ = session.put(keys.policy().key(), encode(&policy)).wait();
        sent += 1;
        if sent == 10 {
            let _ = started.send(());
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let _ = session.close().wait();
    sent
}

/// An admitted tool gone wrong: it answers every policy the learner publishes with a forged one
/// of the same version (what the controller and the plant would take); returns how many.
fn forger(router: &Router, keys: &Keys, stop: &AtomicBool) -> usize {
    let session = router.probe_client();
    let policies = session.declare_subscriber(keys.policy().key()).wait().expect("the probe may subscribe");
    let mut forged = 0;
    while !stop.load(Ordering::Relaxed) {
        let Ok(Some(sample)) = policies.recv_timeout(Duration::from_millis(50)) else { continue };
        let Ok(mut policy) = decode::<PolicyMsg>(&sample.payload().to_bytes()) else { continue };
        if policy.params.iter().all(|p| *p == 50.0) {
            continue; // its own
        }
        policy.params.iter_mut().for_each(|p| *p = 50.0);
        for _ in 0..3 {
            let _ = session.put(keys.policy().key(), encode(&policy)).wait();
        }
        forged += 1;
    }
    let _ = session.close().wait();
    forged
}

#[test]
fn only_the_runs_own_sessions_reach_the_stack() {
    let (dir, ns) = scratch("auth");
    // A fixed port, so the intruder is already publishing when the router comes up.
    let port = free_port();
    let mut spec = small_stack("auth", Clock::Sim).set("learner", "episodes", 6);
    spec.port = port;
    let file = write_launch(&dir, &spec);
    let base = dir.join("base");
    let out = run_to_end(&file, &format!("{ns}-base"), &base, &["--no-auth"]);
    assert!(!out.contains("authentication on"), "{out}");

    let keys = Keys::new(&ns).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let (started, publishing) = std::sync::mpsc::channel();
    let publisher = {
        let (endpoint, keys, stop) = (format!("tcp/127.0.0.1:{port}"), keys.clone(), stop.clone());
        std::thread::spawn(move || intruder(&endpoint, &keys, &stop, started))
    };
    publishing.recv_timeout(Duration::from_secs(30)).expect("the intruder publishes");
    let runs = dir.join("runs");
    let mut run = Launched::start(&file, &ns, &runs, &[]);
    let router = run.embedded_router();
    assert_eq!(router.endpoint, format!("tcp/127.0.0.1:{port}"));
    let probe = router.probe.clone().expect("the launcher announces the probe's credentials");
    let forging = {
        let (router, keys, stop) = (router.clone(), keys.clone(), stop.clone());
        std::thread::spawn(move || forger(&router, &keys, &stop))
    };

    assert!(try_client(&router.endpoint, None).is_err(), "a client without credentials was admitted");
    run.wait_for("refused a Zenoh session from tcp/127.0.0.1:", Duration::from_secs(30));
    let wrong = dir.join("wrong.json5");
    std::fs::write(&wrong, r#"{ transport: { auth: { usrpwd: { user: "probe", password: "wrong" } } } }"#).unwrap();
    assert!(try_client(&router.endpoint, Some(&wrong)).is_err(), "a wrong password was admitted");
    run.wait_for("Invalid password", Duration::from_secs(30));
    let admitted = try_client(&router.endpoint, Some(&probe)).expect("the probe is admitted");
    let _ = admitted.close().wait();

    let status = run.finish(Duration::from_secs(240));
    stop.store(true, Ordering::Relaxed);
    let sent = publisher.join().unwrap();
    let forged = forging.join().unwrap();
    assert!(status.success(), "{}", run.output());
    assert!(sent > 10, "the intruder published {sent} times");
    assert!(forged >= 3, "the probe forged {forged} policies");
    assert_eq!(curve(&runs), curve(&base), "the intruder, the forger (or authentication) changed the run");
}

#[test]
fn over_tls_only_certificates_of_the_runs_authority_are_admitted() {
    let (dir, ns) = scratch("tls");
    let spec = small_stack("tls", Clock::Sim).set("learner", "episodes", 4);
    let plain = write_launch(&dir, &spec);
    let base = dir.join("base");
    run_to_end(&plain, &format!("{ns}-base"), &base, &["--no-auth"]);
    let mut spec = spec;
    spec.name = "tls-on".into();
    spec.tls = Some(true);
    let file = write_launch(&dir, &spec);

    // A stranger's authority: its certificate chains to nothing the run trusts.
    let other = dir.join("other");
    let mut made = std::process::Command::new(bin_dir().join("timeless-launch"));
    assert!(made.arg("secrets").arg(&other).arg("--tls").status().unwrap().success());

    let runs = dir.join("runs");
    let mut run = Launched::start(&file, &ns, &runs, &[]);
    let router = run.embedded_router();
    assert!(router.endpoint.starts_with("tls/127.0.0.1:"), "{}", router.endpoint);
    let probe = router.probe.clone().expect("the probe's credentials");
    let text = std::fs::read_to_string(&probe).unwrap();
    let secrets = probe.parent().unwrap();
    // The probe's credentials with the stranger's certificate and key in place of the run's.
    let mut forged = text.clone();
    for file in ["stack-key.pem", "stack.pem"] {
        forged = forged.replace(&secrets.join(file).display().to_string(), &other.join(file).display().to_string());
    }
    assert_ne!(forged, text);
    let stranger = dir.join("stranger.json5");
    std::fs::write(&stranger, forged).unwrap();
    assert!(try_client(&router.endpoint, Some(&stranger)).is_err(), "a certificate of another authority was admitted");
    run.wait_for("refused a TLS connection", Duration::from_secs(30));
    let admitted = try_client(&router.endpoint, Some(&probe)).expect("the probe's certificate is admitted");
    let _ = admitted.close().wait();

    let status = run.finish(Duration::from_secs(240));
    assert!(status.success(), "{}", run.output());
    assert_eq!(curve(&runs), curve(&base), "TLS changed the run");
}
