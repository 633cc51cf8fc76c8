//! The fleet's public-key infrastructure, shared by both authenticated
//! transports (QUIC, and TLS over TCP): the identities certificates carry,
//! loading a node's certificate, key, the fleet CA and its revocation list,
//! the rustls configurations (TLS 1.3 only, mutual authentication), and
//! `a2uav-edge certs` (CA, certificates, revocation).
//!
//! Identities: every certificate is issued by the fleet CA with one DNS
//! subject-alternative name, `edge.a2uav` for σ or `uav-N.a2uav` for UAV N.
//! A client checks that the server is the next hop it meant to reach (the
//! name), a server requires a client certificate from the same CA and reads
//! the UAV id from it, so frames can be checked against who sent them.
//!
//! Files (written by `a2uav-edge certs init|issue|revoke`), in one folder:
//! `ca.pem` (+ `ca.key`, kept on the edge), `edge.pem`/`edge.key`,
//! `uav-N.pem`/`uav-N.key`, and `crl.pem` once a certificate is revoked.
//! A node that finds `crl.pem` refuses every peer whose certificate it
//! lists, in handshakes as server and as client.

use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Once};

use rustls::pki_types::pem::PemObject;
use rustls::pki_types::{CertificateDer, CertificateRevocationListDer, PrivateKeyDer};
use serde::{Deserialize, Serialize};

/// Who a certificate belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Identity {
    Edge,
    Uav(u32),
}

impl From<crate::planning::vocabulary::NextHop> for Identity {
    /// Whose certificate a next hop must present.
    fn from(hop: crate::planning::vocabulary::NextHop) -> Self {
        match hop {
            crate::planning::vocabulary::NextHop::Edge => Self::Edge,
            crate::planning::vocabulary::NextHop::Uav(n) => Self::Uav(n),
        }
    }
}

impl Identity {
    /// Reads the identity from a peer's certificate chain (its leaf).
    pub fn from_chain(chain: &[CertificateDer<'_>]) -> Result<Self, String> {
        Self::from_cert(chain.first().ok_or("empty certificate chain")?)
    }

    /// The DNS name in the certificate.
    pub fn dns_name(self) -> String {
        match self {
            Self::Edge => "edge.a2uav".into(),
            Self::Uav(n) => format!("uav-{n}.a2uav"),
        }
    }

    /// The file stem of this identity's certificate and key.
    pub fn file_stem(self) -> String {
        match self {
            Self::Edge => "edge".into(),
            Self::Uav(n) => format!("uav-{n}"),
        }
    }

    pub fn from_dns_name(s: &str) -> Option<Self> {
        if s == "edge.a2uav" {
            return Some(Self::Edge);
        }
        let n = s.strip_prefix("uav-")?.strip_suffix(".a2uav")?;
        n.parse().ok().map(Self::Uav)
    }

    /// Reads the identity from a certificate's subject-alternative names.
    pub fn from_cert(der: &[u8]) -> Result<Self, String> {
        let (_, cert) = x509_parser::parse_x509_certificate(der)
            .map_err(|e| format!("unreadable certificate: {e}"))?;
        let san = cert
            .subject_alternative_name()
            .map_err(|e| format!("bad subjectAltName: {e}"))?
            .ok_or("certificate has no subjectAltName")?;
        san.value
            .general_names
            .iter()
            .find_map(|n| match n {
                x509_parser::extensions::GeneralName::DNSName(d) => Self::from_dns_name(d),
                _ => None,
            })
            .ok_or_else(|| "certificate names no edge.a2uav or uav-N.a2uav".into())
    }
}

impl fmt::Display for Identity {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Edge => f.write_str("edge"),
            Self::Uav(n) => write!(f, "UAV {n}"),
        }
    }
}

/// Installs the ring crypto provider for rustls once per process. (With a
/// second provider anywhere in the build, rustls cannot pick one itself and
/// its config builders panic.)
pub fn install_crypto_provider() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // rustls 0.23.48 deprecates the ring provider for lacking
        // post-quantum key exchange; aws-lc-rs has it but needs cmake + nasm
        // and minutes of build on a Pi. Classical X25519 it is, for now.
        #[allow(deprecated)]
        let _ = rustls::crypto::ring::default_provider().install_default();
    });
}

#[derive(Debug, thiserror::Error)]
pub enum TlsError {
    #[error("{path}: {message}")]
    File { path: PathBuf, message: String },
    #[error("TLS configuration: {0}")]
    Config(String),
}

/// This node's certificate, key and the fleet CA.
#[derive(Debug)]
pub struct FleetTls {
    pub me: Identity,
    roots: Arc<rustls::RootCertStore>,
    /// The fleet CA's revocation list (`crl.pem`), empty if none.
    crls: Vec<CertificateRevocationListDer<'static>>,
    chain: Vec<CertificateDer<'static>>,
    key: PrivateKeyDer<'static>,
}

impl Clone for FleetTls {
    fn clone(&self) -> Self {
        Self {
            me: self.me,
            roots: self.roots.clone(),
            crls: self.crls.clone(),
            chain: self.chain.clone(),
            key: self.key.clone_key(),
        }
    }
}

fn file_err(path: &Path, message: impl fmt::Display) -> TlsError {
    TlsError::File {
        path: path.to_path_buf(),
        message: message.to_string(),
    }
}

fn certs_in(path: &Path) -> Result<Vec<CertificateDer<'static>>, TlsError> {
    let certs: Vec<_> = CertificateDer::pem_file_iter(path)
        .map_err(|e| file_err(path, format!("cannot read: {e}")))?
        .collect::<Result<_, _>>()
        .map_err(|e| file_err(path, format!("bad PEM: {e}")))?;
    if certs.is_empty() {
        return Err(file_err(path, "no certificate in the file"));
    }
    Ok(certs)
}

/// Refuses a private key that others than its owner may read (as ssh
/// does): on a companion computer shared with other services, a key
/// readable by its group is a key others can copy.
fn private_to_owner(path: &Path) -> Result<(), TlsError> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(path)
            .map_err(|e| file_err(path, format!("cannot read the private key: {e}")))?
            .permissions()
            .mode();
        if mode & 0o077 != 0 {
            return Err(file_err(
                path,
                format!(
                    "private key is readable by others (mode {:o}); run `chmod 600 {}`",
                    mode & 0o777,
                    path.display()
                ),
            ));
        }
    }
    Ok(())
}

/// The revocation list's file name in the certificate folder.
pub const CRL_FILE: &str = "crl.pem";

/// The CRLs in `path`; none if the file does not exist.
fn crls_in(path: &Path) -> Result<Vec<CertificateRevocationListDer<'static>>, TlsError> {
    if !path.exists() {
        return Ok(Vec::new());
    }
    CertificateRevocationListDer::pem_file_iter(path)
        .map_err(|e| file_err(path, format!("cannot read: {e}")))?
        .collect::<Result<_, _>>()
        .map_err(|e| file_err(path, format!("bad PEM: {e}")))
}

impl FleetTls {
    /// How many revocation lists this node enforces (0 or 1).
    pub fn revocation_lists(&self) -> usize {
        self.crls.len()
    }

    /// A TLS 1.3 server that requires a client certificate from the fleet
    /// CA, not revoked, and speaks `alpn`.
    pub fn rustls_server(&self, alpn: &[u8]) -> Result<rustls::ServerConfig, TlsError> {
        install_crypto_provider();
        let verifier = rustls::server::WebPkiClientVerifier::builder(self.roots.clone())
            .with_crls(self.crls.clone())
            .only_check_end_entity_revocation()
            .build()
            .map_err(|e| TlsError::Config(e.to_string()))?;
        let mut tls =
            rustls::ServerConfig::builder_with_protocol_versions(&[&rustls::version::TLS13])
                .with_client_cert_verifier(verifier)
                .with_single_cert(self.chain.clone(), self.key.clone_key())
                .map_err(|e| TlsError::Config(e.to_string()))?;
        tls.alpn_protocols = vec![alpn.to_vec()];
        Ok(tls)
    }

    /// A TLS 1.3 client that presents our certificate, trusts only the
    /// fleet CA, refuses revoked servers, and speaks `alpn`.
    pub fn rustls_client(&self, alpn: &[u8]) -> Result<rustls::ClientConfig, TlsError> {
        install_crypto_provider();
        let verifier = rustls::client::WebPkiServerVerifier::builder(self.roots.clone())
            .with_crls(self.crls.clone())
            .only_check_end_entity_revocation()
            .build()
            .map_err(|e| TlsError::Config(e.to_string()))?;
        let mut tls =
            rustls::ClientConfig::builder_with_protocol_versions(&[&rustls::version::TLS13])
                .with_webpki_verifier(verifier)
                .with_client_auth_cert(self.chain.clone(), self.key.clone_key())
                .map_err(|e| TlsError::Config(e.to_string()))?;
        tls.alpn_protocols = vec![alpn.to_vec()];
        Ok(tls)
    }

    /// Loads `dir/ca.pem` and this identity's `dir/<stem>.pem` / `.key`.
    pub fn load(dir: &Path, me: Identity) -> Result<Self, TlsError> {
        install_crypto_provider();
        let ca_path = dir.join("ca.pem");
        let mut roots = rustls::RootCertStore::empty();
        for c in certs_in(&ca_path)? {
            roots
                .add(c)
                .map_err(|e| file_err(&ca_path, format!("not a CA certificate: {e}")))?;
        }
        let cert_path = dir.join(format!("{}.pem", me.file_stem()));
        let key_path = dir.join(format!("{}.key", me.file_stem()));
        let chain = certs_in(&cert_path)?;
        let named = Identity::from_cert(&chain[0]).map_err(|e| file_err(&cert_path, e))?;
        if named != me {
            return Err(file_err(
                &cert_path,
                format!("certificate is for {named}, expected {me}"),
            ));
        }
        private_to_owner(&key_path)?;
        let key = PrivateKeyDer::from_pem_file(&key_path)
            .map_err(|e| file_err(&key_path, format!("cannot read the private key: {e}")))?;
        Ok(Self {
            me,
            roots: Arc::new(roots),
            crls: crls_in(&dir.join(CRL_FILE))?,
            chain,
            key,
        })
    }
}

/// Fleet CA and certificates (`a2uav-edge certs`).
pub mod certs {
    use std::path::{Path, PathBuf};

    use rcgen::{
        BasicConstraints, CertificateParams, CertificateRevocationListParams, DnType,
        ExtendedKeyUsagePurpose, IsCa, Issuer, KeyIdMethod, KeyPair, KeyUsagePurpose,
        RevocationReason, RevokedCertParams, SanType, SerialNumber,
    };

    use super::{CRL_FILE, Identity, TlsError, certs_in, crls_in, file_err};

    /// Writes a private key readable by its owner only, from the first
    /// byte (created with mode 0600, not chmod-ed after the write).
    fn write_private(path: &Path, text: &str) -> Result<(), TlsError> {
        use std::io::Write;
        let _ = std::fs::remove_file(path);
        let mut o = std::fs::OpenOptions::new();
        o.write(true).create_new(true);
        #[cfg(unix)]
        {
            use std::os::unix::fs::OpenOptionsExt;
            o.mode(0o600);
        }
        let mut f = o.open(path).map_err(|e| file_err(path, e))?;
        f.write_all(text.as_bytes()).map_err(|e| file_err(path, e))
    }

    fn validity(p: &mut CertificateParams, days: i64) {
        let now = time::OffsetDateTime::now_utc();
        if days >= 0 {
            p.not_before = now - time::Duration::hours(1);
            p.not_after = now + time::Duration::days(days);
        } else {
            // Already expired (for tests of the refusal).
            p.not_before = now + time::Duration::days(days) - time::Duration::days(1);
            p.not_after = now + time::Duration::days(days);
        }
    }

    /// Writes a new fleet CA (`ca.pem`, `ca.key`) into `dir`; refuses to
    /// overwrite an existing one.
    pub fn init(dir: &Path, days: i64) -> Result<Vec<PathBuf>, TlsError> {
        std::fs::create_dir_all(dir).map_err(|e| file_err(dir, e))?;
        let (cert_path, key_path) = (dir.join("ca.pem"), dir.join("ca.key"));
        if cert_path.exists() {
            return Err(file_err(
                &cert_path,
                "a fleet CA already exists here; remove it to start a new fleet",
            ));
        }
        let key = KeyPair::generate().map_err(|e| TlsError::Config(e.to_string()))?;
        let mut p = CertificateParams::default();
        p.distinguished_name
            .push(DnType::CommonName, "A2-UAV fleet CA");
        p.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
        p.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
        validity(&mut p, days);
        let cert = p
            .self_signed(&key)
            .map_err(|e| TlsError::Config(e.to_string()))?;
        std::fs::write(&cert_path, cert.pem()).map_err(|e| file_err(&cert_path, e))?;
        write_private(&key_path, &key.serialize_pem())?;
        Ok(vec![cert_path, key_path])
    }

    /// Issues `dir/<stem>.pem` and `.key` for `who`, signed by the CA in `dir`,
    /// valid for `days` (negative: already expired).
    pub fn issue(dir: &Path, who: Identity, days: i64) -> Result<Vec<PathBuf>, TlsError> {
        let issuer = ca_issuer(dir)?;
        let key = KeyPair::generate().map_err(|e| TlsError::Config(e.to_string()))?;
        let mut p = CertificateParams::default();
        p.distinguished_name
            .push(DnType::CommonName, who.dns_name());
        p.subject_alt_names =
            vec![SanType::DnsName(who.dns_name().try_into().map_err(
                |e: rcgen::Error| TlsError::Config(e.to_string()),
            )?)];
        // Every node is a server (its relay listener) and a client (its uplink).
        p.extended_key_usages = vec![
            ExtendedKeyUsagePurpose::ServerAuth,
            ExtendedKeyUsagePurpose::ClientAuth,
        ];
        p.key_usages = vec![KeyUsagePurpose::DigitalSignature];
        validity(&mut p, days);
        let cert = p
            .signed_by(&key, &issuer)
            .map_err(|e| TlsError::Config(e.to_string()))?;
        let (c, k) = (
            dir.join(format!("{}.pem", who.file_stem())),
            dir.join(format!("{}.key", who.file_stem())),
        );
        std::fs::write(&c, cert.pem()).map_err(|e| file_err(&c, e))?;
        write_private(&k, &key.serialize_pem())?;
        Ok(vec![c, k])
    }

    /// Loads the CA (certificate and key) in `dir` as an issuer.
    fn ca_issuer(dir: &Path) -> Result<Issuer<'static, KeyPair>, TlsError> {
        let (ca_cert, ca_key) = (dir.join("ca.pem"), dir.join("ca.key"));
        let ca_pem = std::fs::read_to_string(&ca_cert)
            .map_err(|e| file_err(&ca_cert, format!("{e} (run `a2uav-edge certs init` first)")))?;
        let ca_key_pem = std::fs::read_to_string(&ca_key).map_err(|e| file_err(&ca_key, e))?;
        let ca_kp = KeyPair::from_pem(&ca_key_pem).map_err(|e| file_err(&ca_key, e))?;
        Issuer::from_ca_cert_pem(&ca_pem, ca_kp).map_err(|e| file_err(&ca_cert, e))
    }

    /// Revokes `who`'s current certificate (`dir/<stem>.pem`): adds its
    /// serial number to the CA's revocation list `dir/crl.pem`, signed by
    /// `ca.key`, keeping every earlier entry. Copy `crl.pem` to every node;
    /// a node refuses listed certificates once it has (re)started with it.
    /// A UAV that should rejoin gets a new certificate (`issue`), whose new
    /// key has a new serial number.
    pub fn revoke(dir: &Path, who: Identity) -> Result<PathBuf, TlsError> {
        let cert_path = dir.join(format!("{}.pem", who.file_stem()));
        let der = certs_in(&cert_path)?.remove(0);
        let (_, cert) = x509_parser::parse_x509_certificate(&der)
            .map_err(|e| file_err(&cert_path, format!("unreadable certificate: {e}")))?;
        let serial = cert.raw_serial().to_vec();
        let crl_path = dir.join(CRL_FILE);
        let now = time::OffsetDateTime::now_utc();
        let mut revoked = Vec::new();
        for crl in crls_in(&crl_path)? {
            let (_, list) = x509_parser::parse_x509_crl(&crl)
                .map_err(|e| file_err(&crl_path, format!("unreadable CRL: {e}")))?;
            for r in list.iter_revoked_certificates() {
                if r.raw_serial() == serial.as_slice() {
                    return Err(file_err(
                        &crl_path,
                        format!(
                            "{who}'s certificate ({}) is revoked already",
                            cert_path.display()
                        ),
                    ));
                }
                revoked.push(RevokedCertParams {
                    serial_number: SerialNumber::from_slice(r.raw_serial()),
                    revocation_time: time::OffsetDateTime::from_unix_timestamp(
                        r.revocation_date.timestamp(),
                    )
                    .unwrap_or(now),
                    reason_code: None,
                    invalidity_date: None,
                });
            }
        }
        revoked.push(RevokedCertParams {
            serial_number: SerialNumber::from_slice(&serial),
            revocation_time: now,
            // A revoked UAV is one whose key is out of our hands.
            reason_code: Some(RevocationReason::KeyCompromise),
            invalidity_date: None,
        });
        let params = CertificateRevocationListParams {
            this_update: now - time::Duration::hours(1),
            next_update: now + time::Duration::days(365),
            // Monotonic: one entry is added per revocation.
            crl_number: SerialNumber::from(revoked.len() as u64),
            issuing_distribution_point: None,
            revoked_certs: revoked,
            key_identifier_method: KeyIdMethod::Sha256,
        };
        let crl = params
            .signed_by(&ca_issuer(dir)?)
            .map_err(|e| TlsError::Config(e.to_string()))?;
        let pem = crl.pem().map_err(|e| TlsError::Config(e.to_string()))?;
        let tmp = crl_path.with_extension("pem.tmp");
        std::fs::write(&tmp, pem).map_err(|e| file_err(&tmp, e))?;
        std::fs::rename(&tmp, &crl_path).map_err(|e| file_err(&crl_path, e))?;
        Ok(crl_path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("a2uav-pki-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn identities_round_trip_through_names_and_certificates() {
        for id in [Identity::Edge, Identity::Uav(7)] {
            assert_eq!(Identity::from_dns_name(&id.dns_name()), Some(id));
        }
        assert_eq!(Identity::from_dns_name("uav-x.a2uav"), None);
        assert_eq!(Identity::from_dns_name("example.com"), None);
        let dir = scratch("ids");
        certs::init(&dir, 30).unwrap();
        certs::issue(&dir, Identity::Uav(12), 30).unwrap();
        let tls = FleetTls::load(&dir, Identity::Uav(12)).unwrap();
        assert_eq!(Identity::from_cert(&tls.chain[0]), Ok(Identity::Uav(12)));
        assert!(tls.rustls_server(b"t").is_ok() && tls.rustls_client(b"t").is_ok());
        // Loading someone else's identity from these files is refused.
        std::fs::copy(dir.join("uav-12.pem"), dir.join("uav-13.pem")).unwrap();
        std::fs::copy(dir.join("uav-12.key"), dir.join("uav-13.key")).unwrap();
        let e = FleetTls::load(&dir, Identity::Uav(13))
            .unwrap_err()
            .to_string();
        assert!(e.contains("uav-13.pem") && e.contains("UAV 12"), "{e}");
        // A second CA over the first is refused.
        assert!(certs::init(&dir, 30).is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[cfg(unix)]
    #[test]
    fn keys_are_written_private_and_a_readable_key_is_refused() {
        use std::os::unix::fs::PermissionsExt;
        let dir = scratch("modes");
        certs::init(&dir, 30).unwrap();
        certs::issue(&dir, Identity::Uav(5), 30).unwrap();
        for k in ["ca.key", "uav-5.key"] {
            let mode = std::fs::metadata(dir.join(k)).unwrap().permissions().mode();
            assert_eq!(mode & 0o777, 0o600, "{k}");
        }
        assert!(FleetTls::load(&dir, Identity::Uav(5)).is_ok());
        let key = dir.join("uav-5.key");
        std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o640)).unwrap();
        let e = FleetTls::load(&dir, Identity::Uav(5))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("uav-5.key") && e.contains("mode 640") && e.contains("chmod 600"),
            "{e}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn missing_files_name_the_path() {
        let dir = scratch("missing");
        let e = FleetTls::load(&dir, Identity::Edge)
            .unwrap_err()
            .to_string();
        assert!(e.contains("ca.pem"), "{e}");
        let e = certs::issue(&dir, Identity::Edge, 1)
            .unwrap_err()
            .to_string();
        assert!(e.contains("certs init"), "{e}");
    }
}
