//! The race's certificate authority and the server's certificate, made with rcgen (ECDSA
//! P-256, which rustls verifies with ring like the rest of Zenoh's TLS).
//!
//! The CA signs exactly one certificate, the server's, and its private key is dropped as soon
//! as it has: it is never written anywhere. A leaked folder can therefore not mint a second
//! server that the agents would trust; the price is that adding a host name means running
//! `pitwall secure init` again (a new CA, new accounts), which for one race is no price.

use std::time::Duration;

use rcgen::{
    BasicConstraints, CertificateParams, DistinguishedName, DnType, ExtendedKeyUsagePurpose, IsCa,
    KeyPair, KeyUsagePurpose,
};
use time::OffsetDateTime;

/// How long the certificates are valid: a season of races, not forever.
pub const VALID_FOR: Duration = Duration::from_secs(400 * 24 * 3600);
/// Valid from a little before now, so that a server whose clock is a bit behind accepts them.
const BACKDATE: Duration = Duration::from_secs(3600);

/// What [`issue`] made, as PEM text.
pub struct Issued {
    /// The CA certificate: public, every agent trusts it.
    pub ca_pem: String,
    /// The server's certificate, for the host names and addresses given.
    pub server_pem: String,
    /// The server's private key (PKCS#8): secret.
    pub server_key_pem: String,
}

/// A fresh CA for `race`, and a server certificate signed by it whose subject alternative
/// names are `hosts` (DNS names, or IP addresses: an agent connecting to `tls/HOST:PORT`
/// checks HOST against them).
pub fn issue(race: &str, hosts: &[String]) -> Result<Issued, rcgen::Error> {
    let now = OffsetDateTime::now_utc();
    let (from, until) = (now - BACKDATE, now + VALID_FOR);

    let ca_key = KeyPair::generate()?;
    let mut ca = CertificateParams::default();
    ca.distinguished_name = name(&format!("pitwall race {race} CA"));
    // Path length 0: it may sign the server's certificate, not another CA.
    ca.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    ca.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
    (ca.not_before, ca.not_after) = (from, until);
    let ca_cert = ca.self_signed(&ca_key)?;

    let server_key = KeyPair::generate()?;
    let mut server = CertificateParams::new(hosts.to_vec())?;
    server.distinguished_name = name(&format!("pitwall race {race} server"));
    server.is_ca = IsCa::ExplicitNoCa;
    server.key_usages = vec![KeyUsagePurpose::DigitalSignature];
    server.extended_key_usages = vec![ExtendedKeyUsagePurpose::ServerAuth];
    (server.not_before, server.not_after) = (from, until);
    let server_cert = server.signed_by(&server_key, &ca_cert, &ca_key)?;
    drop(ca_key);

    Ok(Issued {
        ca_pem: ca_cert.pem(),
        server_pem: server_cert.pem(),
        server_key_pem: server_key.serialize_pem(),
    })
}

fn name(common_name: &str) -> DistinguishedName {
    let mut dn = DistinguishedName::new();
    dn.push(DnType::CommonName, common_name);
    dn
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_ca_and_a_server_certificate_come_out_as_pem() {
        let hosts = vec!["localhost".to_owned(), "127.0.0.1".to_owned()];
        let i = issue("r", &hosts).unwrap();
        assert!(i.ca_pem.starts_with("-----BEGIN CERTIFICATE-----"));
        assert!(i.server_pem.starts_with("-----BEGIN CERTIFICATE-----"));
        assert!(i.server_key_pem.starts_with("-----BEGIN PRIVATE KEY-----"));
        // Two runs, two CAs: nothing is derived from the race id.
        assert_ne!(issue("r", &hosts).unwrap().ca_pem, i.ca_pem);
    }
}
