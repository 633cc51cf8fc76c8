//! QUIC bad input against a real edge (`serve` with a fleet CA): peers with
//! an expired certificate, a certificate from another CA, or frames whose
//! origin does not route through them; streams that end mid-frame or run
//! past the frame limit. Each is refused with a logged reason; after a bad
//! stream a good one on the same connection still gets through, and a peer
//! that speaks for a UAV it does not relay is disconnected.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::net::SocketAddr;
use std::path::Path;
use std::time::Duration;

use a2uav_common::CompressionLevel;
use a2uav_common::quic::{FleetTls, Identity, certs};
use a2uav_common::uav_to_edge::{Task, TaskHeader, encode};
use a2uav_tests::{TempDir, start_edge};
use serde_json::Value;

/// 3 -> 1 -> edge, 4 -> 2 -> edge.
const FLEET: &str = "deadline_ms = 60000\n[edge]\ndata_addr = \"127.0.0.1:1\"\n[quic]\ncerts = \"certs\"\n\
[[uav]]\nid = 1\ndata_addr = \"127.0.0.1:0\"\nnext_hop = \"edge\"\nrole = \"relay\"\n\
[[uav]]\nid = 2\ndata_addr = \"127.0.0.1:0\"\nnext_hop = \"edge\"\nrole = \"relay\"\n\
[[uav]]\nid = 3\ndata_addr = \"127.0.0.1:0\"\nnext_hop = 1\nrole = \"relay\"\n\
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

async fn connect(certs: &Path, me: u32, edge: SocketAddr) -> Result<quinn::Connection, String> {
    let tls = FleetTls::load(certs, Identity::Uav(me)).map_err(|e| e.to_string())?;
    let mut ep = quinn::Endpoint::client("127.0.0.1:0".parse().unwrap()).unwrap();
    ep.set_default_client_config(tls.client_config().unwrap());
    let conn = ep
        .connect(edge, "edge.a2uav")
        .unwrap()
        .await
        .map_err(|e| e.to_string())?;
    // The server checks the client certificate after the client thinks it is
    // done: a refused client sees its first stream fail.
    let mut s = conn.open_uni().await.map_err(|e| e.to_string())?;
    s.write_all(&frame(me, 0, 10))
        .await
        .map_err(|e| e.to_string())?;
    s.finish().map_err(|e| e.to_string())?;
    match tokio::time::timeout(Duration::from_secs(3), s.stopped()).await {
        Ok(Ok(None)) => Ok(conn),
        other => Err(format!("{other:?}")),
    }
}

async fn send(conn: &quinn::Connection, bytes: &[u8]) -> Result<(), String> {
    let mut s = conn.open_uni().await.map_err(|e| e.to_string())?;
    s.write_all(bytes).await.map_err(|e| e.to_string())?;
    s.finish().map_err(|e| e.to_string())?;
    match tokio::time::timeout(Duration::from_secs(3), s.stopped()).await {
        Ok(Ok(None)) => Ok(()),
        other => Err(format!("{other:?}")),
    }
}

#[test]
fn bad_quic_peers_and_streams_are_refused_and_good_ones_pass() {
    a2uav_common::quic::install_crypto_provider();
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
        assert!(
            connect(&certs_dir, 4, addr).await.is_err(),
            "expired certificate"
        );
        assert!(
            connect(&rogue, 3, addr).await.is_err(),
            "certificate of another CA"
        );

        let conn = connect(&certs_dir, 3, addr).await.expect("valid UAV 3");
        // A stream that ends mid-frame: read whole by QUIC, refused by the check.
        let f = frame(3, 2, 100);
        send(&conn, &f[..f.len() / 2])
            .await
            .expect("the bytes themselves arrive");
        // A stream longer than the limit (payload 16 KiB > 4 KiB) is stopped.
        assert!(
            send(&conn, &frame(3, 3, 16_384)).await.is_err(),
            "oversize frame"
        );
        // The connection still carries good frames.
        send(&conn, &frame(3, 4, 10))
            .await
            .expect("good frame after bad ones");
        // UAV 4's frames do not route through UAV 3: the connection is closed.
        let _ = send(&conn, &frame(4, 5, 10)).await;
        tokio::time::sleep(Duration::from_millis(300)).await;
        assert!(
            send(&conn, &frame(3, 6, 10)).await.is_err(),
            "a spoofing peer is disconnected"
        );
        conn.close(0u32.into(), b"done");
    });
    assert!(edge.terminate(Duration::from_secs(30)).success());
    let report: Value = edge.events_named("report").pop().unwrap();
    // Two good frames of UAV 3 arrived (the probe in `connect` and the last one).
    assert_eq!(report["overall"]["delivered"], 2, "{report}");
    assert_eq!(report["per_uav"]["3"]["delivered"], 2);
    let log = edge.log_text();
    for reason in [
        "QUIC handshake refused",
        "does not route through this peer",
        "malformed or truncated task frame",
        "longer than the frame limit",
    ] {
        assert!(log.contains(reason), "edge log lacks {reason:?}:\n{log}");
    }
    assert!(report["bad_connections"].as_u64().unwrap() >= 5, "{report}");
}
