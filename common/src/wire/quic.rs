//! QUIC for the task relay: TLS 1.3 with mutual authentication from a fleet
//! CA, and the identities the certificates carry.
//!
//! Why QUIC here (paper, channel errors): over TCP one lost segment stalls
//! every frame queued behind it, and a frame that will miss its deadline is
//! still retransmitted. With one unidirectional stream per task there is no
//! head-of-line blocking between tasks, and a sender can reset a stream
//! whose deadline has passed so its bytes stop taking the link.
//!
//! Identities: every certificate is issued by the fleet CA with one DNS
//! subject-alternative name, `edge.a2uav` for σ or `uav-N.a2uav` for UAV N.
//! A client checks that the server is the next hop it meant to reach (the
//! name), a server requires a client certificate from the same CA and reads
//! the UAV id from it, so frames can be checked against who sent them.
//!
//! Files (written by `a2uav-edge certs init|issue`), in one folder:
//! `ca.pem` (+ `ca.key`, kept on the edge), `edge.pem`/`edge.key`,
//! `uav-N.pem`/`uav-N.key`.

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Once, PoisonError, RwLock};
use std::time::Duration;

use tokio::sync::mpsc;
use tracing::{debug, info, warn};

use crate::planning::vocabulary::NextHop;
use crate::wire::uav_to_edge::{FrameError, Limits, check, peek_route};

use rustls::pki_types::pem::PemObject;
use rustls::pki_types::{CertificateDer, PrivateKeyDer};
use serde::{Deserialize, Serialize};

/// ALPN of the task relay protocol.
pub const ALPN: &[u8] = b"a2uav-tasks/1";
/// Stream error code: the task's deadline passed in flight.
pub const RESET_EXPIRED: u32 = 1;
/// Stream error code: the receiver refused the frame (too large, malformed, wrong origin).
///
/// A frame whose header declares a payload over the receiver's limit is
/// always refused with this code *before its sender can complete it*: the
/// receiver advertises a per-stream window of at most `max_payload` bytes
/// ([`stream_window`]) and consumes only the bytes [`check`] asks for, so
/// it has granted at most `max_payload` + (header bytes read) of credit when
/// it decides, fewer than such a frame holds. The sender's `write_all`
/// therefore ends in `WriteError::Stopped(STOP_REFUSED)`, never in success.
pub const STOP_REFUSED: u32 = 2;

/// Why a QUIC peer or one of its streams was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Refusal {
    /// The TLS handshake failed (expired certificate, another CA, no certificate).
    Handshake,
    /// The certificate is valid but names no UAV (e.g. the edge's own).
    NotFleetUav,
    /// The frame's header declares a payload or scenario name over the
    /// limits; stream stopped. (Only for the payload is the sender certain
    /// to see the stop: see [`STOP_REFUSED`].)
    TooLong,
    /// The stream ended mid-frame or held a malformed frame.
    Malformed,
    /// Bytes after a whole frame.
    TrailingBytes,
    /// The frame's origin does not route through the peer; connection closed.
    WrongOrigin,
}

impl Refusal {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Handshake => "handshake",
            Self::NotFleetUav => "not_fleet_uav",
            Self::TooLong => "too_long",
            Self::Malformed => "malformed",
            Self::TrailingBytes => "trailing_bytes",
            Self::WrongOrigin => "wrong_origin",
        }
    }
}

impl fmt::Display for Refusal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Who a certificate belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Identity {
    Edge,
    Uav(u32),
}

impl Identity {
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
    chain: Vec<CertificateDer<'static>>,
    key: PrivateKeyDer<'static>,
}

impl Clone for FleetTls {
    fn clone(&self) -> Self {
        Self {
            me: self.me,
            roots: self.roots.clone(),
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

/// Keep-alive and idle timeout for a radio link: a 1 s keep-alive holds NAT
/// and lets a lost peer show up within the 10 s idle timeout; up to 256
/// task streams in flight per connection.
pub fn transport_config() -> quinn::TransportConfig {
    let mut t = quinn::TransportConfig::default();
    t.keep_alive_interval(Some(Duration::from_secs(1)));
    if let Ok(idle) = quinn::IdleTimeout::try_from(Duration::from_secs(10)) {
        t.max_idle_timeout(Some(idle));
    }
    t.max_concurrent_uni_streams(256u32.into());
    t.max_concurrent_bidi_streams(0u32.into());
    t
}

/// quinn's default per-stream receive window (1.25 MB: 100 ms at 100 Mbit/s).
const DEFAULT_STREAM_WINDOW: u32 = 1_250_000;

/// The per-stream receive window a task receiver advertises: quinn's default,
/// but never more than the payload limit, so that an oversize frame cannot
/// be sent in full before the receiver has read its header (see
/// [`STOP_REFUSED`]). Legal frames longer than the window still arrive; their
/// tail waits for the credit the receiver grants as it reads.
pub fn stream_window(limits: &Limits) -> quinn::VarInt {
    let w = u32::try_from(limits.max_payload).unwrap_or(u32::MAX);
    quinn::VarInt::from_u32(w.clamp(1, DEFAULT_STREAM_WINDOW))
}

impl FleetTls {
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
        let key = PrivateKeyDer::from_pem_file(&key_path)
            .map_err(|e| file_err(&key_path, format!("cannot read the private key: {e}")))?;
        Ok(Self {
            me,
            roots: Arc::new(roots),
            chain,
            key,
        })
    }

    /// A server that requires a client certificate from the fleet CA and
    /// receives task frames within `limits` (which set its stream window).
    pub fn server_config(&self, limits: &Limits) -> Result<quinn::ServerConfig, TlsError> {
        install_crypto_provider();
        let verifier = rustls::server::WebPkiClientVerifier::builder(self.roots.clone())
            .build()
            .map_err(|e| TlsError::Config(e.to_string()))?;
        let mut tls = rustls::ServerConfig::builder()
            .with_client_cert_verifier(verifier)
            .with_single_cert(self.chain.clone(), self.key.clone_key())
            .map_err(|e| TlsError::Config(e.to_string()))?;
        tls.alpn_protocols = vec![ALPN.to_vec()];
        let q = quinn::crypto::rustls::QuicServerConfig::try_from(tls)
            .map_err(|e| TlsError::Config(e.to_string()))?;
        let mut cfg = quinn::ServerConfig::with_crypto(Arc::new(q));
        let mut t = transport_config();
        t.stream_receive_window(stream_window(limits));
        cfg.transport_config(Arc::new(t));
        Ok(cfg)
    }

    /// A client that presents our certificate and trusts only the fleet CA.
    pub fn client_config(&self) -> Result<quinn::ClientConfig, TlsError> {
        install_crypto_provider();
        let mut tls = rustls::ClientConfig::builder()
            .with_root_certificates(self.roots.clone())
            .with_client_auth_cert(self.chain.clone(), self.key.clone_key())
            .map_err(|e| TlsError::Config(e.to_string()))?;
        tls.alpn_protocols = vec![ALPN.to_vec()];
        let q = quinn::crypto::rustls::QuicClientConfig::try_from(tls)
            .map_err(|e| TlsError::Config(e.to_string()))?;
        let mut cfg = quinn::ClientConfig::new(Arc::new(q));
        cfg.transport_config(Arc::new(transport_config()));
        Ok(cfg)
    }
}

/// The identity of an authenticated peer.
pub fn peer_identity(conn: &quinn::Connection) -> Result<Identity, String> {
    let any = conn
        .peer_identity()
        .ok_or("peer presented no certificate")?;
    let certs = any
        .downcast::<Vec<CertificateDer<'static>>>()
        .map_err(|_| "unexpected peer identity type")?;
    let leaf = certs.first().ok_or("empty certificate chain")?;
    Identity::from_cert(leaf)
}

/// Which hop may send frames of which origin UAV.
///
/// A frame from the peer whose certificate says UAV X is accepted if its
/// origin is X, or if the routing tree this node knows sends the origin's
/// tasks through X. The edge knows the whole tree (the fleet file, then
/// each plan it pushes); an agent taking plans over MAVLink does not know
/// the other UAVs' next hops, so it accepts relayed frames of any fleet
/// member from an authenticated UAV and leaves the full check to the edge.
#[derive(Clone, Debug, Default)]
pub struct Routes(Arc<RwLock<RouteKnowledge>>);

#[derive(Clone, Debug, Default)]
enum RouteKnowledge {
    /// Every UAV's next hop.
    Tree(BTreeMap<u32, NextHop>),
    /// While a new plan is being pushed: the old tree and the new one
    /// (a UAV follows the old route until it has applied its new mission).
    Trees(Vec<BTreeMap<u32, NextHop>>),
    /// Only who belongs to the fleet.
    #[default]
    Members,
    MembersOf(std::collections::BTreeSet<u32>),
}

impl Routes {
    /// The fleet file's static tree.
    pub fn tree(hops: impl IntoIterator<Item = (u32, NextHop)>) -> Self {
        Self(Arc::new(RwLock::new(RouteKnowledge::Tree(
            hops.into_iter().collect(),
        ))))
    }

    /// Only membership is known.
    pub fn members(ids: impl IntoIterator<Item = u32>) -> Self {
        Self(Arc::new(RwLock::new(RouteKnowledge::MembersOf(
            ids.into_iter().collect(),
        ))))
    }

    /// A new plan's tree replaces what was known.
    pub fn replace(&self, hops: impl IntoIterator<Item = (u32, NextHop)>) {
        *self.0.write().unwrap_or_else(PoisonError::into_inner) =
            RouteKnowledge::Tree(hops.into_iter().collect());
    }

    /// A new plan's tree is allowed next to what is known, until
    /// [`Routes::replace`] settles on one.
    pub fn also(&self, hops: impl IntoIterator<Item = (u32, NextHop)>) {
        let new: BTreeMap<u32, NextHop> = hops.into_iter().collect();
        let mut k = self.0.write().unwrap_or_else(PoisonError::into_inner);
        *k = match std::mem::take(&mut *k) {
            RouteKnowledge::Tree(old) => RouteKnowledge::Trees(vec![old, new]),
            RouteKnowledge::Trees(mut v) => {
                v.push(new);
                RouteKnowledge::Trees(v)
            }
            _ => RouteKnowledge::Tree(new),
        };
    }

    pub fn allows(&self, peer: u32, origin: u32) -> bool {
        fn through(t: &BTreeMap<u32, NextHop>, peer: u32, origin: u32) -> bool {
            let mut at = origin;
            for _ in 0..=t.len() {
                match t.get(&at) {
                    Some(NextHop::Uav(p)) if *p == peer => return true,
                    Some(NextHop::Uav(p)) => at = *p,
                    _ => return false,
                }
            }
            false
        }
        if peer == origin {
            return true;
        }
        match &*self.0.read().unwrap_or_else(PoisonError::into_inner) {
            RouteKnowledge::Members => true,
            RouteKnowledge::MembersOf(m) => m.contains(&origin),
            RouteKnowledge::Tree(t) => through(t, peer, origin),
            RouteKnowledge::Trees(v) => v.iter().any(|t| through(t, peer, origin)),
        }
    }
}

/// A frame that arrived whole on one QUIC stream and passed the checks.
#[derive(Debug)]
pub struct QuicFrame {
    pub frame: Vec<u8>,
    pub origin: u32,
    pub task_id: u64,
    pub created_us: u64,
    pub peer: Identity,
}

/// Something a peer did wrong (counted by the caller, logged here).
pub type OnRefused = Arc<dyn Fn(Refusal) + Send + Sync>;

/// How reading one task stream went wrong.
#[derive(Debug)]
enum StreamEnd {
    /// The peer reset the stream (an expired task) or the connection ended.
    Gone(quinn::ReadError),
    /// The frame is bad. `finished`: the peer had already ended the stream
    /// (all its bytes were received), so there is nothing to stop.
    Refused {
        why: Refusal,
        error: Option<FrameError>,
        finished: bool,
    },
}

/// Reads one task frame from a stream, consuming no byte beyond what
/// [`check`] asks for: the header's lengths are checked against `limits`
/// before any payload byte is read or allocated, and before the receiver has
/// granted the credit an oversize frame would need. The stream must end
/// right after the frame.
async fn read_frame(stream: &mut quinn::RecvStream, limits: &Limits) -> Result<Vec<u8>, StreamEnd> {
    let mut buf = Vec::new();
    loop {
        match check(&buf, limits) {
            Ok(_) => {
                return match stream.read_chunk(1, true).await {
                    Ok(None) => Ok(buf),
                    Ok(Some(_)) => Err(StreamEnd::Refused {
                        why: Refusal::TrailingBytes,
                        error: None,
                        finished: false,
                    }),
                    Err(e) => Err(StreamEnd::Gone(e)),
                };
            }
            Err(FrameError::Incomplete { needed }) => {
                // `needed` is bounded by the limits `check` has just applied;
                // the buffer still grows only with bytes that arrive, so a
                // bare header cannot make the receiver reserve a payload.
                match stream.read_chunk(needed - buf.len(), true).await {
                    Ok(Some(c)) => buf.extend_from_slice(&c.bytes),
                    Ok(None) => {
                        return Err(StreamEnd::Refused {
                            why: Refusal::Malformed,
                            error: Some(FrameError::Incomplete { needed }),
                            finished: true,
                        });
                    }
                    Err(e) => return Err(StreamEnd::Gone(e)),
                }
            }
            Err(e @ (FrameError::PayloadTooLarge { .. } | FrameError::ScenarioTooLong { .. })) => {
                return Err(StreamEnd::Refused {
                    why: Refusal::TooLong,
                    error: Some(e),
                    finished: false,
                });
            }
            Err(e) => {
                return Err(StreamEnd::Refused {
                    why: Refusal::Malformed,
                    error: Some(e),
                    finished: false,
                });
            }
        }
    }
}

/// Serves one incoming connection until it closes: the handshake (the
/// certificate chain was checked by rustls against the fleet CA), the
/// peer's UAV id, then one task frame per unidirectional stream. A frame
/// whose header declares a payload over the limit is stopped with
/// [`STOP_REFUSED`] before its sender can complete it (one whose scenario
/// name is too long is stopped too, but may be small enough to have been
/// sent whole); one that ends
/// mid-frame, holds a malformed frame or trailing bytes is refused (and
/// stopped, if the peer is still sending): each logged with the reason and
/// reported through `refused` before any stop goes out, the other streams of
/// the connection unaffected; a frame whose origin the peer may not carry
/// closes the connection with [`STOP_REFUSED`].
pub async fn receive(
    incoming: quinn::Incoming,
    limits: Limits,
    routes: Routes,
    out: mpsc::Sender<QuicFrame>,
    refused: OnRefused,
) {
    let remote = incoming.remote_address();
    let conn = match incoming.await {
        Ok(c) => c,
        Err(e) => {
            warn!(%remote, error = %e, "QUIC handshake refused");
            refused(Refusal::Handshake);
            return;
        }
    };
    let peer = match peer_identity(&conn) {
        Ok(Identity::Uav(n)) => n,
        Ok(Identity::Edge) | Err(_) => {
            warn!(%remote, "QUIC peer is not a UAV of the fleet; closing");
            conn.close(STOP_REFUSED.into(), b"not a fleet UAV");
            refused(Refusal::NotFleetUav);
            return;
        }
    };
    info!(%remote, uav = peer, "QUIC child connected");
    loop {
        let mut stream = match conn.accept_uni().await {
            Ok(s) => s,
            Err(e) => {
                info!(%remote, uav = peer, reason = %e, "QUIC child disconnected");
                return;
            }
        };
        let (out, routes, refused) = (out.clone(), routes.clone(), refused.clone());
        let conn2 = conn.clone();
        tokio::spawn(async move {
            let buf = match read_frame(&mut stream, &limits).await {
                Ok(b) => b,
                Err(StreamEnd::Refused {
                    why,
                    error,
                    finished,
                }) => {
                    let error = error.map(|e| e.to_string()).unwrap_or_default();
                    match why {
                        Refusal::TooLong => warn!(
                            uav = peer,
                            max_payload = limits.max_payload,
                            %error,
                            "task stream longer than the frame limit; stopped"
                        ),
                        Refusal::TrailingBytes => {
                            warn!(uav = peer, "trailing bytes after the frame; refused");
                        }
                        _ => {
                            warn!(uav = peer, %error, "malformed or truncated task frame; refused")
                        }
                    }
                    // Counted before the stop goes out, so a sender that sees
                    // STOP_REFUSED can rely on the refusal being on record.
                    refused(why);
                    if !finished {
                        let _ = stream.stop(STOP_REFUSED.into());
                    }
                    return;
                }
                Err(StreamEnd::Gone(e)) => {
                    // Reset by the sender (an expired task) or connection lost.
                    debug!(uav = peer, reason = %e, "task stream ended early");
                    return;
                }
            };
            let Some((origin, task_id, created_us)) = peek_route(&buf) else {
                return;
            };
            if !routes.allows(peer, origin) {
                // A peer that speaks for a UAV it does not relay is not to be
                // trusted with anything else either.
                warn!(
                    uav = peer,
                    origin,
                    "frame's origin does not route through this peer; refused, connection closed"
                );
                refused(Refusal::WrongOrigin);
                conn2.close(STOP_REFUSED.into(), b"origin does not route through you");
                return;
            }
            let _ = out
                .send(QuicFrame {
                    frame: buf,
                    origin,
                    task_id,
                    created_us,
                    peer: Identity::Uav(peer),
                })
                .await;
        });
    }
}

/// Fleet CA and certificates (`a2uav-edge certs`).
pub mod certs {
    use std::path::{Path, PathBuf};

    use rcgen::{
        BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer,
        KeyPair, KeyUsagePurpose, SanType,
    };

    use super::{Identity, TlsError, file_err};

    fn write_private(path: &Path, text: &str) -> Result<(), TlsError> {
        std::fs::write(path, text).map_err(|e| file_err(path, e))?;
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o600))
                .map_err(|e| file_err(path, e))?;
        }
        Ok(())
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
        let (ca_cert, ca_key) = (dir.join("ca.pem"), dir.join("ca.key"));
        let ca_pem = std::fs::read_to_string(&ca_cert)
            .map_err(|e| file_err(&ca_cert, format!("{e} (run `a2uav-edge certs init` first)")))?;
        let ca_key_pem = std::fs::read_to_string(&ca_key).map_err(|e| file_err(&ca_key, e))?;
        let ca_kp = KeyPair::from_pem(&ca_key_pem).map_err(|e| file_err(&ca_key, e))?;
        let issuer = Issuer::from_ca_cert_pem(&ca_pem, ca_kp).map_err(|e| file_err(&ca_cert, e))?;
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
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("a2uav-quic-{tag}-{}", std::process::id()));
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
        assert!(tls.server_config(&Limits::default()).is_ok() && tls.client_config().is_ok());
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

    #[test]
    fn routes_allow_own_frames_and_frames_of_the_subtree() {
        // 5 -> 3 -> 1 -> edge, 4 -> 2 -> edge
        let r = Routes::tree([
            (1, NextHop::Edge),
            (2, NextHop::Edge),
            (3, NextHop::Uav(1)),
            (4, NextHop::Uav(2)),
            (5, NextHop::Uav(3)),
        ]);
        assert!(r.allows(4, 4));
        assert!(r.allows(1, 5) && r.allows(3, 5) && r.allows(2, 4));
        assert!(!r.allows(2, 5), "5 does not route through 2");
        assert!(!r.allows(5, 3), "a child cannot speak for its parent");
        assert!(!r.allows(1, 99), "unknown origin");
        // During a push both the old and the new tree are allowed …
        r.also([(5, NextHop::Uav(2)), (2, NextHop::Edge)]);
        assert!(r.allows(2, 5) && r.allows(1, 5));
        assert!(!r.allows(4, 5), "in neither tree");
        // … then the new one alone.
        r.replace([(5, NextHop::Uav(2)), (2, NextHop::Edge)]);
        assert!(r.allows(2, 5) && !r.allows(1, 5));
        let m = Routes::members([1, 2, 3]);
        assert!(m.allows(1, 3) && !m.allows(1, 9));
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

    /// The half of the [`STOP_REFUSED`] guarantee that lives in the
    /// transport: a receiver that has read nothing has granted exactly its
    /// stream window, which is at most the payload limit, so a sender of an
    /// oversize frame cannot hand over more than that. (The other half,
    /// reading only the header before deciding, is `read_frame`.)
    #[tokio::test]
    async fn an_unread_stream_takes_no_more_than_the_window() {
        let dir = scratch("window");
        certs::init(&dir, 1).unwrap();
        certs::issue(&dir, Identity::Edge, 1).unwrap();
        certs::issue(&dir, Identity::Uav(3), 1).unwrap();
        let limits = Limits {
            max_payload: 4096,
            max_scenario: 64,
        };
        assert_eq!(stream_window(&limits).into_inner(), 4096);
        let server = FleetTls::load(&dir, Identity::Edge).unwrap();
        let ep = quinn::Endpoint::server(
            server.server_config(&limits).unwrap(),
            "127.0.0.1:0".parse().unwrap(),
        )
        .unwrap();
        let addr = ep.local_addr().unwrap();
        // Accepts the connection and the stream, and never reads it.
        let held = tokio::spawn(async move {
            let conn = ep.accept().await.unwrap().await.unwrap();
            let stream = conn.accept_uni().await.unwrap();
            (ep, conn, stream)
        });
        let client = FleetTls::load(&dir, Identity::Uav(3)).unwrap();
        let mut cep = quinn::Endpoint::client("127.0.0.1:0".parse().unwrap()).unwrap();
        cep.set_default_client_config(client.client_config().unwrap());
        let conn = cep.connect(addr, "edge.a2uav").unwrap().await.unwrap();
        let mut s = conn.open_uni().await.unwrap();
        let frame = vec![0xAB; 16_384 + 100];
        let mut taken = 0;
        // Each write returns at once while credit lasts; the one that would
        // exceed it waits for credit that never comes (the bound only ends
        // the wait).
        while taken < frame.len() {
            match tokio::time::timeout(Duration::from_millis(500), s.write(&frame[taken..])).await {
                Ok(Ok(n)) => taken += n,
                Ok(Err(e)) => panic!("write failed: {e}"),
                Err(_) => break,
            }
        }
        assert_eq!(taken, 4096, "the sender got past the receiver's window");
        drop(held);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
