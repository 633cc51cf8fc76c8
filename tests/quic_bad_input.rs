//! QUIC bad input against a real edge (`serve` with a fleet CA): peers with
//! an expired certificate, a certificate from another CA, or frames whose
//! origin does not route through them; streams that end mid-frame or run
//! past the frame limit. Each is refused with a logged reason and counted by
//! reason in the report; an oversize frame's sender always learns of the
//! refusal (STOP_SENDING with `STOP_REFUSED`); after a bad stream a good one
//! on the same connection still gets through, and a peer that speaks for a
//! UAV it does not relay is disconnected. No step waits on a timer: each
//! waits on the peer's answer.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::net::SocketAddr;
use std::path::Path;
use std::time::Duration;

use a2uav_common::CompressionLevel;
use a2uav_common::wire::pki::{FleetTls, Identity, certs};
use a2uav_common::wire::quic::STOP_REFUSED;
use a2uav_common::wire::uav_to_edge::{Task, TaskHeader, encode};
use a2uav_tests::{TempDir, start_edge};
use serde_json::Value;

/// 3 -> edge, 4 -> 2 -> edge.
const FLEET: &str = "deadline_ms = 60000\n[edge]\ndata_addr = \"127.0.0.1:1\"\n[quic]\ncerts = \"certs\"\n\
[[uav]]\nid = 1\ndata_addr = \"127.0.0.1:0\"\nnext_hop = \"edge\"\nrole = \"relay\"\n\
[[uav]]\nid = 2\ndata_addr = \"127.0.0.1:0\"\nnext_hop = \"edge\"\nrole = \"relay\"\n\
[[uav]]\nid = 3\ndata_addr = \"127.0.0.1:0\"\nnext_hop = \"edge\"\nrole = \"relay\"\n\
[[uav]]\nid = 4\ndata_addr = \"127.0.0.1:0\"\nnext_hop = 2\nrole = \"relay\"\n";

fn frame(origin: u32, id: u64, payload: usize) -> Vec<u8> {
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
        payload: vec![0xAB; payload],
    })
}

/// What the sender of one stream learns.
#[derive(Debug, PartialEq, Eq)]
enum Sent {
    /// The receiver's QUIC stack acknowledged every byte and the end.
    Accepted,
    /// The receiver stopped the stream with this code.
    Stopped(u32),
    /// The connection is gone.
    ConnectionClosed(String),
}

/// Sends one stream and waits for the receiver's answer (an event, not a
/// timer: the 10 s bound only turns a hang into a failure).
async fn send(conn: &quinn::Connection, bytes: &[u8]) -> Sent {
    let answer = async {
        let mut s = match conn.open_uni().await {
            Ok(s) => s,
            Err(e) => return Sent::ConnectionClosed(e.to_string()),
        };
        match s.write_all(bytes).await {
            Ok(()) => {}
            Err(quinn::WriteError::Stopped(code)) => {
                return Sent::Stopped(u32::try_from(code.into_inner()).unwrap());
            }
            Err(e) => return Sent::ConnectionClosed(e.to_string()),
        }
        if let Err(e) = s.finish() {
            return Sent::ConnectionClosed(e.to_string());
        }
        match s.stopped().await {
            Ok(None) => Sent::Accepted,
            Ok(Some(code)) => Sent::Stopped(u32::try_from(code.into_inner()).unwrap()),
            Err(e) => Sent::ConnectionClosed(e.to_string()),
        }
    };
    tokio::time::timeout(Duration::from_secs(10), answer)
        .await
        .expect("the edge neither took nor refused the stream")
}

async fn connect(certs: &Path, me: u32, edge: SocketAddr) -> Result<quinn::Connection, String> {
    // A certificate that cannot be loaded is the test's fault, not a refusal.
    let tls = FleetTls::load(certs, Identity::Uav(me)).expect("the client's certificate loads");
    let mut ep = quinn::Endpoint::client("127.0.0.1:0".parse().unwrap()).unwrap();
    ep.set_default_client_config(tls.client_config().unwrap());
    let conn = ep
        .connect(edge, "edge.a2uav")
        .unwrap()
        .await
        .map_err(|e| e.to_string())?;
    // The server checks the client certificate after the client thinks it is
    // done: a refused client sees its first stream fail.
    match send(&conn, &frame(me, 0, 10)).await {
        Sent::Accepted => Ok(conn),
        other => Err(format!(
            "{other:?}, the connection's close reason: {:?}",
            conn.close_reason()
        )),
    }
}

#[test]
fn bad_quic_peers_and_streams_are_refused_and_good_ones_pass() {
    a2uav_common::wire::pki::install_crypto_provider();
    let dir = TempDir::new("quic-bad");
    let certs_dir = dir.path("certs");
    certs::init(&certs_dir, 30).unwrap();
    for (who, days) in [
        (Identity::Edge, 30),
        (Identity::Uav(3), 30),
        (Identity::Uav(4), -1),
    ] {
        certs::issue(&certs_dir, who, days).unwrap();
    }
    // A certificate for UAV 3 from a different CA.
    let rogue = dir.path("rogue");
    certs::init(&rogue, 30).unwrap();
    certs::issue(&rogue, Identity::Uav(3), 30).unwrap();
    std::fs::copy(certs_dir.join("ca.pem"), rogue.join("ca.pem")).unwrap();

    let fleet = dir.path("fleet.toml");
    std::fs::write(&fleet, FLEET).unwrap();
    let (mut edge, addr) = start_edge(
        &dir,
        &["--fleet", fleet.to_str().unwrap(), "--max-payload", "4096"],
    );
    let addr: SocketAddr = addr.parse().unwrap();
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        // Expired and foreign-CA certificates: refused at the handshake.
        // The edge's rustls closes with the TLS alert and names the reason:
        // certificate_expired (crypto 0x2d) and decrypt_error (0x33).
        for (certs, uav, what, reason) in [
            (&certs_dir, 4, "expired certificate", "certificate expired"),
            (&rogue, 3, "certificate of another CA", "BadSignature"),
        ] {
            let e = connect(certs, uav, addr)
                .await
                .err()
                .unwrap_or_else(|| panic!("{what}: accepted"));
            assert!(
                e.contains("invalid peer certificate") && e.contains(reason),
                "{what}: not refused for {reason:?}: {e}"
            );
        }

        let conn = connect(&certs_dir, 3, addr).await.expect("valid UAV 3");
        // A stream that ends mid-frame: its bytes all arrive (nothing for the
        // edge to stop), and the edge's check refuses it.
        let f = frame(3, 2, 100);
        assert_eq!(send(&conn, &f[..f.len() / 2]).await, Sent::Accepted);
        // A header declaring a payload one byte over the 4 KiB limit is
        // stopped before the sender can complete it: a protocol property, not
        // a race (the edge's stream window is the payload limit and it reads
        // only the header before deciding; see `quic::STOP_REFUSED`). One
        // byte over is the tightest case: a receiver that read even a few
        // payload bytes before deciding would grant the credit to finish.
        assert_eq!(
            send(&conn, &frame(3, 3, 4097)).await,
            Sent::Stopped(STOP_REFUSED),
            "oversize frame"
        );
        // A frame at the limit is longer than the edge's stream window and
        // still arrives: the edge grants credit as it reads.
        assert_eq!(send(&conn, &frame(3, 4, 4096)).await, Sent::Accepted);
        // The connection still carries small good frames.
        assert_eq!(send(&conn, &frame(3, 5, 10)).await, Sent::Accepted);
        // UAV 4's frames do not route through UAV 3: the edge closes the
        // connection with STOP_REFUSED (what the spoofing stream itself
        // sees depends on which packet arrives first, so only the close is
        // asserted).
        let _ = send(&conn, &frame(4, 6, 10)).await;
        let closed = tokio::time::timeout(Duration::from_secs(10), conn.closed())
            .await
            .expect("the edge did not close the spoofing connection");
        match closed {
            quinn::ConnectionError::ApplicationClosed(c) => {
                assert_eq!(c.error_code, STOP_REFUSED.into(), "{c:?}");
            }
            other => panic!("closed for another reason: {other:?}"),
        }
        assert!(
            matches!(
                send(&conn, &frame(3, 7, 10)).await,
                Sent::ConnectionClosed(_)
            ),
            "a spoofing peer is disconnected"
        );
    });
    assert!(edge.terminate(Duration::from_secs(30)).success());
    let report: Value = edge.events_named("report").pop().unwrap();
    // Three good frames of UAV 3 arrived (the probe in `connect`, the one at
    // the limit and the small one); nothing of UAV 4.
    assert_eq!(report["overall"]["delivered"], 3, "{report}");
    assert_eq!(report["per_uav"]["3"]["delivered"], 3);
    assert!(report["per_uav"].get("4").is_none(), "{report}");
    // Each refusal once, by reason.
    assert_eq!(
        report["refusals"],
        serde_json::json!({"handshake": 2, "too_long": 1, "malformed": 1, "wrong_origin": 1}),
        "{report}"
    );
    let log = edge.log_text();
    for reason in [
        "QUIC handshake refused",
        "does not route through this peer",
        "malformed or truncated task frame",
        "longer than the frame limit",
    ] {
        assert!(log.contains(reason), "edge log lacks {reason:?}:\n{log}");
    }
    assert_eq!(report["bad_connections"], 5, "{report}");
}
