//! Everything a run needs before its first node starts: the checked launch file with the
//! command line's overrides, the binaries, the run folder, the credentials, the router, and
//! the launcher's own session.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};
use timeless_node::{SessionConfig, UsageError};

use crate::file::{LaunchFile, Links};
use crate::machine::{LaunchPlan, START_TIMEOUT};
use crate::node::{NodeSpec, RunFlags};
use crate::Cli;
use timeless_node::credentials::Secrets;
use timeless_node::credentials::StackCertificates;

/// A prepared run.
pub struct Run {
    /// The launch file, with the command line's overrides.
    pub file: LaunchFile,
    /// The nodes this launcher starts.
    pub local: Vec<NodeSpec>,
    /// What every node gets from the run.
    pub flags: RunFlags,
    /// Each local node's Zenoh configuration (its credentials), where the run authenticates.
    pub zenoh_configs: BTreeMap<String, PathBuf>,
    /// Where the node binaries are.
    pub bin_dir: PathBuf,
    /// The run folder.
    pub run_dir: PathBuf,
    /// The launcher's session (liveliness and heartbeats).
    pub session: zenoh::Session,
    /// The embedded router, while the run lasts (`None` with `--connect`).
    pub router: Option<zenoh::Session>,
}

impl Run {
    /// Prepares the run `cli` describes; bad input is a [`UsageError`] naming the field.
    pub async fn prepare(cli: &Cli) -> Result<Self> {
        let path = cli.file.clone().ok_or_else(|| UsageError::new("file", "a launch file is needed"))?;
        let mut file = LaunchFile::read(&path)?;
        file.apply(&cli.overrides)?;
        let bin_dir = match &cli.bin_dir {
            Some(d) => d.clone(),
            None => std::env::current_exe()?
                .parent()
                .map(Path::to_path_buf)
                .ok_or_else(|| anyhow!("no executable folder"))?,
        };
        ensure_binaries(&file, &bin_dir)?;
        let run_dir = run_folder(&cli.runs_dir, &file.name)?;
        let auth = stack_secrets(cli, &file, &run_dir)?;
        let (endpoint, router) = match &cli.connect {
            Some(ep) => (ep.clone(), None),
            None => {
                let (endpoint, router) = embedded_router(&file, auth.as_ref()).await?;
                (endpoint, Some(router))
            }
        };
        let mut own = SessionConfig::client(&endpoint);
        if let Some(auth) = &auth {
            own.file = Some(auth.session_file("launch")?);
        }
        let session = zenoh::open(own.build()?).await.map_err(|e| anyhow!("{e}")).context("connecting the launcher")?;
        let local = file.local_nodes(&cli.overrides.only);
        let scheme = if file.tls { "tls" } else { "tcp" };
        let flags = RunFlags {
            endpoint,
            ns: file.ns.clone(),
            clock: file.clock,
            peer_listen: (file.links == Links::Peer).then(|| format!("{scheme}/127.0.0.1:0")),
            run_dir: run_dir.clone(),
            rerun: cli.rerun.clone(),
            // The learner starts once every node is up, viz included, so the recording has every
            // episode; after that only the control path can pause an episode.
            wait_for: file.nodes.iter().map(|n| n.name.clone()).filter(|n| n != "learner").collect(),
        };
        let mut zenoh_configs = BTreeMap::new();
        for node in local.iter().filter(|n| n.flag("zenoh-config").is_none()) {
            let path = node_session_file(node, &flags, auth.as_ref(), &run_dir.join("secrets"))?;
            zenoh_configs.insert(node.name.clone(), path);
        }
        Ok(Self { file, local, flags, zenoh_configs, bin_dir, run_dir, session, router })
    }

    /// What the launcher's machine needs.
    pub fn machine_plan(&self) -> LaunchPlan {
        LaunchPlan {
            local: self.local.iter().map(|n| (n.name.clone(), n.restart)).collect(),
            expected: self.file.nodes.iter().map(|n| n.name.clone()).collect(),
            run_dir: self.run_dir.display().to_string(),
            start_timeout: START_TIMEOUT,
            plants: self.file.nodes.iter().filter(|n| n.kind == "plant").map(|n| n.name.clone()).collect(),
        }
    }

    /// The local node named `name`.
    pub fn node(&self, name: &str) -> &NodeSpec {
        self.local.iter().find(|n| n.name == name).expect("the machine spawns only local nodes")
    }
}

/// `runs/<name>-<UTC timestamp>/`, and `runs/latest` pointing at it.
fn run_folder(runs: &Path, name: &str) -> Result<PathBuf> {
    let stamp = jiff::Timestamp::now().strftime("%Y%m%d-%H%M%S");
    let run_dir = runs.join(format!("{name}-{stamp}"));
    std::fs::create_dir_all(&run_dir).with_context(|| format!("creating {}", run_dir.display()))?;
    let latest = runs.join("latest");
    let _ = std::fs::remove_file(&latest);
    let _ = std::os::unix::fs::symlink(run_dir.file_name().expect("named"), &latest);
    eprintln!("[launch] run folder {}", run_dir.display());
    Ok(run_dir)
}

/// Checks that every node binary exists; under `cargo run`, builds the missing ones first, with
/// the README's own build command (the whole workspace, one feature resolution), so the tests and
/// `timeless-exp` that come next compile no dependency again.
fn ensure_binaries(file: &LaunchFile, bin_dir: &Path) -> Result<()> {
    let missing: Vec<String> = file
        .nodes
        .iter()
        .filter(|n| n.command.is_none())
        .map(NodeSpec::binary)
        .filter(|b| !bin_dir.join(b).exists())
        .collect();
    if missing.is_empty() {
        return Ok(());
    }
    let Some(cargo) = std::env::var_os("CARGO") else {
        bail!(
            "{} not found in {}: build them (cargo build --release --workspace)",
            missing.join(", "),
            bin_dir.display()
        );
    };
    eprintln!("[launch] {} missing: cargo build --release --workspace", missing.join(", "));
    let mut cmd = std::process::Command::new(cargo);
    cmd.args(["build", "--workspace"]);
    // What `cargo run` set for this binary must not reach the build: a build script that reads
    // CARGO_MANIFEST_DIR (ring's) would otherwise be rebuilt, with all that depends on it, by
    // every later cargo command.
    for (key, _) in std::env::vars_os() {
        let key = key.to_string_lossy().into_owned();
        let set_by_run = [
            "CARGO_MANIFEST_DIR",
            "CARGO_MANIFEST_PATH",
            "CARGO_CRATE_NAME",
            "CARGO_BIN_NAME",
            "CARGO_PRIMARY_PACKAGE",
        ];
        if key.starts_with("CARGO_PKG_") || set_by_run.contains(&key.as_str()) {
            cmd.env_remove(key);
        }
    }
    if bin_dir.file_name().is_some_and(|n| n == "release") {
        cmd.arg("--release");
    }
    if !cmd.status().context("running cargo build")?.success() {
        bail!("cargo build --workspace failed (the nodes {} are missing)", missing.join(", "));
    }
    Ok(())
}

/// The embedded router on loopback: its endpoint and session.
async fn embedded_router(file: &LaunchFile, auth: Option<&StackAuth>) -> Result<(String, zenoh::Session)> {
    let port = if file.port == 0 { timeless_node::free_port()? } else { file.port };
    let scheme = if file.tls { "tls" } else { "tcp" };
    let endpoint = format!("{scheme}/127.0.0.1:{port}");
    let mut config = SessionConfig::router(&endpoint);
    if let Some(auth) = auth {
        config.file = Some(auth.session_file("router")?);
        crate::refusals::RefusalLog::install();
    }
    let router =
        zenoh::open(config.build()?).await.map_err(|e| anyhow!("{e}")).context("starting the embedded router")?;
    eprintln!("[launch] embedded zenoh router on {endpoint}");
    Ok((endpoint, router))
}

/// Writes the Zenoh configuration node `node` is handed (`--zenoh-config`): complete, so a node
/// in any language that opens its session from it alone links as the Rust nodes do: its mode,
/// endpoints, scouting and link rule (the same [`SessionConfig::settings`] its flags give),
/// and, under auth, its credentials and the access control it applies to what it accepts.
fn node_session_file(node: &NodeSpec, run: &RunFlags, auth: Option<&StackAuth>, dir: &Path) -> Result<PathBuf> {
    let links = SessionConfig::from_flags(&node.run_flags(run, None, false))
        .map_err(|e| UsageError::new(format!("{}.mode", node.name), format!("{e:#}")))?;
    let text = match auth {
        Some(auth) => auth.secrets.node_config_json5(&node.user(), &links)?,
        None => {
            let mut config = serde_json::json!({});
            links.write_into(&mut config);
            format!("{config:#}\n")
        }
    };
    timeless_node::credentials::private_dir(dir)?;
    timeless_node::credentials::write_private(dir, &format!("{}.json5", node.user()), &text)
}

/// The run's credentials and where its sessions' configurations go.
struct StackAuth {
    secrets: Secrets,
    sessions: PathBuf,
}

impl StackAuth {
    /// Writes the configuration file of session `user`; returns its path.
    fn session_file(&self, user: &str) -> Result<PathBuf> {
        self.secrets.write_session(user, user != "probe", &self.sessions)
    }
}

/// `None` without auth; else the shared set of `--secrets`, or fresh ones for this run.
fn stack_secrets(cli: &Cli, file: &LaunchFile, run_dir: &Path) -> Result<Option<StackAuth>> {
    if !file.auth {
        if file.tls {
            let why = "tls = true needs auth = true (the run's certificates live with its credentials)";
            return Err(UsageError::new("tls", why).into());
        }
        return Ok(None);
    }
    if let Some(node) = file.nodes.iter().find(|n| n.flag("zenoh-config").is_some()) {
        let why = format!("{}.zenoh_config and auth = true: the launcher writes each node's Zenoh config; set auth = false to use your own", node.name);
        return Err(UsageError::new("auth", why).into());
    }
    let sessions = run_dir.join("secrets");
    let mut secrets = match (&cli.secrets, &cli.connect) {
        (Some(dir), _) => Secrets::read(dir).map_err(|e| UsageError::new("secrets", format!("{e:#}")))?,
        (None, Some(_)) => {
            let why = "an external router (--connect) needs shared credentials: make them with `timeless-launch secrets DIR`, start the router with DIR/router.json5 and pass --secrets DIR (or --no-auth)";
            return Err(UsageError::new("auth", why).into());
        }
        (None, None) => {
            let mut users: Vec<String> = ["router", "launch", "probe"].map(String::from).to_vec();
            users.extend(file.nodes.iter().map(NodeSpec::user));
            Secrets::generate(&sessions, &users.iter().map(String::as_str).collect::<Vec<_>>())?
        }
    };
    if let Some(node) = file.nodes.iter().find(|n| !secrets.has(&n.user())) {
        return Err(UsageError::new("secrets", format!("no user `{}` in the credentials", node.user())).into());
    }
    let tls_wanted = file.tls || cli.connect.as_deref().is_some_and(|e| e.starts_with("tls/"));
    if tls_wanted && secrets.tls.is_none() {
        match &cli.secrets {
            Some(dir) => {
                let why = format!(
                    "no certificates in {} (make them with `timeless-launch secrets DIR --tls`)",
                    dir.display()
                );
                return Err(UsageError::new("tls", why).into());
            }
            None => secrets.tls = Some(StackCertificates::generate(&sessions, &[])?),
        }
    }
    let auth = StackAuth { secrets, sessions };
    eprintln!(
        "[launch] authentication on (only this run's sessions are admitted): a viewer or a probe joins with ZENOH_CONFIG={}",
        auth.session_file("probe")?.display()
    );
    Ok(Some(auth))
}
