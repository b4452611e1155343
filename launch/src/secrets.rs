//! Credentials for Zenoh's user/password authentication: one user per session (the router,
//! the launcher, each node, and `probe` for a viewer or a tool), the dictionary every accepting
//! side checks them against, and one JSON5 configuration fragment per session.
//!
//! The launcher makes fresh ones for every run on its embedded router; `timeless-launch
//! secrets DIR` makes a set to share between machines and an external router (zenohd).

use std::collections::BTreeMap;
use std::io::{Read, Write};
use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};

use crate::certs::StackCertificates;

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

fn write_owner_only(path: &Path, text: &str) -> Result<()> {
    let mut file = std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .mode(0o600)
        .open(path)
        .with_context(|| format!("writing {}", path.display()))?;
    file.write_all(text.as_bytes()).with_context(|| format!("writing {}", path.display()))?;
    // An existing file keeps its mode on open: make sure nobody else can read a password.
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o600))?;
    Ok(())
}

impl Secrets {
    /// Fresh random passwords for `users`, written to `dir` (made with mode 0700).
    pub fn generate(dir: &Path, users: &[&str]) -> Result<Self> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o700))?;
        let mut map = BTreeMap::new();
        for user in users {
            map.insert(user.to_string(), random_password()?);
        }
        let text: String = map.iter().map(|(u, p)| format!("{u}:{p}\n")).collect();
        let dictionary = std::path::absolute(dir.join(DICTIONARY))?;
        write_owner_only(&dictionary, &text)?;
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

    /// The Zenoh configuration of session `user` (JSON5): its credentials, and the dictionary
    /// to check incoming sessions against unless `checks` is false (a probe only connects);
    /// with TLS files, the TLS transport's (mutual authentication).
    pub fn session_json5(&self, user: &str, checks: bool) -> Result<String> {
        Ok(format!("{{ {} }}\n", self.session_members(user, checks)?))
    }

    /// The top-level members of [`Secrets::session_json5`] (`transport: …, access_control: …`).
    fn session_members(&self, user: &str, checks: bool) -> Result<String> {
        let Some(password) = self.users.get(user) else {
            bail!("no user `{user}` in {}", self.dictionary.display());
        };
        let dictionary = match checks {
            true => format!(", dictionary_file: {:?}", self.dictionary.display().to_string()),
            false => String::new(),
        };
        let tls = self.tls.as_ref().map(|t| format!(", {}", t.json5())).unwrap_or_default();
        let acl = if checks { format!(", {}", self.policy_acl()) } else { String::new() };
        Ok(format!(
            "transport: {{ auth: {{ usrpwd: {{ user: {user:?}, password: {password:?}{dictionary} }} }}{tls} }}{acl}"
        ))
    }

    /// Zenoh access control on every accepting session: a policy (`…/learner/policy`) is
    /// taken only from the learner's user, or from the router, which applies the same rule to
    /// what it forwards. Every other admitted session (the probe, a viewer, the other nodes) may
    /// subscribe to policies but not publish one.
    fn policy_acl(&self) -> String {
        let others: Vec<String> =
            self.users.keys().filter(|u| *u != "learner" && *u != "router").map(|u| format!("{u:?}")).collect();
        format!(
            "access_control: {{ enabled: true, default_permission: \"allow\", rules: [{{ id: \"policy-only-from-the-learner\", messages: [\"put\"], flows: [\"ingress\"], permission: \"deny\", key_exprs: [\"timeless/**/learner/policy\"] }}], subjects: [{{ id: \"not-the-learner\", usernames: [{}] }}], policies: [{{ rules: [\"policy-only-from-the-learner\"], subjects: [\"not-the-learner\"] }}] }}",
            others.join(", ")
        )
    }

    /// A whole zenohd configuration: router mode, multicast scouting off, `listen` (else
    /// zenohd's `-l`), and the router's credentials with the dictionary.
    pub fn router_json5(&self, listen: &[String]) -> Result<String> {
        let auth = self.session_members("router", true)?;
        let endpoints: Vec<String> = listen.iter().map(|e| format!("{e:?}")).collect();
        Ok(format!(
            "// zenohd -c this file: only sessions with a user of the dictionary are admitted.\n{{\n  mode: \"router\",\n  scouting: {{ multicast: {{ enabled: false }} }},\n  listen: {{ endpoints: [{}] }},\n  {auth}\n}}\n",
            endpoints.join(", ")
        ))
    }

    /// Writes `text` to `dir/name` (mode 0600); returns its path.
    pub fn write_private(dir: &Path, name: &str, text: &str) -> Result<PathBuf> {
        let path = std::path::absolute(dir.join(name))?;
        write_owner_only(&path, text)?;
        Ok(path)
    }

    /// Writes [`Secrets::session_json5`] to `dir/<user>.json5` (mode 0600); returns its path.
    pub fn write_session(&self, user: &str, checks: bool, dir: &Path) -> Result<PathBuf> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o700))?;
        Self::write_private(dir, &format!("{user}.json5"), &self.session_json5(user, checks)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
            Secrets::write_private(&dir, "router.json5", &read.router_json5(&["tcp/10.0.0.1:7447".into()]).unwrap())
                .unwrap();
        let parsed = zenoh::Config::from_file(&router).unwrap();
        assert_eq!(parsed.get_json("mode").unwrap(), "\"router\"");
        assert_eq!(parsed.get_json("listen/endpoints").unwrap(), "[\"tcp/10.0.0.1:7447\"]");
        assert_eq!(parsed.get_json("transport/auth/usrpwd/user").unwrap(), "\"router\"");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
