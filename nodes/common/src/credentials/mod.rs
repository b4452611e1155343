//! Credentials for Zenoh's user/password authentication: one user per session (the router,
//! the launcher, each node, and `probe` for a viewer or a tool), the dictionary every accepting
//! side checks them against, and one JSON5 configuration fragment per session.
//!
//! The launcher makes fresh ones for every run on its embedded router; `timeless-launch
//! secrets DIR` makes a set to share between machines and an external router (zenohd).

use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use serde_json::{json, Value};

use timeless_msgs::KEY_TABLE;

pub use certs::{tls_hosts, StackCertificates};
pub use private::{private_dir, write_private};

pub mod certs;
mod private;

/// The node programs of a stack: a user is one of them (`plant`, a fleet's `robot-2-plant`).
const NODE_KINDS: [&str; 5] = timeless_msgs::ALL_NODES;

/// The node kind of user `user` (`robot-2-plant` is a plant), or the user itself.
fn node_kind(user: &str) -> &str {
    user.strip_prefix("robot-").and_then(|r| r.split_once('-')).map_or(user, |(_, kind)| kind)
}

/// The dictionary's file name inside a secrets folder.
pub const DICTIONARY: &str = "dictionary";

/// Users a shared set holds: the stack's nodes, the router, the launcher and a probe.
pub const DEFAULT_USERS: [&str; 8] =
    ["router", "launch", "plant", "perception", "controller", "learner", "viz", "probe"];

/// A set of users and passwords, stored in `dir/dictionary` (`user:password` lines, mode 0600).
#[derive(Debug, Clone)]
pub struct Secrets {
    dictionary: PathBuf,
    users: BTreeMap<String, String>,
    /// The TLS files, where the set has them.
    pub tls: Option<StackCertificates>,
}

fn random_password() -> Result<String> {
    let mut bytes = [0u8; 16];
    std::fs::File::open("/dev/urandom").and_then(|mut f| f.read_exact(&mut bytes)).context("reading /dev/urandom")?;
    Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
}

impl Secrets {
    /// Fresh random passwords for `users`, written to `dir` (made with mode 0700).
    pub fn generate(dir: &Path, users: &[&str]) -> Result<Self> {
        private_dir(dir)?;
        let mut map = BTreeMap::new();
        for user in users {
            map.insert(user.to_string(), random_password()?);
        }
        let text: String = map.iter().map(|(u, p)| format!("{u}:{p}\n")).collect();
        let dictionary = write_private(dir, DICTIONARY, &text)?;
        Ok(Self { dictionary, users: map, tls: None })
    }

    /// Reads the set in `dir` (made by `timeless-launch secrets`).
    pub fn read(dir: &Path) -> Result<Self> {
        let dictionary = std::path::absolute(dir.join(DICTIONARY))?;
        let text = std::fs::read_to_string(&dictionary).with_context(|| format!("reading {}", dictionary.display()))?;
        let mut users = BTreeMap::new();
        for (i, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
            let Some((user, password)) = line.split_once(':') else {
                bail!("{} line {}: expected user:password", dictionary.display(), i + 1);
            };
            users.insert(user.trim().to_string(), password.trim().to_string());
        }
        Ok(Self { dictionary, users, tls: StackCertificates::find(dir)? })
    }

    /// Whether `user` has a password here.
    pub fn has(&self, user: &str) -> bool {
        self.users.contains_key(user)
    }

    /// The Zenoh configuration of session `user` (JSON, which Zenoh reads as JSON5): its
    /// credentials, and the dictionary to check incoming sessions against unless `checks` is
    /// false (a probe only connects); with TLS files, the TLS transport's (mutual authentication).
    pub fn session_json5(&self, user: &str, checks: bool) -> Result<String> {
        Ok(format!("{:#}\n", self.session_config(user, checks)?))
    }

    /// [`Secrets::session_json5`] as a JSON object (`transport`, `access_control`).
    pub fn session_config(&self, user: &str, checks: bool) -> Result<Value> {
        let Some(password) = self.users.get(user) else {
            bail!("no user `{user}` in {}", self.dictionary.display());
        };
        let mut usrpwd = json!({ "user": user, "password": password });
        let mut config = json!({ "transport": { "auth": {} } });
        if checks {
            usrpwd["dictionary_file"] = json!(self.dictionary.display().to_string());
            config["access_control"] = self.least_privilege_acl();
        }
        config["transport"]["auth"]["usrpwd"] = usrpwd;
        if let Some(tls) = &self.tls {
            config["transport"]["link"] = tls.link_config();
        }
        Ok(config)
    }

    /// Zenoh access control on every accepting session: least privilege on every key. Each key
    /// of the table ([`KEY_TABLE`]) is written (published, or answered as a queryable) only by
    /// the users of its writer nodes (`plant`, or a fleet's `robot-<i>-plant`), each node's
    /// heartbeat and liveliness token only by that node's users, and the probe (a viewer, a tool)
    /// writes nothing anywhere: it may subscribe and query. The router's own user is trusted: it
    /// applies the same rules to what it receives before forwarding it.
    fn least_privilege_acl(&self) -> Value {
        let users: Vec<&str> = self.users.keys().map(String::as_str).filter(|u| *u != "router").collect();
        let (mut rules, mut subjects, mut policies) = (Vec::new(), Vec::new(), Vec::new());
        let mut deny = |id: String, messages: &[&str], key: String, writers: &[&str]| {
            let others: Vec<&str> = users.iter().copied().filter(|u| !writers.contains(&node_kind(u))).collect();
            if others.is_empty() {
                return;
            }
            rules.push(json!({ "id": id, "messages": messages, "flows": ["ingress"], "permission": "deny", "key_exprs": [key] }));
            subjects.push(json!({ "id": format!("not-{id}"), "usernames": others }));
            policies.push(json!({ "rules": [id], "subjects": [format!("not-{id}")] }));
        };
        for entry in KEY_TABLE {
            let messages: &[&str] =
                if entry.kind == "service" { &["declare_queryable", "reply"] } else { &["put", "delete"] };
            deny(format!("write-{}", entry.name), messages, format!("timeless/**/{}", entry.suffix), entry.writers);
        }
        for kind in NODE_KINDS {
            deny(format!("heartbeat-{kind}"), &["put", "delete"], format!("timeless/**/heartbeat/{kind}"), &[kind]);
            deny(format!("alive-{kind}"), &["liveliness_token"], format!("timeless/**/alive/{kind}"), &[kind]);
        }
        if users.contains(&"probe") {
            rules.push(json!({
                "id": "probe-writes-nothing",
                "messages": ["put", "delete", "declare_queryable", "reply", "liveliness_token"],
                "flows": ["ingress"],
                "permission": "deny",
                "key_exprs": ["**"],
            }));
            subjects.push(json!({ "id": "probe", "usernames": ["probe"] }));
            policies.push(json!({ "rules": ["probe-writes-nothing"], "subjects": ["probe"] }));
        }
        json!({ "enabled": true, "default_permission": "allow", "rules": rules, "subjects": subjects, "policies": policies })
    }

    /// The configuration file a node with user `user` is handed: complete (its mode, endpoints,
    /// scouting and link rule from `links`, as [`SessionConfig::settings`] gives them), with its
    /// credentials and the access control it applies to what it accepts.
    pub fn node_config_json5(&self, user: &str, links: &crate::SessionConfig) -> Result<String> {
        let mut config = self.session_config(user, true)?;
        links.write_into(&mut config);
        Ok(format!("{config:#}\n"))
    }

    /// A whole zenohd configuration: router mode, multicast scouting off, `listen` (else
    /// zenohd's `-l`), and the router's credentials with the dictionary.
    pub fn router_json5(&self, listen: &[String]) -> Result<String> {
        let mut config = self.session_config("router", true)?;
        config["mode"] = json!("router");
        config["scouting"] = json!({ "multicast": { "enabled": false } });
        config["listen"] = json!({ "endpoints": listen });
        Ok(format!("// zenohd -c this file: only sessions with a user of the dictionary are admitted.\n{config:#}\n"))
    }

    /// Writes [`Secrets::session_json5`] to `dir/<user>.json5` (mode 0600); returns its path.
    pub fn write_session(&self, user: &str, checks: bool, dir: &Path) -> Result<PathBuf> {
        private_dir(dir)?;
        write_private(dir, &format!("{user}.json5"), &self.session_json5(user, checks)?)
    }
}

/// `timeless-launch secrets DIR`: a set to share between machines and their router: the
/// dictionary (the default users, and a fleet's robots' users), `router.json5` for zenohd,
/// `probe.json5` for a tool, and TLS certificates for `tls/` endpoints, `hosts` and loopback
/// when `tls` or a `tls/` endpoint asks for them.
pub fn make_shared(dir: &Path, listen: &[String], tls: bool, hosts: &[String], fleet: Option<u64>) -> Result<()> {
    let mut users: Vec<String> = DEFAULT_USERS.map(String::from).to_vec();
    for i in 0..fleet.unwrap_or(0) {
        users.extend(timeless_msgs::ROBOT_NODES.map(|n| format!("robot-{i}-{n}")));
    }
    let mut secrets = Secrets::generate(dir, &users.iter().map(String::as_str).collect::<Vec<_>>())?;
    let mut names = tls_hosts(listen);
    names.extend(hosts.iter().cloned());
    if tls || !names.is_empty() {
        let made = StackCertificates::generate(dir, &names)?;
        eprintln!("[launch] wrote {}, {} and {}", made.ca.display(), made.certificate.display(), made.key.display());
        secrets.tls = Some(made);
    }
    let router = write_private(dir, "router.json5", &secrets.router_json5(listen)?)?;
    let probe = secrets.write_session("probe", false, dir)?;
    eprintln!("[launch] wrote {}, {} and {}", dir.join(DICTIONARY).display(), router.display(), probe.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    #[test]
    fn generated_secrets_read_back_private_and_distinct() {
        let dir = std::env::temp_dir().join(format!("timeless-secrets-{}", std::process::id()));
        let made = Secrets::generate(&dir, &DEFAULT_USERS).unwrap();
        let read = Secrets::read(&dir).unwrap();
        assert_eq!(made.users, read.users);
        let passwords: std::collections::HashSet<&String> = read.users.values().collect();
        assert_eq!(passwords.len(), DEFAULT_USERS.len(), "every user has its own password");
        let mode = std::fs::metadata(dir.join(DICTIONARY)).unwrap().permissions().mode();
        assert_eq!(mode & 0o077, 0, "nobody else reads the dictionary");
        let config = read.write_session("plant", true, &dir).unwrap();
        let parsed = zenoh::Config::from_file(&config).unwrap();
        assert_eq!(parsed.get_json("transport/auth/usrpwd/user").unwrap(), "\"plant\"");
        let dictionary = parsed.get_json("transport/auth/usrpwd/dictionary_file").unwrap();
        assert!(dictionary.ends_with(&format!("/{DICTIONARY}\"")), "{dictionary}");
        assert!(read.session_json5("nobody", true).is_err());
        let router =
            write_private(&dir, "router.json5", &read.router_json5(&["tcp/10.0.0.1:7447".into()]).unwrap()).unwrap();
        let parsed = zenoh::Config::from_file(&router).unwrap();
        assert_eq!(parsed.get_json("mode").unwrap(), "\"router\"");
        assert_eq!(parsed.get_json("listen/endpoints").unwrap(), "[\"tcp/10.0.0.1:7447\"]");
        assert_eq!(parsed.get_json("transport/auth/usrpwd/user").unwrap(), "\"router\"");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
