//! TLS 1.3 on the per-hop TCP data plane (feature `tokio`).
//!
//! Why: plain TCP takes frames from anyone who can reach a port, so anyone
//! on the mesh could forge the mission's results (frames claiming any
//! origin), read every image, or feed a relay frames for other subtrees.
//! With `[tcp] tls = true` in the fleet file every TCP hop runs TLS 1.3
//! with mutual authentication from the fleet CA: the same certificates,
//! identities and revocation list as QUIC ([`crate::wire::pki`]). Inside
//! the TLS stream the bytes are the same task frames as on plain TCP, so
//! one [`FrameReader`](crate::wire::connection::FrameReader) reads either.
//!
//! - A listener (the edge, or a relay) requires a client certificate from
//!   the fleet CA that is not revoked and names a UAV, and then checks each
//!   frame's origin against what it knows of the routes
//!   ([`admit`], [`Routes`]): a UAV may hand this node only tasks whose
//!   route reaches it through that UAV (its own, or its subtree's). A
//!   refused frame closes the connection; the peer's identity is logged.
//! - An uplink checks that the server is the next hop it meant (the DNS
//!   name `edge.a2uav` or `uav-N.a2uav`), so a stolen address cannot pose
//!   as a relay.
//! - A handshake must finish within [`HANDSHAKE_TIMEOUT`] (or the bound
//!   given to [`TcpTls::with_handshake_timeout`]): a peer that opens a
//!   connection and stalls holds one task and one socket for at most that
//!   long.
//! - After its checks a listener sends one byte, [`ADMITTED`], and nothing
//!   else ever. In TLS 1.3 a client's handshake ends before the server has
//!   judged the client's certificate, so without it an uplink with a
//!   revoked or expired certificate would think itself connected and lose
//!   its first task; it waits for the byte instead, and a refusal is a
//!   failed connect carrying the server's alert (or an end of stream, when
//!   the listener refuses the identity and drops the connection). Nothing
//!   is sent after it:
//!   bytes an uplink leaves unread turn its close into a TCP reset, which
//!   discards its last frames in flight. (No session tickets either; the
//!   uplink's read of the verdict would consume them, but they buy
//!   nothing on connections that live for a whole plan.)

use std::fmt;
use std::io;
use std::sync::Arc;
use std::time::Duration;

use rustls::pki_types::ServerName;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio_rustls::{TlsAcceptor, TlsConnector, client, server};

use crate::wire::admission::{Refusal, Routes};
use crate::wire::pki::{FleetTls, Identity, TlsError};
use crate::wire::uav_to_edge::peek_route;

/// ALPN of task frames over TLS on TCP (QUIC's is `a2uav-tasks/1`).
/// Version 2: the listener sends its verdict ([`ADMITTED`]) after the
/// handshake; a peer of version 1 would wait for it or leave it unread.
pub const TCP_ALPN: &[u8] = b"a2uav-tasks-tcp/2";

/// An uplink's TLS connection.
pub type ClientStream = client::TlsStream<TcpStream>;

/// The listener's verdict after a handshake: admitted.
pub const ADMITTED: u8 = 0x01;

/// How long a peer may take to finish its handshake.
pub const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(5);

/// This node's TLS side of the TCP data plane: listener and uplink.
#[derive(Clone)]
pub struct TcpTls {
    acceptor: TlsAcceptor,
    connector: TlsConnector,
    handshake_timeout: Duration,
}

impl fmt::Debug for TcpTls {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("TcpTls")
            .field("handshake_timeout", &self.handshake_timeout)
            .finish_non_exhaustive()
    }
}

/// A connection or frame refused, and what the peer did.
#[derive(Debug, thiserror::Error)]
#[error("{why}: {detail}")]
pub struct Refused {
    pub why: Refusal,
    pub detail: String,
}

fn refused(why: Refusal, detail: impl fmt::Display) -> Refused {
    Refused {
        why,
        detail: detail.to_string(),
    }
}

/// Classifies a failed handshake: a revoked certificate is told apart
/// from every other failure (another CA, expired, no certificate, not TLS).
fn handshake_refusal(e: &io::Error) -> Refusal {
    let revoked = e
        .get_ref()
        .and_then(|inner| inner.downcast_ref::<rustls::Error>())
        .is_some_and(|r| {
            matches!(
                r,
                rustls::Error::InvalidCertificate(rustls::CertificateError::Revoked)
            )
        });
    if revoked {
        Refusal::Revoked
    } else {
        Refusal::Handshake
    }
}

impl TcpTls {
    /// From this node's certificate, key, the fleet CA and its CRL.
    pub fn new(tls: &FleetTls) -> Result<Self, TlsError> {
        let mut server = tls.rustls_server(TCP_ALPN)?;
        // No session tickets: nothing for an uplink to read but the verdict
        // (see the module doc), and nothing to resume on connections that
        // live for a whole plan.
        server.send_tls13_tickets = 0;
        Ok(Self {
            acceptor: TlsAcceptor::from(Arc::new(server)),
            connector: TlsConnector::from(Arc::new(tls.rustls_client(TCP_ALPN)?)),
            handshake_timeout: HANDSHAKE_TIMEOUT,
        })
    }

    /// The same, with another bound on how long a handshake may take.
    #[must_use]
    pub fn with_handshake_timeout(mut self, t: Duration) -> Self {
        self.handshake_timeout = t;
        self
    }

    /// Server side: the handshake (bounded in time), then the peer's
    /// identity, which must be a UAV of the fleet.
    pub async fn accept(
        &self,
        tcp: TcpStream,
    ) -> Result<(server::TlsStream<TcpStream>, Identity), Refused> {
        let judged = async {
            let mut stream = self
                .acceptor
                .accept(tcp)
                .await
                .map_err(|e| refused(handshake_refusal(&e), e))?;
            let id = peer_uav(&stream)?;
            let said = async {
                stream.write_all(&[ADMITTED]).await?;
                stream.flush().await
            };
            said.await.map_err(|e| refused(Refusal::Handshake, e))?;
            Ok((stream, id))
        };
        tokio::time::timeout(self.handshake_timeout, judged)
            .await
            .unwrap_or_else(|_| {
                Err(refused(
                    Refusal::SlowHandshake,
                    format!("no TLS handshake within {:?}", self.handshake_timeout),
                ))
            })
    }

    /// Client side: the handshake with `to` (its certificate must name it)
    /// and `to`'s verdict on ours ([`ADMITTED`]), bounded in time.
    pub async fn connect(&self, tcp: TcpStream, to: Identity) -> io::Result<ClientStream> {
        let name = ServerName::try_from(to.dns_name())
            .map_err(|e| io::Error::new(io::ErrorKind::InvalidInput, e))?;
        let admitted = async {
            let mut s = self.connector.connect(name, tcp).await?;
            let mut verdict = [0u8; 1];
            match s.read_exact(&mut verdict).await {
                Ok(_) if verdict[0] == ADMITTED => Ok(s),
                Ok(_) => Err(io::Error::new(
                    io::ErrorKind::InvalidData,
                    format!(
                        "{to} answered with {:#04x}, not a task listener's verdict",
                        verdict[0]
                    ),
                )),
                Err(e) => Err(io::Error::new(
                    io::ErrorKind::PermissionDenied,
                    format!(
                        "{to} did not admit us (our certificate refused, or the listener closed): {e}"
                    ),
                )),
            }
        };
        tokio::time::timeout(self.handshake_timeout, admitted)
            .await
            .map_err(|_| {
                io::Error::new(
                    io::ErrorKind::TimedOut,
                    format!(
                        "no TLS handshake with {to} within {:?}",
                        self.handshake_timeout
                    ),
                )
            })?
    }
}

/// The UAV a server-side stream's peer certificate names.
fn peer_uav(stream: &server::TlsStream<TcpStream>) -> Result<Identity, Refused> {
    let chain = stream
        .get_ref()
        .1
        .peer_certificates()
        .ok_or_else(|| refused(Refusal::Handshake, "peer presented no certificate"))?;
    match Identity::from_chain(chain) {
        Ok(id @ Identity::Uav(_)) => Ok(id),
        Ok(Identity::Edge) => Err(refused(
            Refusal::NotFleetUav,
            "the edge's certificate cannot send tasks",
        )),
        Err(e) => Err(refused(Refusal::NotFleetUav, e)),
    }
}

/// Whether `peer` may hand this node `frame`: it is the hop right before
/// this node on the route of the frame's origin (read from its header; see
/// [`Routes::allows`]).
pub fn admit(routes: &Routes, peer: Identity, frame: &[u8]) -> Result<u32, Refused> {
    let Identity::Uav(p) = peer else {
        return Err(refused(Refusal::NotFleetUav, "only UAVs send tasks"));
    };
    let (origin, _, _) =
        peek_route(frame).ok_or_else(|| refused(Refusal::Malformed, "frame header unreadable"))?;
    if routes.allows(p, origin) {
        Ok(origin)
    } else {
        Err(refused(
            Refusal::WrongOrigin,
            format!(
                "{peer} sent a task of UAV {origin}: it is not the hop before this node on that UAV's route"
            ),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planning::level::CompressionLevel;
    use crate::planning::vocabulary::NextHop;
    use crate::wire::uav_to_edge::{Task, TaskHeader, encode};

    fn frame(origin: u32) -> Vec<u8> {
        encode(&Task {
            header: TaskHeader {
                task_id: 1,
                origin_uav: origin,
                target_id: 1,
                level: CompressionLevel::BEST,
                created_us: 0,
                scenario: "all".into(),
                ground_truth: None,
            },
            payload: vec![1; 10],
        })
    }

    use crate::wire::pki::certs;
    use std::path::{Path, PathBuf};
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    use tokio::net::TcpListener;

    fn scratch(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("a2uav-tls-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    /// A fleet CA with the edge and UAVs 1..=3.
    fn fleet(tag: &str) -> PathBuf {
        let dir = scratch(tag);
        certs::init(&dir, 30).unwrap();
        for who in [
            Identity::Edge,
            Identity::Uav(1),
            Identity::Uav(2),
            Identity::Uav(3),
        ] {
            certs::issue(&dir, who, 30).unwrap();
        }
        dir
    }

    fn node(dir: &Path, who: Identity) -> TcpTls {
        TcpTls::new(&FleetTls::load(dir, who).unwrap()).unwrap()
    }

    /// The edge's side of one connection from `client` (as `to`), and the
    /// client's: both results, each a real handshake over loopback TCP.
    async fn handshake(
        edge: &TcpTls,
        client: &TcpTls,
        to: Identity,
    ) -> (Result<Identity, Refused>, io::Result<()>) {
        let l = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = l.local_addr().unwrap();
        let edge = edge.clone();
        let server = tokio::spawn(async move {
            let (tcp, _) = l.accept().await.unwrap();
            match edge.accept(tcp).await {
                Ok((mut s, id)) => {
                    // Hold the connection until the client has written.
                    let mut b = [0u8; 1];
                    let _ = s.read(&mut b).await;
                    Ok(id)
                }
                Err(r) => Err(r),
            }
        });
        let tcp = TcpStream::connect(addr).await.unwrap();
        let client = match client.connect(tcp, to).await {
            Ok(mut s) => s.write_all(b"x").await.and(s.flush().await),
            Err(e) => Err(e),
        };
        (server.await.unwrap(), client)
    }

    #[tokio::test]
    async fn fleet_members_authenticate_each_other_by_name() {
        let dir = fleet("good");
        let edge = node(&dir, Identity::Edge);
        let (server, client) =
            handshake(&edge, &node(&dir, Identity::Uav(3)), Identity::Edge).await;
        assert_eq!(server.unwrap(), Identity::Uav(3));
        client.unwrap();
        // A client that means to reach UAV 2 refuses the edge's certificate.
        let (_, client) = handshake(&edge, &node(&dir, Identity::Uav(3)), Identity::Uav(2)).await;
        let e = client.unwrap_err().to_string();
        assert!(e.contains("certificate"), "{e}");
        // The edge's own certificate cannot send tasks.
        let (server, _) = handshake(&edge, &edge, Identity::Edge).await;
        assert_eq!(server.unwrap_err().why, Refusal::NotFleetUav);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[tokio::test]
    async fn another_ca_an_expired_and_a_revoked_certificate_are_refused() {
        let dir = fleet("bad-certs");
        let edge = node(&dir, Identity::Edge);
        // Another fleet's CA, same names.
        let other = fleet("other-ca");
        let (server, client) =
            handshake(&edge, &node(&other, Identity::Uav(3)), Identity::Edge).await;
        assert_eq!(server.unwrap_err().why, Refusal::Handshake);
        assert!(client.is_err(), "the client does not trust the edge either");
        // Expired yesterday.
        let expired = scratch("expired");
        std::fs::create_dir_all(&expired).unwrap();
        for f in ["ca.pem", "ca.key"] {
            std::fs::copy(dir.join(f), expired.join(f)).unwrap();
        }
        certs::issue(&expired, Identity::Uav(2), -1).unwrap();
        let (server, _) = handshake(&edge, &node(&expired, Identity::Uav(2)), Identity::Edge).await;
        let e = server.unwrap_err();
        assert_eq!(e.why, Refusal::Handshake);
        assert!(e.detail.to_lowercase().contains("expired"), "{e}");
        // Revoked: the edge loads the CRL that `revoke` wrote.
        certs::revoke(&dir, Identity::Uav(1)).unwrap();
        let e = certs::revoke(&dir, Identity::Uav(1))
            .unwrap_err()
            .to_string();
        assert!(e.contains("revoked already"), "{e}");
        let edge = node(&dir, Identity::Edge);
        let (server, client) =
            handshake(&edge, &node(&dir, Identity::Uav(1)), Identity::Edge).await;
        assert_eq!(server.unwrap_err().why, Refusal::Revoked);
        // TLS 1.3: the client learns of the verdict from the listener, not
        // from its own handshake (which ended before the server judged it).
        let e = client.unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::PermissionDenied, "{e}");
        assert!(e.to_string().contains("edge did not admit us"), "{e}");
        // Others still get in, and a new certificate for UAV 1 too.
        let (server, _) = handshake(&edge, &node(&dir, Identity::Uav(2)), Identity::Edge).await;
        assert_eq!(server.unwrap(), Identity::Uav(2));
        certs::issue(&dir, Identity::Uav(1), 30).unwrap();
        let (server, _) = handshake(&edge, &node(&dir, Identity::Uav(1)), Identity::Edge).await;
        assert_eq!(server.unwrap(), Identity::Uav(1));
        // A revoked server is refused by its clients.
        certs::revoke(&dir, Identity::Edge).unwrap();
        let (_, client) = handshake(&edge, &node(&dir, Identity::Uav(2)), Identity::Edge).await;
        let e = client.unwrap_err().to_string();
        assert!(e.to_lowercase().contains("revoked"), "{e}");
        for d in [dir, other, expired] {
            let _ = std::fs::remove_dir_all(&d);
        }
    }

    #[tokio::test]
    async fn plain_tcp_a_truncated_record_and_a_stalled_handshake_are_refused() {
        let dir = fleet("not-tls");
        let edge = node(&dir, Identity::Edge).with_handshake_timeout(Duration::from_millis(300));
        let l = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = l.local_addr().unwrap();
        let refusals = {
            let edge = edge.clone();
            tokio::spawn(async move {
                let mut out = Vec::new();
                for _ in 0..3 {
                    let (tcp, _) = l.accept().await.unwrap();
                    out.push(edge.accept(tcp).await.map(|(_, id)| id).unwrap_err());
                }
                out
            })
        };
        // A plain-TCP client sends a task frame as if there were no TLS.
        let mut plain = TcpStream::connect(addr).await.unwrap();
        plain.write_all(&frame(3)).await.unwrap();
        // A TLS record header promising 512 bytes, 5 of them sent, then EOF.
        let mut cut = TcpStream::connect(addr).await.unwrap();
        cut.write_all(&[0x16, 0x03, 0x01, 0x02, 0x00, 1, 2, 3, 4, 5])
            .await
            .unwrap();
        cut.shutdown().await.unwrap();
        // A client that connects and never speaks.
        let _silent = TcpStream::connect(addr).await.unwrap();
        let got = refusals.await.unwrap();
        assert_eq!(got[0].why, Refusal::Handshake, "{}", got[0]);
        assert_eq!(got[1].why, Refusal::Handshake, "{}", got[1]);
        assert_eq!(got[2].why, Refusal::SlowHandshake, "{}", got[2]);
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// After its verdict a listener sends nothing a sender would have to
    /// read. An uplink only writes; bytes left unread in its socket turn
    /// its close into a TCP reset, which discards what it had written and
    /// the next hop had not yet received: the last tasks before a re-route
    /// or a shutdown. (Before the verdict existed, rustls's default session
    /// tickets were such bytes.)
    #[tokio::test]
    async fn a_listener_leaves_nothing_for_the_sender_to_read() {
        let dir = fleet("quiet");
        let edge = node(&dir, Identity::Edge);
        let l = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = l.local_addr().unwrap();
        let (accepted_tx, accepted_rx) = tokio::sync::oneshot::channel::<()>();
        let server = tokio::spawn(async move {
            let (tcp, _) = l.accept().await.unwrap();
            // The accept future flushes whatever the server queued.
            let held = edge.accept(tcp).await.unwrap();
            accepted_tx.send(()).unwrap();
            held
        });
        let tcp = TcpStream::connect(addr).await.unwrap();
        let s = node(&dir, Identity::Uav(3))
            .connect(tcp, Identity::Edge)
            .await
            .unwrap();
        accepted_rx.await.unwrap();
        // Loopback delivers within the sender's write: whatever the server
        // sent besides its verdict (which `connect` read) is in our socket
        // now. A non-blocking peek asks the kernel, not the reactor.
        let std = s.into_inner().0.into_std().unwrap();
        std.set_nonblocking(true).unwrap();
        let mut b = [0u8; 64];
        let unread = std.peek(&mut b);
        assert!(
            unread
                .as_ref()
                .is_err_and(|e| e.kind() == io::ErrorKind::WouldBlock),
            "the listener sent {unread:?} bytes besides its verdict"
        );
        drop(server.await.unwrap());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_relay_may_send_its_subtree_and_nothing_else() {
        // 3 → 2 → edge, 4 → edge.
        let routes = Routes::tree([(2, NextHop::Edge), (3, NextHop::Uav(2)), (4, NextHop::Edge)]);
        assert_eq!(admit(&routes, Identity::Uav(2), &frame(2)).unwrap(), 2);
        assert_eq!(admit(&routes, Identity::Uav(2), &frame(3)).unwrap(), 3);
        let e = admit(&routes, Identity::Uav(2), &frame(4)).unwrap_err();
        assert_eq!(e.why, Refusal::WrongOrigin);
        assert!(e.detail.contains("UAV 2 sent a task of UAV 4"), "{e}");
        let e = admit(&routes, Identity::Uav(4), &frame(3)).unwrap_err();
        assert_eq!(e.why, Refusal::WrongOrigin);
        let e = admit(&routes, Identity::Edge, &frame(3)).unwrap_err();
        assert_eq!(e.why, Refusal::NotFleetUav);
        let e = admit(&routes, Identity::Uav(2), b"garbage").unwrap_err();
        assert_eq!(e.why, Refusal::Malformed);
    }
}
