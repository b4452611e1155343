//! Certificates for Zenoh's TLS transport with mutual authentication: a certificate authority
//! made for one stack, and one certificate it signs for every session of that stack (server
//! and client use), valid for the hosts the router listens on plus loopback. A session admits
//! a TLS peer only if the peer's certificate chains to that authority.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use rcgen::{BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, KeyPair, KeyUsagePurpose};

use super::private::write_private;

/// The authority's certificate, inside a secrets folder.
pub const CA: &str = "ca.pem";
/// The stack's certificate.
pub const CERTIFICATE: &str = "stack.pem";
/// Its private key (mode 0600).
pub const KEY: &str = "stack-key.pem";

/// The TLS files of one stack.
#[derive(Debug, Clone, PartialEq)]
pub struct StackCertificates {
    /// The authority every session trusts.
    pub ca: PathBuf,
    /// The certificate every session presents.
    pub certificate: PathBuf,
    /// Its key.
    pub key: PathBuf,
}

impl StackCertificates {
    /// A new authority and a certificate for `hosts` (names or IP addresses) and loopback,
    /// written to `dir`. The authority's key is not kept: the set is complete as made.
    pub fn generate(dir: &Path, hosts: &[String]) -> Result<Self> {
        let ca_key = KeyPair::generate().context("making the authority's key")?;
        let mut ca_params = CertificateParams::new(Vec::<String>::new())?;
        ca_params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
        ca_params.distinguished_name.push(DnType::CommonName, "timeless stack authority");
        ca_params.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::DigitalSignature];
        let ca = ca_params.self_signed(&ca_key).context("signing the authority")?;

        let mut names: Vec<String> = hosts.to_vec();
        for loopback in ["127.0.0.1", "localhost"] {
            if !names.iter().any(|h| h == loopback) {
                names.push(loopback.into());
            }
        }
        let key = KeyPair::generate().context("making the stack's key")?;
        let mut params = CertificateParams::new(names).context("the certificate's host names")?;
        params.distinguished_name.push(DnType::CommonName, "timeless stack");
        params.extended_key_usages = vec![ExtendedKeyUsagePurpose::ServerAuth, ExtendedKeyUsagePurpose::ClientAuth];
        let certificate = params.signed_by(&key, &ca, &ca_key).context("signing the stack's certificate")?;
        Ok(Self {
            ca: write_private(dir, CA, &ca.pem())?,
            certificate: write_private(dir, CERTIFICATE, &certificate.pem())?,
            key: write_private(dir, KEY, &key.serialize_pem())?,
        })
    }

    /// The set in `dir`, if it has one.
    pub fn find(dir: &Path) -> Result<Option<Self>> {
        let path = |name: &str| std::path::absolute(dir.join(name));
        let found = Self { ca: path(CA)?, certificate: path(CERTIFICATE)?, key: path(KEY)? };
        Ok([&found.ca, &found.certificate, &found.key].iter().all(|p| p.exists()).then_some(found))
    }

    /// `transport/link` of a session: trust the authority, present the certificate when
    /// listening and when connecting, and require the other side's (mutual TLS).
    pub fn link_config(&self) -> serde_json::Value {
        let path = |p: &PathBuf| p.display().to_string();
        serde_json::json!({ "tls": {
            "root_ca_certificate": path(&self.ca),
            "listen_certificate": path(&self.certificate),
            "listen_private_key": path(&self.key),
            "connect_certificate": path(&self.certificate),
            "connect_private_key": path(&self.key),
            "enable_mtls": true,
        }})
    }
}

/// The host of each `tls/HOST:PORT` endpoint.
pub fn tls_hosts(endpoints: &[String]) -> Vec<String> {
    endpoints
        .iter()
        .filter_map(|e| e.strip_prefix("tls/"))
        .filter_map(|a| a.rsplit_once(':').map(|(h, _)| h.trim_start_matches('[').trim_end_matches(']').to_string()))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_name_the_hosts_and_the_files_are_found_again() {
        let hosts = tls_hosts(&["tls/10.0.0.1:7447".into(), "tcp/127.0.0.1:1".into(), "tls/[::1]:7447".into()]);
        assert_eq!(hosts, vec!["10.0.0.1".to_string(), "::1".into()]);
        let dir = std::env::temp_dir().join(format!("timeless-certs-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        assert_eq!(StackCertificates::find(&dir).unwrap(), None);
        let made = StackCertificates::generate(&dir, &hosts).unwrap();
        assert_eq!(StackCertificates::find(&dir).unwrap(), Some(made.clone()));
        let pem = std::fs::read_to_string(&made.certificate).unwrap();
        assert!(pem.starts_with("-----BEGIN CERTIFICATE-----"), "{pem}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
