//! A MAVLink endpoint for the control plane: UDP (`udpin:`/`udpout:`) or a
//! serial port (`serial:`), MAVLink 2, optionally signed.
//!
//! Why our own UDP handling rather than `mavlink::connect`: the crate's
//! `udpin` replies only to the last sender, and the edge talks to a whole
//! fleet through one port. [`Link`] remembers the address each system id
//! last spoke from and sends to that system there; a broadcast goes to every
//! known peer. Each datagram may hold several frames; each frame is parsed
//! on its own, so a corrupt frame (bad CRC, garbage, unknown message id) is
//! skipped and counted without losing the ones around it.
//!
//! Signing (MAVLink 2 message signing, one shared key per fleet): with a key
//! set, every frame we send is signed and any received frame that is
//! unsigned or signed with another key (or replayed) is dropped and logged.
//! A key is 64 hex digits, or a passphrase hashed with SHA-256 the way
//! MAVProxy's `signing setup` and pymavlink do.
//!
//! Serial ports go through the `mavlink` crate's own blocking connection on
//! two threads; signing there is the crate's.

use std::collections::{HashMap, VecDeque};
use std::fmt;
use std::io;
use std::net::SocketAddr;
use std::path::Path;
use std::str::FromStr;
use std::sync::atomic::{AtomicU8, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError};

use mavlink::dialects::common::MavMessage;
use mavlink::{MAVLinkMessageRaw, MavHeader, MavlinkVersion, Message, SigningConfig, SigningData};
use sha2::{Digest, Sha256};
use tokio::net::UdpSocket;
use tokio::sync::mpsc;
use tracing::{debug, warn};

use crate::fleet::{MavlinkSection, beside_fleet};
use crate::mav::mission_protocol::Peer;

/// Where a MAVLink endpoint talks.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Endpoint {
    /// Bind here and answer whoever writes (the edge: many UAVs, one port).
    UdpIn(SocketAddr),
    /// Send to this address from an ephemeral port (an agent reaching the edge).
    UdpOut(SocketAddr),
    /// A serial device at a baud rate (`serial:/dev/ttyAMA0:57600`).
    Serial { path: String, baud: u32 },
}

impl FromStr for Endpoint {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let expected = "expected udpin:HOST:PORT, udpout:HOST:PORT or serial:DEVICE:BAUD";
        let (scheme, rest) = s
            .split_once(':')
            .ok_or_else(|| format!("{s:?}: {expected}"))?;
        let addr = |r: &str| {
            r.parse::<SocketAddr>()
                .map_err(|e| format!("{s:?}: {e} ({expected})"))
        };
        match scheme {
            "udpin" => Ok(Self::UdpIn(addr(rest)?)),
            "udpout" => Ok(Self::UdpOut(addr(rest)?)),
            "serial" => {
                let (path, baud) = rest
                    .rsplit_once(':')
                    .ok_or_else(|| format!("{s:?}: {expected}"))?;
                let baud = baud
                    .parse()
                    .map_err(|_| format!("{s:?}: baud {baud:?} is not a number ({expected})"))?;
                Ok(Self::Serial {
                    path: path.to_string(),
                    baud,
                })
            }
            _ => Err(format!("{s:?}: unknown scheme {scheme:?}; {expected}")),
        }
    }
}

impl fmt::Display for Endpoint {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::UdpIn(a) => write!(f, "udpin:{a}"),
            Self::UdpOut(a) => write!(f, "udpout:{a}"),
            Self::Serial { path, baud } => write!(f, "serial:{path}:{baud}"),
        }
    }
}

/// A `HEARTBEAT` from a non-autopilot component of type `t` (the edge is a
/// GCS, agents are onboard controllers).
pub fn heartbeat(t: mavlink::dialects::common::MavType) -> MavMessage {
    use mavlink::dialects::common::{HEARTBEAT_DATA, MavAutopilot, MavModeFlag, MavState};
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: t,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

/// A fleet's MAVLink 2 signing key.
#[derive(Clone, PartialEq, Eq)]
pub struct SigningKey(pub [u8; 32]);

impl fmt::Debug for SigningKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("SigningKey(..)")
    }
}

impl SigningKey {
    /// 64 hex digits are the key itself; anything else is a passphrase,
    /// hashed with SHA-256 (MAVProxy / pymavlink convention).
    pub fn parse(s: &str) -> Result<Self, String> {
        let s = s.trim();
        if s.is_empty() {
            return Err("signing key is empty".into());
        }
        if s.len() == 64 && s.bytes().all(|b| b.is_ascii_hexdigit()) {
            let mut k = [0u8; 32];
            for (i, k) in k.iter_mut().enumerate() {
                *k = u8::from_str_radix(&s[2 * i..2 * i + 2], 16)
                    .map_err(|e| format!("signing key: {e}"))?;
            }
            return Ok(Self(k));
        }
        Ok(Self(Sha256::digest(s.as_bytes()).into()))
    }

    /// The fleet's key from `[mavlink] signing_key_file`; `None` without one.
    pub fn from_fleet(m: &MavlinkSection, fleet_path: &Path) -> Result<Option<Self>, String> {
        let Some(f) = &m.signing_key_file else {
            return Ok(None);
        };
        let path = beside_fleet(fleet_path, f);
        let text = std::fs::read_to_string(&path).map_err(|e| {
            format!(
                "{}: `mavlink.signing_key_file` {}: {e}",
                fleet_path.display(),
                path.display()
            )
        })?;
        Self::parse(&text)
            .map(Some)
            .map_err(|e| format!("{}: {e}", path.display()))
    }
}

/// A frame that arrived.
#[derive(Clone, Debug)]
pub struct Received {
    pub from: Peer,
    pub msg: MavMessage,
}

/// Frames skipped so far, by reason.
#[derive(Debug, Default)]
pub struct LinkCounters {
    pub received: AtomicU64,
    pub unknown_message: AtomicU64,
    pub bad_signature: AtomicU64,
    pub malformed: AtomicU64,
}

// One per endpoint, never moved around: the variants' sizes do not matter.
#[allow(clippy::large_enum_variant)]
enum Io {
    Udp {
        sock: UdpSocket,
        fixed: Option<SocketAddr>,
        peers: Mutex<HashMap<u8, SocketAddr>>,
        last: Mutex<Option<SocketAddr>>,
        /// Frames of the last datagram not yet returned.
        pending: Mutex<VecDeque<Received>>,
        /// One receive buffer, reused (a datagram may be up to 64 KiB).
        buf: tokio::sync::Mutex<Vec<u8>>,
    },
    Serial {
        tx: std::sync::mpsc::Sender<(MavHeader, MavMessage)>,
        rx: tokio::sync::Mutex<mpsc::Receiver<(MavHeader, MavMessage)>>,
    },
}

/// One MAVLink endpoint speaking as `me`.
pub struct Link {
    io: Io,
    me: Peer,
    seq: AtomicU8,
    signing: Option<SigningData>,
    pub counters: Arc<LinkCounters>,
}

impl fmt::Debug for Link {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Link")
            .field("me", &self.me)
            .field("signed", &self.signing.is_some())
            .finish_non_exhaustive()
    }
}

const MAX_DATAGRAM: usize = 65_536;

impl Link {
    /// Opens `ep` as (system, component) `me`.
    pub async fn open(ep: &Endpoint, me: Peer, key: Option<&SigningKey>) -> io::Result<Self> {
        let cfg = key.map(|k| SigningConfig::new(k.0, 0, true, false));
        let io = match ep {
            Endpoint::UdpIn(a) => Io::Udp {
                sock: UdpSocket::bind(a).await?,
                fixed: None,
                peers: Mutex::default(),
                last: Mutex::default(),
                pending: Mutex::default(),
                buf: tokio::sync::Mutex::new(vec![0; MAX_DATAGRAM]),
            },
            Endpoint::UdpOut(a) => {
                let any: SocketAddr = if a.is_ipv4() { "0.0.0.0:0" } else { "[::]:0" }
                    .parse()
                    .map_err(|e| io::Error::other(format!("{e}")))?;
                Io::Udp {
                    sock: UdpSocket::bind(any).await?,
                    fixed: Some(*a),
                    peers: Mutex::default(),
                    last: Mutex::default(),
                    pending: Mutex::default(),
                    buf: tokio::sync::Mutex::new(vec![0; MAX_DATAGRAM]),
                }
            }
            Endpoint::Serial { path, baud } => open_serial(path, *baud, cfg.clone())?,
        };
        Ok(Self {
            io,
            me,
            seq: AtomicU8::new(0),
            signing: cfg.map(SigningData::from_config),
            counters: Arc::default(),
        })
    }

    pub fn me(&self) -> Peer {
        self.me
    }

    /// The bound UDP address (for `udpin:…:0` in tests).
    pub fn local_addr(&self) -> Option<SocketAddr> {
        match &self.io {
            Io::Udp { sock, .. } => sock.local_addr().ok(),
            Io::Serial { .. } => None,
        }
    }

    fn header(&self) -> MavHeader {
        MavHeader {
            system_id: u32::from(self.me.0),
            component_id: self.me.1,
            sequence: self.seq.fetch_add(1, Ordering::Relaxed),
        }
    }

    /// Encodes `msg` as one MAVLink 2 frame from us (signed if a key is set).
    pub fn encode(&self, msg: &MavMessage) -> Vec<u8> {
        let mut buf = Vec::with_capacity(300);
        // Writing into a Vec cannot fail.
        let _ = mavlink::write_v2_msg_signed(&mut buf, self.header(), msg, self.signing.as_ref());
        buf
    }

    /// Sends `msg` to system `to`, or to every known peer with `None`.
    /// A system never heard from is sent to the fixed (`udpout`) address or
    /// the last sender.
    pub async fn send(&self, to: Option<u8>, msg: &MavMessage) -> io::Result<()> {
        match &self.io {
            Io::Udp {
                sock,
                fixed,
                peers,
                last,
                ..
            } => {
                let buf = self.encode(msg);
                let dests: Vec<SocketAddr> = {
                    let peers = peers.lock().unwrap_or_else(PoisonError::into_inner);
                    let fallback = fixed.or(*last.lock().unwrap_or_else(PoisonError::into_inner));
                    match to {
                        Some(id) => peers.get(&id).copied().or(fallback).into_iter().collect(),
                        None if peers.is_empty() => fallback.into_iter().collect(),
                        None => {
                            let mut v: Vec<SocketAddr> = peers.values().copied().collect();
                            v.sort_unstable();
                            v.dedup();
                            v
                        }
                    }
                };
                for d in dests {
                    sock.send_to(&buf, d).await?;
                }
                Ok(())
            }
            Io::Serial { tx, .. } => tx
                .send((self.header(), msg.clone()))
                .map_err(|_| io::Error::new(io::ErrorKind::BrokenPipe, "serial writer stopped")),
        }
    }

    /// The next well-formed (and, with signing, correctly signed) message.
    pub async fn recv(&self) -> io::Result<Received> {
        match &self.io {
            Io::Udp {
                sock,
                peers,
                last,
                pending,
                buf,
                ..
            } => {
                if let Some(r) = pending
                    .lock()
                    .unwrap_or_else(PoisonError::into_inner)
                    .pop_front()
                {
                    return Ok(r);
                }
                let mut buf = buf.lock().await;
                loop {
                    let (n, addr) = sock.recv_from(&mut buf).await?;
                    let mut got: VecDeque<Received> = self.parse_datagram(&buf[..n], addr).into();
                    let Some(first) = got.pop_front() else {
                        continue;
                    };
                    {
                        let mut p = peers.lock().unwrap_or_else(PoisonError::into_inner);
                        p.insert(first.from.0, addr);
                        for r in &got {
                            p.insert(r.from.0, addr);
                        }
                        *last.lock().unwrap_or_else(PoisonError::into_inner) = Some(addr);
                    }
                    pending
                        .lock()
                        .unwrap_or_else(PoisonError::into_inner)
                        .extend(got);
                    return Ok(first);
                }
            }
            Io::Serial { rx, .. } => {
                let (h, msg) = rx.lock().await.recv().await.ok_or_else(|| {
                    io::Error::new(io::ErrorKind::BrokenPipe, "serial reader stopped")
                })?;
                self.counters.received.fetch_add(1, Ordering::Relaxed);
                Ok(Received {
                    from: (u8::try_from(h.system_id).unwrap_or(0), h.component_id),
                    msg,
                })
            }
        }
    }

    /// Every acceptable frame in one datagram, in order.
    pub fn parse_datagram(&self, bytes: &[u8], addr: SocketAddr) -> Vec<Received> {
        let mut reader = mavlink::MavlinkReader::new(bytes);
        let mut out = Vec::new();
        loop {
            let raw = match reader.read_any_raw_message::<MavMessage>() {
                Ok(r) => r,
                Err(mavlink::error::MessageReadError::Io(_)) => break,
                Err(e) => {
                    self.counters.malformed.fetch_add(1, Ordering::Relaxed);
                    debug!(%addr, error = %e, "malformed MAVLink frame");
                    continue;
                }
            };
            if let Some(s) = &self.signing {
                let ok = match &raw {
                    MAVLinkMessageRaw::V2(v2) => s.verify_signature(v2),
                    MAVLinkMessageRaw::V1(_) => false,
                };
                if !ok {
                    let n = self.counters.bad_signature.fetch_add(1, Ordering::Relaxed);
                    if n < 10 || n.is_power_of_two() {
                        warn!(%addr, system = raw.system_id(), msgid = raw.message_id(), rejected = n + 1, "unsigned or wrongly signed MAVLink message ignored");
                    }
                    continue;
                }
            }
            match MavMessage::parse(raw.version(), raw.message_id(), raw.payload()) {
                Ok(msg) => {
                    self.counters.received.fetch_add(1, Ordering::Relaxed);
                    let Ok(sys) = u8::try_from(raw.system_id()) else {
                        continue;
                    };
                    out.push(Received {
                        from: (sys, raw.component_id()),
                        msg,
                    });
                }
                Err(e) => {
                    self.counters
                        .unknown_message
                        .fetch_add(1, Ordering::Relaxed);
                    debug!(%addr, msgid = raw.message_id(), error = %e, "unparsable MAVLink message skipped");
                }
            }
        }
        out
    }
}

/// Serial: the `mavlink` crate's blocking connection, bridged by a reader
/// and a writer thread.
fn open_serial(path: &str, baud: u32, signing: Option<SigningConfig>) -> io::Result<Io> {
    use mavlink::MavConnection;
    let mut conn = mavlink::connect::<MavMessage>(&format!("serial:{path}:{baud}"))?;
    conn.set_protocol_version(MavlinkVersion::V2);
    conn.setup_signing(signing);
    let conn = Arc::new(conn);
    let (in_tx, in_rx) = mpsc::channel(256);
    let (out_tx, out_rx) = std::sync::mpsc::channel::<(MavHeader, MavMessage)>();
    let reader = conn.clone();
    std::thread::Builder::new()
        .name("mavlink-serial-rx".into())
        .spawn(move || {
            loop {
                match reader.recv() {
                    Ok(m) => {
                        if in_tx.blocking_send(m).is_err() {
                            return;
                        }
                    }
                    Err(mavlink::error::MessageReadError::Io(e))
                        if e.kind() != io::ErrorKind::WouldBlock
                            && e.kind() != io::ErrorKind::TimedOut =>
                    {
                        warn!(error = %e, "serial port closed");
                        return;
                    }
                    Err(e) => debug!(error = %e, "serial frame skipped"),
                }
            }
        })?;
    std::thread::Builder::new()
        .name("mavlink-serial-tx".into())
        .spawn(move || {
            while let Ok((h, m)) = out_rx.recv() {
                if let Err(e) = conn.send(&h, &m) {
                    warn!(error = %e, "serial write failed");
                }
            }
        })?;
    Ok(Io::Serial {
        tx: out_tx,
        rx: tokio::sync::Mutex::new(in_rx),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::MavType;

    fn hb() -> MavMessage {
        heartbeat(MavType::MAV_TYPE_ONBOARD_CONTROLLER)
    }

    #[test]
    fn endpoints_parse_and_print() {
        for s in [
            "udpin:0.0.0.0:14550",
            "udpout:127.0.0.1:14550",
            "serial:/dev/ttyAMA0:57600",
        ] {
            assert_eq!(Endpoint::from_str(s).map(|e| e.to_string()), Ok(s.into()));
        }
        let e = Endpoint::from_str("tcp:1.2.3.4:5").unwrap_err();
        assert!(e.contains("unknown scheme"), "{e}");
        assert!(Endpoint::from_str("udpin:nowhere").is_err());
        assert!(Endpoint::from_str("serial:/dev/x:fast").is_err());
    }

    #[test]
    fn keys_are_hex_or_hashed_passphrases() {
        let hex = "00".repeat(31) + "ff";
        assert_eq!(SigningKey::parse(&hex).unwrap().0[31], 0xff);
        let a = SigningKey::parse("fleet secret").unwrap();
        assert_eq!(a, SigningKey::parse("fleet secret").unwrap());
        assert_ne!(a, SigningKey::parse("other").unwrap());
        assert!(SigningKey::parse("  ").is_err());
    }

    #[tokio::test]
    async fn udp_round_trip_skips_garbage_and_learns_peers() {
        let edge_ep = Endpoint::UdpIn("127.0.0.1:0".parse().unwrap());
        let edge = Link::open(&edge_ep, (250, 190), None).await.unwrap();
        let at = edge.local_addr().unwrap();
        let uav = Link::open(&Endpoint::UdpOut(at), (7, 191), None)
            .await
            .unwrap();
        // Garbage, then a frame with a flipped CRC byte, then a good frame.
        let raw = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        raw.send_to(b"\xfd\x09garbage", at).unwrap();
        let mut bad = uav.encode(&hb());
        let n = bad.len();
        bad[n - 1] ^= 0xff;
        raw.send_to(&bad, at).unwrap();
        uav.send(None, &hb()).await.unwrap();
        let r = edge.recv().await.unwrap();
        assert_eq!(r.from, (7, 191));
        assert!(matches!(r.msg, MavMessage::HEARTBEAT(_)));
        // The edge now answers system 7 where it spoke from.
        edge.send(Some(7), &hb()).await.unwrap();
        let back = uav.recv().await.unwrap();
        assert_eq!(back.from, (250, 190));
    }

    #[tokio::test]
    async fn signing_drops_unsigned_and_foreign_frames() {
        let key = SigningKey::parse("fleet").unwrap();
        let edge = Link::open(
            &Endpoint::UdpIn("127.0.0.1:0".parse().unwrap()),
            (250, 190),
            Some(&key),
        )
        .await
        .unwrap();
        let at = edge.local_addr().unwrap();
        let addr: SocketAddr = "127.0.0.1:9".parse().unwrap();
        let plain = Link::open(&Endpoint::UdpOut(at), (7, 191), None)
            .await
            .unwrap();
        let other_key = SigningKey::parse("not the fleet").unwrap();
        let foreign = Link::open(&Endpoint::UdpOut(at), (8, 191), Some(&other_key))
            .await
            .unwrap();
        let good = Link::open(&Endpoint::UdpOut(at), (9, 191), Some(&key))
            .await
            .unwrap();
        assert!(edge.parse_datagram(&plain.encode(&hb()), addr).is_empty());
        assert!(edge.parse_datagram(&foreign.encode(&hb()), addr).is_empty());
        let ok = edge.parse_datagram(&good.encode(&hb()), addr);
        assert_eq!(ok.len(), 1);
        assert_eq!(ok[0].from, (9, 191));
        assert_eq!(edge.counters.bad_signature.load(Ordering::Relaxed), 2);
        // A replayed frame (same timestamp) is refused too.
        let frame = good.encode(&hb());
        assert_eq!(edge.parse_datagram(&frame, addr).len(), 1);
        assert!(edge.parse_datagram(&frame, addr).is_empty());
    }
}
