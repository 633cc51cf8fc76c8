//! QUIC for the task relay: TLS 1.3 with mutual authentication from a fleet
//! CA, and the identities the certificates carry.
//!
//! Why QUIC here (paper, channel errors): over TCP one lost segment stalls
//! every frame queued behind it, and a frame that will miss its deadline is
//! still retransmitted. With one unidirectional stream per task there is no
//! head-of-line blocking between tasks, and a sender can reset a stream
//! whose deadline has passed so its bytes stop taking the link.
//!
//! Identities, certificates and revocation: [`crate::wire::pki`]; which
//! hop may send which origin: [`crate::wire::admission`].

use std::sync::Arc;
use std::time::Duration;

use tokio::sync::mpsc;
use tracing::{debug, info, warn};

use crate::wire::admission::{Refusal, Routes};
use crate::wire::pki::{FleetTls, Identity, TlsError};
use crate::wire::uav_to_edge::{FrameError, Limits, check, peek_route};

use rustls::pki_types::CertificateDer;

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
    /// A server that requires a client certificate from the fleet CA and
    /// receives task frames within `limits` (which set its stream window).
    pub fn server_config(&self, limits: &Limits) -> Result<quinn::ServerConfig, TlsError> {
        let tls = self.rustls_server(ALPN)?;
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
        let tls = self.rustls_client(ALPN)?;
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
    Identity::from_chain(&certs)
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::pki::certs;

    fn scratch(tag: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("a2uav-quic-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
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
