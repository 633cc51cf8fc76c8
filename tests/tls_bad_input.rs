//! Attacks on the TLS-over-TCP data plane of a real edge (`serve` with
//! `[tcp] tls = true`): a plain-TCP client, a certificate from another CA,
//! an expired certificate, a revoked UAV, a valid UAV sending another UAV's
//! tasks, a truncated TLS record, and a client that never finishes its
//! handshake. Each is refused and counted by reason; none gets a frame
//! counted; a good UAV's frames before and after all of them are counted.
//! Every step waits on the edge's answer (the connection closing), never on
//! a timer; the bounds only turn a hang into a failure.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::net::SocketAddr;
use std::path::Path;
use std::time::Duration;

use a2uav_common::CompressionLevel;
use a2uav_common::wire::pki::{FleetTls, Identity, certs};
use a2uav_common::wire::tls::{ClientStream, TcpTls};
use a2uav_common::wire::uav_to_edge::{Task, TaskHeader, encode};
use a2uav_tests::{Daemon, TempDir, bin, fleet_certs, start_edge};
use serde_json::{Value, json};
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

/// 3 -> 1 -> edge, 2 -> edge.
const FLEET: &str = "deadline_ms = 60000\n[edge]\ndata_addr = \"127.0.0.1:1\"\n\
[certs]\ndir = \"certs\"\n[tcp]\ntls = true\n\
[[uav]]\nid = 1\ndata_addr = \"127.0.0.1:0\"\nnext_hop = \"edge\"\nrole = \"relay\"\n\
[[uav]]\nid = 2\ndata_addr = \"127.0.0.1:0\"\nnext_hop = \"edge\"\nrole = \"relay\"\n\
[[uav]]\nid = 3\ndata_addr = \"127.0.0.1:0\"\nnext_hop = 1\nrole = \"relay\"\n\
[[uav]]\nid = 4\ndata_addr = \"127.0.0.1:0\"\nnext_hop = 1\nrole = \"relay\"\n";

fn frame(origin: u32, id: u64) -> Vec<u8> {
    encode(&Task {
        header: TaskHeader {
            task_id: id,
            origin_uav: origin,
            target_id: 1,
            level: CompressionLevel::new(10).unwrap(),
            created_us: a2uav_common::clock::now_us(),
            scenario: "all".into(),
            ground_truth: None,
        },
        payload: vec![0xAB; 100],
    })
}

/// Reads until the edge closes the connection (EOF or an error such as a
/// TLS alert); panics if it stays open for 10 s.
async fn closed_by_edge(mut s: impl AsyncRead + Unpin, what: &str) {
    let mut buf = [0u8; 256];
    let end = tokio::time::timeout(Duration::from_secs(10), async {
        loop {
            match s.read(&mut buf).await {
                Ok(0) | Err(_) => return,
                Ok(_) => {}
            }
        }
    })
    .await;
    assert!(end.is_ok(), "{what}: the edge kept the connection open");
}

fn tcp_tls(dir: &Path, who: Identity) -> TcpTls {
    TcpTls::new(&FleetTls::load(dir, who).unwrap()).unwrap()
}

/// Connects to the edge as `who` (certificates in `dir`) and sends
/// `frames`; returns the stream once the frames are written, or the error.
async fn send_as(
    dir: &Path,
    who: Identity,
    edge: SocketAddr,
    frames: &[Vec<u8>],
) -> std::io::Result<ClientStream> {
    send_to(dir, who, (edge, Identity::Edge), frames).await
}

/// [`send_as`] to any listener, `to` = (its address, who it must be).
async fn send_to(
    dir: &Path,
    who: Identity,
    to: (SocketAddr, Identity),
    frames: &[Vec<u8>],
) -> std::io::Result<ClientStream> {
    let tcp = TcpStream::connect(to.0).await?;
    let mut s = tcp_tls(dir, who).connect(tcp, to.1).await?;
    for f in frames {
        s.write_all(f).await?;
    }
    s.flush().await?;
    Ok(s)
}

#[test]
fn tls_attacks_are_refused_and_a_good_uav_is_counted() {
    a2uav_common::wire::pki::install_crypto_provider();
    let dir = TempDir::new("tls-bad");
    let certs_dir = dir.path("certs");
    fleet_certs(&certs_dir, &[1, 2, 4]);
    // UAV 4 is lost and revoked; its files are in an attacker's hands.
    let stolen = dir.path("stolen");
    std::fs::create_dir_all(&stolen).unwrap();
    for f in ["ca.pem", "uav-4.pem", "uav-4.key"] {
        std::fs::copy(certs_dir.join(f), stolen.join(f)).unwrap();
    }
    certs::revoke(&certs_dir, Identity::Uav(4)).unwrap();
    // UAV 2's certificate expired yesterday (same CA).
    let expired = dir.path("expired");
    std::fs::create_dir_all(&expired).unwrap();
    for f in ["ca.pem", "ca.key"] {
        std::fs::copy(certs_dir.join(f), expired.join(f)).unwrap();
    }
    certs::issue(&expired, Identity::Uav(2), -1).unwrap();
    // A certificate for UAV 1 from another CA that trusts our edge.
    let rogue = dir.path("rogue");
    certs::init(&rogue, 30).unwrap();
    certs::issue(&rogue, Identity::Uav(1), 30).unwrap();
    std::fs::copy(certs_dir.join("ca.pem"), rogue.join("ca.pem")).unwrap();

    let fleet = dir.path("fleet.toml");
    std::fs::write(&fleet, FLEET).unwrap();
    let (mut edge, addr) = start_edge(&dir, &["--fleet", fleet.to_str().unwrap()]);
    let listening = edge.wait_event("listening", Duration::from_secs(1));
    assert_eq!(listening["tls"], true, "{listening}");
    let addr: SocketAddr = addr.parse().unwrap();
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        // The good relay: its own task and one of its child's.
        let mut good = send_as(
            &certs_dir,
            Identity::Uav(1),
            addr,
            &[frame(1, 0), frame(3, 0)],
        )
        .await
        .expect("UAV 1 is a fleet member");

        // 1. A plain-TCP client sends a frame as if there were no TLS.
        let mut plain = TcpStream::connect(addr).await.unwrap();
        plain.write_all(&frame(1, 50)).await.unwrap();
        closed_by_edge(plain, "plain TCP").await;
        // 2. Another CA (its folder holds our ca.pem, so it trusts the
        // edge): the edge refuses the client's certificate.
        let refused = |r: std::io::Result<ClientStream>| r.map(drop).unwrap_err();
        let e = refused(send_as(&rogue, Identity::Uav(1), addr, &[frame(1, 51)]).await);
        assert_eq!(
            e.kind(),
            std::io::ErrorKind::PermissionDenied,
            "another CA: {e}"
        );
        assert!(
            e.to_string().contains("edge did not admit us"),
            "another CA: {e}"
        );
        // 3. Expired, 4. revoked (the lost UAV's own, otherwise valid,
        // certificate): the client learns of the edge's verdict at connect.
        for (dir, who, what) in [(&expired, 2, "expired"), (&stolen, 4, "revoked")] {
            let e = refused(send_as(dir, Identity::Uav(who), addr, &[frame(who, 52)]).await);
            assert_eq!(
                e.kind(),
                std::io::ErrorKind::PermissionDenied,
                "{what}: {e}"
            );
            assert!(
                e.to_string().contains("edge did not admit us"),
                "{what}: {e}"
            );
        }
        // 5. A valid UAV 2 sends a task of UAV 3 (3 routes through 1, not 2).
        let s = send_as(&certs_dir, Identity::Uav(2), addr, &[frame(3, 54)])
            .await
            .expect("UAV 2 is a fleet member");
        closed_by_edge(s, "spoofed origin").await;
        // 6. A TLS record header promising 512 bytes, 5 sent, then EOF.
        let mut cut = TcpStream::connect(addr).await.unwrap();
        cut.write_all(&[0x16, 0x03, 0x01, 0x02, 0x00, 1, 2, 3, 4, 5])
            .await
            .unwrap();
        cut.shutdown().await.unwrap();
        closed_by_edge(cut, "truncated record").await;
        // 7. Connects and never speaks: dropped after the handshake timeout
        // (5 s), so it holds nothing longer.
        let silent = TcpStream::connect(addr).await.unwrap();
        closed_by_edge(silent, "silent client").await;

        // 8. A valid UAV whose frame ends half way, 9. one whose header
        // declares a payload over the edge's 4 MiB limit (refused from the
        // header; the rest of the write may fail, the edge having closed).
        let half = frame(1, 55);
        let mut s = send_as(
            &certs_dir,
            Identity::Uav(1),
            addr,
            &[half[..half.len() / 2].to_vec()],
        )
        .await
        .unwrap();
        s.shutdown().await.unwrap();
        closed_by_edge(s, "truncated frame").await;
        let mut s = send_as(&certs_dir, Identity::Uav(1), addr, &[])
            .await
            .unwrap();
        // A 100-byte frame whose payload length (the u64 before the
        // payload) is patched to 5 MiB.
        let mut oversize = frame(1, 57);
        let at = oversize.len() - 100 - 8;
        oversize[at..at + 8].copy_from_slice(&(5u64 << 20).to_le_bytes());
        let _ = s.write_all(&oversize).await;
        let _ = s.flush().await;
        closed_by_edge(s, "oversize frame").await;

        // The mission goes on: the good connection still carries frames,
        // and a new one is accepted.
        good.write_all(&frame(1, 1)).await.unwrap();
        good.flush().await.unwrap();
        good.shutdown().await.unwrap();
        let mut again = send_as(&certs_dir, Identity::Uav(1), addr, &[frame(3, 1)])
            .await
            .expect("UAV 1 again");
        again.shutdown().await.unwrap();
        closed_by_edge(good, "good, after its shutdown").await;
        closed_by_edge(again, "again, after its shutdown").await;
    });
    assert!(edge.terminate(Duration::from_secs(30)).success());
    let report: Value = edge.events_named("report").pop().unwrap();
    assert_eq!(report["overall"]["delivered"], 4, "{report}");
    assert_eq!(report["per_uav"]["1"]["delivered"], 2, "{report}");
    assert_eq!(report["per_uav"]["3"]["delivered"], 2, "{report}");
    for spoofed in ["2", "4"] {
        assert!(report["per_uav"].get(spoofed).is_none(), "{report}");
    }
    assert_eq!(
        report["refusals"],
        json!({"handshake": 4, "revoked": 1, "wrong_origin": 1, "slow_handshake": 1,
               "malformed": 1, "too_long": 1}),
        "{report}"
    );
    assert_eq!(report["bad_connections"], 9, "{report}");
    let log = edge.log_text();
    assert!(
        log.contains("UAV 2 sent a task of UAV 3"),
        "the spoofer is named by its certificate: {log}"
    );
    // Bad frames of an authenticated peer name it too.
    let named = log
        .lines()
        .filter(|l| l.contains("identity=UAV 1") && l.contains("closing connection"))
        .count();
    assert_eq!(named, 2, "{log}");
}

/// A real relay over TLS: its child's tasks reach the edge through it; a
/// valid UAV that is not on a task's route cannot slip that task in through
/// the relay (the relay refuses it; the edge never sees it).
#[test]
fn a_tls_relay_forwards_its_child_and_refuses_a_spoofer() {
    a2uav_common::wire::pki::install_crypto_provider();
    let dir = TempDir::new("tls-relay");
    let certs_dir = dir.path("certs");
    fleet_certs(&certs_dir, &[1, 2, 3]);
    let fleet = dir.path("fleet.toml");
    std::fs::write(&fleet, FLEET).unwrap();
    let fleet_arg = fleet.display().to_string();
    let (mut edge, edge_addr) = start_edge(&dir, &["--fleet", &fleet_arg]);
    let mut relay = Daemon::start(
        "uav1",
        &bin("a2uav-agent"),
        &[
            "--fleet".into(),
            fleet_arg,
            "--id".into(),
            "1".into(),
            "--upstream".into(),
            edge_addr,
        ],
        &dir.0,
        &[],
    );
    let relay_addr: SocketAddr =
        relay.wait_event("listening", Duration::from_secs(30))["data_addr"]
            .as_str()
            .unwrap()
            .parse()
            .unwrap();
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let to_relay = |who: u32, frames: Vec<Vec<u8>>| {
            let certs_dir = certs_dir.clone();
            async move {
                send_to(
                    &certs_dir,
                    Identity::Uav(who),
                    (relay_addr, Identity::Uav(1)),
                    &frames,
                )
                .await
                .expect("the relay is UAV 1")
            }
        };
        // UAV 3's route runs through UAV 1.
        let mut child = to_relay(3, vec![frame(3, 0), frame(3, 1)]).await;
        child.shutdown().await.unwrap();
        closed_by_edge(child, "child, after its shutdown").await;
        // UAV 2 is valid but not on UAV 3's route.
        let spoofer = to_relay(2, vec![frame(3, 9)]).await;
        closed_by_edge(spoofer, "spoofer at the relay").await;
    });
    assert!(relay.terminate(Duration::from_secs(20)).success());
    let stats = relay.events_named("stats").pop().unwrap()["stats"].clone();
    assert_eq!(stats["bad_child_connections"], 1, "{stats}");
    assert_eq!(stats["relayed_in"], 2, "{stats}");
    assert!(edge.terminate(Duration::from_secs(30)).success());
    let report: Value = edge.events_named("report").pop().unwrap();
    assert_eq!(report["per_uav"]["3"]["delivered"], 2, "{report}");
    assert_eq!(report["overall"]["delivered"], 2, "{report}");
    assert_eq!(report["refusals"], json!({}), "{report}");
    let log = relay.log_text();
    assert!(
        log.contains("UAV 2 sent a task of UAV 3"),
        "the relay names the spoofer: {log}"
    );
}
