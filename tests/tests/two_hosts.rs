//! Two hosts: network namespaces made by the test, joined by a veth pair, with addresses that
//! exist only inside them. zenohd, the plant and perception run on the "robot"; the controller
//! and the learner on the "workstation". The run must learn the same curve as on loopback.
//! The link runs over TLS, and everyone authenticates, with one set made by `timeless-launch
//! secrets --listen tls/…`; a node without the password, or with a certificate of another
//! authority, is refused by the router.
//!
//! Needs root (`ip netns`) and zenohd (on PATH or in $ZENOHD), so both tests are `#[ignore]`d:
//! `cargo test` reports them as ignored, and `.ci/run` (root, zenohd installed) runs them with
//! `--include-ignored`, where a missing prerequisite fails them.

use std::path::PathBuf;
use std::process::Command;
use std::time::Duration;

use timeless_e2e::*;

/// Two namespaces joined by a veth pair: 10.<a>.<b>.1 (robot) and .2 (workstation), /30.
struct TwoHosts {
    robot: String,
    workstation: String,
    robot_ip: String,
}

fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip").args(args).output().map_err(|e| format!("ip {}: {e}", args.join(" ")))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!("ip {}: {}", args.join(" "), String::from_utf8_lossy(&out.stderr).trim()))
    }
}

impl TwoHosts {
    fn make(tag: &str) -> Result<Self, String> {
        let id = std::process::id();
        let (robot, workstation) = (format!("tl-{tag}-r-{id}"), format!("tl-{tag}-w-{id}"));
        // Interface names are at most 15 bytes.
        let (veth_r, veth_w) = (format!("tlr{}", id % 1_000_000), format!("tlw{}", id % 1_000_000));
        let (a, b) = (10 + (id / 64) % 200, (id % 64) * 4);
        let hosts = Self { robot: robot.clone(), workstation: workstation.clone(), robot_ip: format!("10.{a}.{b}.1") };
        ip(&["netns", "add", &robot])?;
        ip(&["netns", "add", &workstation])?;
        ip(&["link", "add", &veth_r, "netns", &robot, "type", "veth", "peer", "name", &veth_w, "netns", &workstation])?;
        for (ns, dev, addr) in
            [(&robot, &veth_r, format!("10.{a}.{b}.1/30")), (&workstation, &veth_w, format!("10.{a}.{b}.2/30"))]
        {
            ip(&["-n", ns, "addr", "add", &addr, "dev", dev])?;
            ip(&["-n", ns, "link", "set", dev, "up"])?;
            ip(&["-n", ns, "link", "set", "lo", "up"])?;
        }
        Ok(hosts)
    }
}

impl Drop for TwoHosts {
    fn drop(&mut self) {
        // Deleting a namespace removes its end of the veth pair, and with it the other end.
        let _ = ip(&["netns", "del", &self.robot]);
        let _ = ip(&["netns", "del", &self.workstation]);
    }
}

fn zenohd() -> Option<PathBuf> {
    if let Some(path) = std::env::var_os("ZENOHD") {
        return Some(PathBuf::from(path));
    }
    std::env::var_os("PATH")?.to_str()?.split(':').map(|d| PathBuf::from(d).join("zenohd")).find(|p| p.exists())
}

/// Why the two-host tests are ignored by a plain `cargo test`.
const NEEDS: &str = "needs root (ip netns) and zenohd: .ci/run runs it with --include-ignored";

/// The namespaces and zenohd; a test that was asked to run fails without them.
fn two_hosts(tag: &str) -> (TwoHosts, PathBuf) {
    let hosts = TwoHosts::make(tag)
        .and_then(|h| zenohd().map(|z| (h, z)).ok_or_else(|| "zenohd not found (PATH or $ZENOHD)".into()));
    hosts.unwrap_or_else(|why| panic!("the two-host test cannot run here: {why} ({NEEDS})"))
}

/// One set of credentials and TLS certificates for the router and both machines (`secrets DIR
/// --listen tls/ROBOT:7447` plus `extra`), and zenohd started with it in the robot's namespace,
/// listening (not just its configuration echoed, which names the port too).
fn secrets_and_router(
    hosts: &TwoHosts,
    zenohd: &std::path::Path,
    dir: &std::path::Path,
    endpoint: &str,
    extra: &[&str],
) -> (PathBuf, Launched) {
    let secrets = dir.join("secrets");
    let mut made = Command::new(bin_dir().join("timeless-launch"));
    assert!(made.arg("secrets").arg(&secrets).args(["--listen", endpoint]).args(extra).status().unwrap().success());
    let mut router = Command::new("ip");
    router.args(["netns", "exec", &hosts.robot]).arg(zenohd).arg("-c").arg(secrets.join("router.json5"));
    let mut router = Launched::spawn(router);
    router.wait_for("Zenoh can be reached at", Duration::from_secs(30));
    (secrets, router)
}

#[test]
#[ignore = "needs root (ip netns) and zenohd: .ci/run runs it with --include-ignored"]
fn robot_and_workstation_in_two_namespaces_learn_the_loopback_curve() {
    let (hosts, zenohd) = two_hosts("2h");
    let (dir, ns) = scratch("two-hosts");
    let endpoint = format!("tls/{}:7447", hosts.robot_ip);
    // Every message through the router: peers would advertise loopback addresses of their own host.
    let spec = small_stack("two-hosts", Clock::Sim).set("learner", "episodes", 6);
    let file = write_launch(&dir, &spec);
    // The router's configuration listens on the robot's address on the link, over TLS.
    let (secrets, mut router) = secrets_and_router(&hosts, &zenohd, &dir, &endpoint, &[]);

    let secrets_arg = secrets.display().to_string();
    let common = ["--connect", endpoint.as_str(), "--links", "router", "--secrets", secrets_arg.as_str()];
    let (robot_runs, workstation_runs) = (dir.join("robot"), dir.join("workstation"));
    let robot_args: Vec<&str> = common.iter().copied().chain(["--only", "plant,perception"]).collect();
    let workstation_args: Vec<&str> = common.iter().copied().chain(["--only", "controller,learner"]).collect();
    let mut robot = Launched::start_in(Some(&hosts.robot), &file, &ns, &robot_runs, &robot_args);
    let mut workstation =
        Launched::start_in(Some(&hosts.workstation), &file, &ns, &workstation_runs, &workstation_args);
    // Nodes on the workstation the router refuses: one with the stack's certificate but no
    // password, one with the probe's password but a certificate of another authority.
    let path = |dir: &std::path::Path, file: &str| dir.join(file).display().to_string();
    let tls_only = format!(
        "{{ transport: {{ link: {{ tls: {{ root_ca_certificate: {:?}, connect_certificate: {:?}, connect_private_key: {:?} }} }} }} }}",
        path(&secrets, "ca.pem"),
        path(&secrets, "stack.pem"),
        path(&secrets, "stack-key.pem")
    );
    let other = dir.join("other");
    let mut made = Command::new(bin_dir().join("timeless-launch"));
    assert!(made.arg("secrets").arg(&other).arg("--tls").status().unwrap().success());
    let mut forged = std::fs::read_to_string(secrets.join("probe.json5")).unwrap();
    for file in ["stack-key.pem", "stack.pem"] {
        forged = forged.replace(&path(&secrets, file), &path(&other, file));
    }
    for (name, config) in [("no-password", tls_only), ("forged-certificate", forged)] {
        let file = dir.join(format!("{name}.json5"));
        std::fs::write(&file, config).unwrap();
        let stranger = Command::new("ip")
            .args(["netns", "exec", &hosts.workstation])
            .arg(bin_dir().join("timeless-controller"))
            .args(["--connect", &endpoint, "--ns", &format!("{ns}-{name}")])
            .arg("--zenoh-config")
            .arg(&file)
            .output()
            .unwrap();
        let said = String::from_utf8_lossy(&stranger.stderr);
        assert!(!stranger.status.success() && said.contains("opening the zenoh session"), "{name}: {said}");
    }
    let ws = workstation.finish(Duration::from_secs(240));
    let rb = robot.finish(Duration::from_secs(60));
    let _ = router.child.kill();
    let _ = router.child.wait();
    assert!(ws.success(), "workstation:\n{}\nrobot:\n{}", workstation.output(), robot.output());
    assert!(rb.success(), "robot:\n{}", robot.output());
    let across = curve(&workstation_runs);
    assert_eq!(across.len(), 6, "{}", workstation.output());
    assert!(across[5] < across[0], "the run did not learn: {across:?}");

    // The same stack on loopback, sim time: the same curve, bit for bit.
    let loopback_runs = dir.join("loopback");
    run_to_end(&file, &format!("{ns}-lo"), &loopback_runs, &[]);
    assert_eq!(across, curve(&loopback_runs), "two hosts changed the curve");
    // Each launcher ran its own half only.
    let started = |runs: &std::path::Path, node: &str| runs.join("latest").join(format!("{node}.log")).exists();
    assert!(started(&robot_runs, "plant") && !started(&robot_runs, "learner"), "{}", robot.output());
    assert!(started(&workstation_runs, "learner") && !started(&workstation_runs, "plant"), "{}", workstation.output());
}

#[test]
#[ignore = "needs root (ip netns) and zenohd: .ci/run runs it with --include-ignored"]
fn a_fleet_in_one_namespace_feeds_a_learner_in_the_other_with_the_loopback_curve() {
    let (hosts, zenohd) = two_hosts("2f");
    let (dir, ns) = scratch("two-hosts-fleet");
    let endpoint = format!("tls/{}:7447", hosts.robot_ip);
    let mut spec = small_stack("two-hosts-fleet", Clock::Sim).set("learner", "episodes", 4);
    spec.fleet = Some(2);
    let file = write_launch(&dir, &spec);
    let (secrets, mut router) = secrets_and_router(&hosts, &zenohd, &dir, &endpoint, &["--fleet", "2"]);

    let secrets_arg = secrets.display().to_string();
    let common = ["--connect", endpoint.as_str(), "--links", "router", "--secrets", secrets_arg.as_str()];
    let (robot_runs, workstation_runs) = (dir.join("robots"), dir.join("workstation"));
    let robot_args: Vec<&str> = common.iter().copied().chain(["--only", "robots"]).collect();
    let workstation_args: Vec<&str> = common.iter().copied().chain(["--only", "learner"]).collect();
    let mut robots = Launched::start_in(Some(&hosts.robot), &file, &ns, &robot_runs, &robot_args);
    let mut workstation =
        Launched::start_in(Some(&hosts.workstation), &file, &ns, &workstation_runs, &workstation_args);
    let ws = workstation.finish(Duration::from_secs(240));
    let rb = robots.finish(Duration::from_secs(60));
    let _ = router.child.kill();
    let _ = router.child.wait();
    assert!(ws.success(), "workstation:\n{}\nrobots:\n{}", workstation.output(), robots.output());
    assert!(rb.success(), "robots:\n{}", robots.output());
    let across = curve(&workstation_runs);
    assert_eq!(across.len(), 4, "{}", workstation.output());

    let loopback_runs = dir.join("loopback");
    run_to_end(&file, &format!("{ns}-lo"), &loopback_runs, &[]);
    assert_eq!(across, curve(&loopback_runs), "two hosts changed the fleet's curve");
    let started = |runs: &std::path::Path, node: &str| runs.join("latest").join(format!("{node}.log")).exists();
    for i in 0..2 {
        assert!(started(&robot_runs, &format!("robot-{i}-controller")), "{}", robots.output());
        assert!(!started(&workstation_runs, &format!("robot-{i}-plant")), "{}", workstation.output());
    }
    assert!(started(&workstation_runs, "learner") && !started(&robot_runs, "learner"));
}
