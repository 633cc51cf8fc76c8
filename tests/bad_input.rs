//! A peer that misbehaves loses its own connection and nothing else: the
//! daemon keeps serving, other connections keep working, and tasks accepted
//! before the bad bytes are still counted.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::{Read, Write};
use std::net::TcpStream;
use std::time::{Duration, Instant};

use a2uav_common::CompressionLevel;
use a2uav_common::wire::uav_to_edge::{Task, TaskHeader, encode};
use a2uav_tests::{Daemon, TempDir, bin, start_edge};
use serde_json::Value;

fn task(id: u64, payload: Vec<u8>) -> Vec<u8> {
    encode(&Task {
        header: TaskHeader {
            task_id: id,
            origin_uav: 9,
            target_id: 1,
            level: CompressionLevel::new(20).unwrap(),
            created_us: a2uav_common::clock::now_us(),
            scenario: "all".into(),
            ground_truth: Some(0),
        },
        payload,
    })
}

fn jpeg() -> Vec<u8> {
    let img = image::RgbImage::from_fn(64, 48, |x, y| image::Rgb([x as u8 * 4, y as u8 * 5, 90]));
    let mut out = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 80)
        .encode_image(&img)
        .unwrap();
    out
}

/// True once the peer has closed the connection.
/// Whether the peer closed the connection (FIN, or a reset because our
/// bytes were left unread) within 10 s. A read that times out means the
/// connection is still open: `false`, so an assertion on it can fail.
fn closed_by_peer(s: &mut TcpStream) -> bool {
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let mut b = [0u8; 16];
    match s.read(&mut b) {
        Ok(0) => true,
        Ok(n) => panic!("the peer answered {n} bytes instead of closing"),
        Err(e) => match e.kind() {
            std::io::ErrorKind::ConnectionReset | std::io::ErrorKind::ConnectionAborted => true,
            std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut => false,
            _ => panic!("unexpected read error: {e}"),
        },
    }
}

fn report(edge: &mut Daemon) -> Value {
    assert!(
        edge.terminate(Duration::from_secs(30)).success(),
        "{}",
        edge.log_text()
    );
    edge.events_named("report").pop().expect("report")
}

#[test]
fn edge_survives_every_kind_of_bad_frame() {
    let dir = TempDir::new("bad-input");
    let (mut edge, addr) = start_edge(&dir, &["--deadline-ms", "60000", "--max-payload", "100000"]);

    // One healthy connection stays open throughout.
    let mut good = TcpStream::connect(&addr).unwrap();
    good.write_all(&task(1, jpeg())).unwrap();

    let mut bad_cases: Vec<(&str, Vec<u8>)> = vec![
        ("garbage", b"GET / HTTP/1.1\r\nHost: x\r\n\r\n".to_vec()),
        ("oversized length", {
            let mut f = task(2, vec![0xFF; 10]);
            let at = f.len() - 10 - 8;
            f[at..at + 8].copy_from_slice(&(1u64 << 40).to_le_bytes());
            f.truncate(at + 8);
            f
        }),
        ("unknown version", {
            let mut f = task(3, jpeg());
            f[4] = 0x7F;
            f
        }),
    ];
    // A valid frame first, then garbage: the first task must still count.
    let mut then_garbage = task(4, jpeg());
    then_garbage.extend_from_slice(b"\x00\x01garbage-after-a-good-frame");
    bad_cases.push(("good frame then garbage", then_garbage));

    for (what, bytes) in &bad_cases {
        let mut s = TcpStream::connect(&addr).unwrap();
        s.write_all(bytes).unwrap();
        assert!(
            closed_by_peer(&mut s),
            "{what}: edge kept the connection open"
        );
    }
    // Disconnect mid-frame: send half a frame and vanish.
    {
        let f = task(5, jpeg());
        let mut s = TcpStream::connect(&addr).unwrap();
        s.write_all(&f[..f.len() / 2]).unwrap();
    }
    // A truncated JPEG inside a well-formed frame is a delivered, undecodable task.
    let j = jpeg();
    good.write_all(&task(6, j[..j.len() / 3].to_vec())).unwrap();
    // The healthy connection still works after all of that.
    good.write_all(&task(7, jpeg())).unwrap();
    good.flush().unwrap();
    drop(good);

    // Wait until the edge logged the mid-frame disconnect, then stop it.
    let deadline = Instant::now() + Duration::from_secs(20);
    while !edge.log_text().contains("in the middle of a frame") {
        assert!(
            Instant::now() < deadline,
            "no mid-frame log; log:\n{}",
            edge.log_text()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let log = edge.log_text();
    for needle in [
        "bad magic",
        "exceeds the limit",
        "unsupported protocol version",
        "peer=",
    ] {
        assert!(log.contains(needle), "log lacks {needle:?}:\n{log}");
    }
    let r = report(&mut edge);
    // Tasks 1, 4, 6, 7 were accepted; 6 is undecodable.
    assert_eq!(r["overall"]["delivered"], 4, "{r}");
    assert_eq!(r["overall"]["undecodable"], 1, "{r}");
    // garbage, oversized, version, trailing garbage, mid-frame EOF.
    assert_eq!(r["bad_connections"], 5, "{r}");
}

#[test]
fn relay_drops_a_bad_child_and_keeps_forwarding() {
    let dir = TempDir::new("bad-child");
    let (mut edge, edge_addr) = start_edge(&dir, &["--deadline-ms", "60000"]);
    let fleet = dir.path("fleet.toml");
    std::fs::write(
        &fleet,
        "deadline_ms = 60000\n[edge]\ndata_addr = \"127.0.0.1:1\"\n[[uav]]\nid = 1\ndata_addr = \"127.0.0.1:0\"\nnext_hop = \"edge\"\nrole = \"relay\"\n",
    )
    .unwrap();
    let args: Vec<String> = [
        "--fleet",
        &fleet.display().to_string(),
        "--id",
        "1",
        "--upstream",
        &edge_addr,
    ]
    .map(String::from)
    .to_vec();
    let mut relay = Daemon::start("relay", &bin("a2uav-agent"), &args, &dir.0, &[]);
    let raddr = relay.wait_event("listening", Duration::from_secs(30))["data_addr"]
        .as_str()
        .unwrap()
        .to_owned();

    let mut bad = TcpStream::connect(&raddr).unwrap();
    bad.write_all(b"\xde\xad\xbe\xef not a frame").unwrap();
    assert!(closed_by_peer(&mut bad), "relay kept a garbage connection");
    let mut good = TcpStream::connect(&raddr).unwrap();
    good.write_all(&task(1, jpeg())).unwrap();
    good.write_all(&task(2, jpeg())).unwrap();
    drop(good);

    let deadline = Instant::now() + Duration::from_secs(20);
    while !relay.log_text().contains("child disconnected") {
        assert!(Instant::now() < deadline, "{}", relay.log_text());
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(relay.terminate(Duration::from_secs(20)).success());
    let stats = relay.events_named("stats").pop().unwrap()["stats"].clone();
    assert_eq!(stats["relayed_in"], 2, "{stats}");
    assert_eq!(stats["sent"], 2, "{stats}");
    assert_eq!(stats["bad_child_connections"], 1, "{stats}");
    let r = report(&mut edge);
    assert_eq!(r["overall"]["delivered"], 2, "{r}");
    assert_eq!(r["overall"]["labelled"], 2, "{r}");
}
