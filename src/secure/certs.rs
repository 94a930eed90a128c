//! The race's certificate authority, the server's certificate and, with `--auth
//! certificate`, one client certificate per account, made with rcgen (ECDSA P-256, which
//! rustls verifies with ring like the rest of Zenoh's TLS).
//!
//! The CA signs the server's certificate and the clients' in one go, and its private key is
//! dropped as soon as it has: it is never written anywhere. A leaked folder can therefore not
//! mint a second server that the agents would trust, nor a second car that the server would
//! take; the price is that adding a host name or a car means running `pitwall secure init`
//! again (a new CA, new accounts), which for one race is no price.

use std::time::Duration;

use rcgen::{
    BasicConstraints, Certificate, CertificateParams, DistinguishedName, DnType,
    ExtendedKeyUsagePurpose, IsCa, KeyPair, KeyUsagePurpose,
};
use time::OffsetDateTime;

/// How long the certificates are valid: a season of races, not forever.
pub const VALID_FOR: Duration = Duration::from_secs(400 * 24 * 3600);
/// Valid from a little before now, so that a server whose clock is a bit behind accepts them.
const BACKDATE: Duration = Duration::from_secs(3600);

/// A certificate and its private key (PKCS#8), as PEM text.
pub struct KeyedCert {
    pub cert_pem: String,
    pub key_pem: String,
}

/// What [`issue`] made, as PEM text.
pub struct Issued {
    /// The CA certificate: public, every agent (and, with client certificates, the server)
    /// trusts it.
    pub ca_pem: String,
    /// The server's certificate, for the host names and addresses given, and its key: secret.
    pub server: KeyedCert,
    /// One client certificate per common name asked for, in the order asked, with its key.
    pub clients: Vec<(String, KeyedCert)>,
}

/// A fresh CA for `race`, a server certificate signed by it whose subject alternative names
/// are `hosts` (DNS names, or IP addresses: an agent connecting to `tls/HOST:PORT` checks HOST
/// against them), and one client certificate for each of `clients`, whose common name it is
/// (what Zenoh's access control matches as `cert_common_names`).
pub fn issue(race: &str, hosts: &[String], clients: &[String]) -> Result<Issued, rcgen::Error> {
    let now = OffsetDateTime::now_utc();
    let validity = (now - BACKDATE, now + VALID_FOR);

    let ca_key = KeyPair::generate()?;
    let mut ca = CertificateParams::default();
    ca.distinguished_name = name(&format!("pitwall race {race} CA"));
    // Path length 0: it may sign the server's and the clients' certificates, not another CA.
    ca.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    ca.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
    (ca.not_before, ca.not_after) = validity;
    let ca_cert = ca.self_signed(&ca_key)?;

    let signer = (&ca_cert, &ca_key);
    let mut server = CertificateParams::new(hosts.to_vec())?;
    server.distinguished_name = name(&format!("pitwall race {race} server"));
    let server = leaf(server, ExtendedKeyUsagePurpose::ServerAuth, validity, signer)?;
    let clients = clients
        .iter()
        .map(|cn| {
            // No subject alternative name: a client is named by its common name alone.
            let mut params = CertificateParams::default();
            params.distinguished_name = name(cn);
            Ok((cn.clone(), leaf(params, ExtendedKeyUsagePurpose::ClientAuth, validity, signer)?))
        })
        .collect::<Result<_, rcgen::Error>>()?;
    drop(ca_key);

    Ok(Issued { ca_pem: ca_cert.pem(), server, clients })
}

/// An end-entity certificate for one purpose (server or client authentication), with a fresh
/// key, signed by the CA.
fn leaf(
    mut params: CertificateParams,
    purpose: ExtendedKeyUsagePurpose,
    (not_before, not_after): (OffsetDateTime, OffsetDateTime),
    (ca_cert, ca_key): (&Certificate, &KeyPair),
) -> Result<KeyedCert, rcgen::Error> {
    let key = KeyPair::generate()?;
    params.is_ca = IsCa::ExplicitNoCa;
    params.key_usages = vec![KeyUsagePurpose::DigitalSignature];
    params.extended_key_usages = vec![purpose];
    (params.not_before, params.not_after) = (not_before, not_after);
    let cert = params.signed_by(&key, ca_cert, ca_key)?;
    Ok(KeyedCert { cert_pem: cert.pem(), key_pem: key.serialize_pem() })
}

fn name(common_name: &str) -> DistinguishedName {
    let mut dn = DistinguishedName::new();
    dn.push(DnType::CommonName, common_name);
    dn
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The DER inside a PEM certificate (standard base64, padded).
    fn der(pem: &str) -> Vec<u8> {
        const ABC: &[u8] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
        let body: Vec<u32> = pem
            .lines()
            .filter(|l| !l.starts_with("-----"))
            .flat_map(|l| l.bytes())
            .filter(|b| *b != b'=')
            .map(|b| ABC.iter().position(|c| *c == b).unwrap() as u32)
            .collect();
        let mut out = Vec::new();
        for chunk in body.chunks(4) {
            let n = chunk.iter().enumerate().fold(0, |n, (i, v)| n | v << (18 - 6 * i));
            out.extend(n.to_be_bytes()[1..chunk.len()].iter());
        }
        out
    }

    /// Whether the certificate's DER holds `text` as a UTF-8 string (how rcgen writes a name).
    fn holds(pem: &str, text: &str) -> bool {
        let mut needle = vec![0x0c, text.len() as u8];
        needle.extend(text.as_bytes());
        der(pem).windows(needle.len()).any(|w| w == needle)
    }

    #[test]
    fn a_ca_a_server_and_the_clients_come_out_as_pem() {
        let hosts = vec!["localhost".to_owned(), "127.0.0.1".to_owned()];
        let i = issue("r", &hosts, &[]).unwrap();
        assert!(i.ca_pem.starts_with("-----BEGIN CERTIFICATE-----"));
        assert!(i.server.cert_pem.starts_with("-----BEGIN CERTIFICATE-----"));
        assert!(i.server.key_pem.starts_with("-----BEGIN PRIVATE KEY-----"));
        assert!(i.clients.is_empty());
        // Two runs, two CAs: nothing is derived from the race id.
        assert_ne!(issue("r", &hosts, &[]).unwrap().ca_pem, i.ca_pem);

        let names = ["car-a".to_owned(), "viewer".to_owned()];
        let i = issue("r", &hosts, &names).unwrap();
        let got: Vec<&str> = i.clients.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(got, names);
        for (cn, c) in &i.clients {
            assert!(holds(&c.cert_pem, cn), "{cn}");
            assert!(c.key_pem.starts_with("-----BEGIN PRIVATE KEY-----"));
            assert_ne!(c.key_pem, i.server.key_pem);
        }
        assert!(holds(&i.server.cert_pem, "pitwall race r server"));
        assert!(!holds(&i.clients[0].1.cert_pem, "viewer"));
    }
}
