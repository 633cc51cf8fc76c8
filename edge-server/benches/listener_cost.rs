//! What the `--http` listener (Prometheus `/metrics` and the live
//! dashboard) costs a loaded edge, measured as the edge process's own CPU
//! time per task, with and without it.
//!
//! `cargo bench -p a2uav-edge --bench listener_cost [-- PAIRS]` (default 6
//! pairs). Each run starts the real `a2uav-edge serve` binary (2 workers ×
//! 1 ONNX Runtime thread, the configuration for camera frames on 2 cores)
//! and offers it 96 tasks/s, four UAVs at 24 fps, for 20 s: 640×480
//! frames of the ImageNet sample at level 10. The listener's run adds
//! `--http`, a scrape of `/metrics` every second (Prometheus's default is
//! 15 s, `deploy/prometheus/prometheus.yml` uses 5 s) and one dashboard
//! page's event stream read for the whole run. CPU time is the edge's
//! `utime + stime` (`/proc/PID/stat`) from the first task sent to the last
//! one classified. The two runs of a pair alternate their order, and the
//! result is the paired difference with its 95 % t interval.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use a2uav_common::CompressionLevel;
use a2uav_common::clock::now_us;
use a2uav_common::wire::uav_to_edge::{Task, TaskHeader, encode};

const RATE: f64 = 96.0;
const SECONDS: f64 = 20.0;
const UAVS: u32 = 4;
const IMAGES: usize = 128;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// 640×480 frames of the first sample images, at level 10 (quality 91).
fn frames() -> Vec<Vec<u8>> {
    let dir = std::env::var_os("A2UAV_DATASETS")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo().join("../shared/datasets"))
        .join("imagenet-sample");
    let Ok(entries) = std::fs::read_dir(&dir) else {
        eprintln!(
            "listener_cost: no ImageNet sample at {} (set A2UAV_DATASETS to the folder holding imagenet-sample/)",
            dir.display()
        );
        std::process::exit(2);
    };
    let mut paths: Vec<PathBuf> = entries.map(|e| e.expect("entry").path()).collect();
    paths.sort();
    paths.truncate(IMAGES);
    paths
        .iter()
        .map(|p| {
            let img = image::open(p).expect("image").to_rgb8();
            let img =
                image::imageops::resize(&img, 640, 480, image::imageops::FilterType::Triangle);
            turbojpeg::compress_image(&img, 91, turbojpeg::Subsamp::Sub2x2)
                .expect("encode")
                .to_vec()
        })
        .collect()
}

fn free_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").expect("probe");
    l.local_addr().expect("addr").port()
}

/// CPU seconds (`utime + stime`) of a `/proc/.../stat` line.
fn stat_cpu_s(stat: &str) -> f64 {
    // Fields after the command name, which is in parentheses.
    let rest = &stat[stat.rfind(')').expect("stat format") + 2..];
    let f: Vec<&str> = rest.split(' ').collect();
    // utime and stime are fields 14 and 15 of the whole line.
    let ticks: f64 = f[11].parse::<f64>().expect("utime") + f[12].parse::<f64>().expect("stime");
    // Linux reports USER_HZ = 100 to user space on every architecture.
    ticks / 100.0
}

/// The edge process's CPU time so far, seconds: all threads, and the
/// threads by role (ONNX Runtime sessions `infer-N`, the `preprocess`
/// stages, the tokio runtime that runs the network and the listener).
fn cpu_s(pid: u32) -> (f64, [f64; 3]) {
    let total = stat_cpu_s(&std::fs::read_to_string(format!("/proc/{pid}/stat")).expect("stat"));
    let mut by = [0.0; 3];
    for t in std::fs::read_dir(format!("/proc/{pid}/task")).expect("tasks") {
        let t = t.expect("task").path();
        let (Ok(comm), Ok(stat)) = (
            std::fs::read_to_string(t.join("comm")),
            std::fs::read_to_string(t.join("stat")),
        ) else {
            continue;
        };
        let i = match comm.trim() {
            c if c.starts_with("infer-") => 0,
            "preprocess" => 1,
            _ => 2,
        };
        by[i] += stat_cpu_s(&stat);
    }
    (total, by)
}

struct Run {
    cpu_ms_per_task: f64,
    /// The same, by thread role: inference, preprocessing, the rest
    /// (network, listener, report).
    by_ms_per_task: [f64; 3],
    delivered: u64,
    expired: u64,
    completion_p99_ms: f64,
    scrapes: u64,
    stream_bytes: u64,
}

fn signal(edge: &Child, sig: &str) {
    let ok = Command::new("kill")
        .args([sig, &edge.id().to_string()])
        .status()
        .expect("kill");
    assert!(ok.success());
}

/// The edge's report, asked for by SIGUSR1.
fn report(edge: &Child, file: &Path) -> serde_json::Value {
    let before = std::fs::metadata(file).and_then(|m| m.modified()).ok();
    signal(edge, "-USR1");
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let now = std::fs::metadata(file).and_then(|m| m.modified()).ok();
        if now.is_some() && now != before {
            if let Ok(v) = std::fs::read_to_string(file)
                .map_err(|e| e.to_string())
                .and_then(|t| {
                    serde_json::from_str::<serde_json::Value>(&t).map_err(|e| e.to_string())
                })
            {
                return v;
            }
        }
        assert!(Instant::now() < deadline, "no report from the edge");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn run(frames: &[Vec<u8>], listener: bool, dir: &Path) -> Run {
    let port = free_port();
    let http = format!("127.0.0.1:{}", free_port());
    let report_file = dir.join(format!("report-{port}.json"));
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_a2uav-edge"));
    cmd.arg("serve")
        .args(["--listen", &format!("127.0.0.1:{port}")])
        .arg("--model")
        .arg(repo().join("config/models/efficientnet-lite0.toml"))
        .args(["--workers", "2", "--intra-threads", "1", "--queue", "512"])
        .args(["--deadline-ms", "500"])
        .arg("--report")
        .arg(&report_file)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::null());
    if listener {
        cmd.args(["--http", &http]);
    }
    let mut edge = cmd.spawn().expect("start a2uav-edge");
    // Ready once it says it listens (after the model is loaded).
    let mut lines = BufReader::new(edge.stdout.take().expect("stdout")).lines();
    for line in lines.by_ref() {
        if line.expect("stdout").contains("\"event\":\"listening\"") {
            break;
        }
    }
    std::thread::spawn(move || for _ in lines {});

    let stop = Arc::new(AtomicBool::new(false));
    let mut observers = Vec::new();
    if listener {
        // One dashboard page: its event stream, read for the whole run.
        let (stop1, at) = (stop.clone(), http.clone());
        observers.push(std::thread::spawn(move || {
            let mut s = TcpStream::connect(&at).expect("events");
            s.set_read_timeout(Some(Duration::from_millis(200))).ok();
            s.write_all(b"GET /api/events HTTP/1.1\r\nHost: x\r\n\r\n")
                .expect("events");
            let (mut buf, mut n) = (vec![0u8; 64 * 1024], 0u64);
            let mut head = Vec::new();
            while !head.windows(4).any(|w| w == b"\r\n\r\n") {
                let k = s.read(&mut buf).expect("events: no answer");
                assert!(k > 0, "events: closed");
                head.extend_from_slice(&buf[..k]);
            }
            assert!(head.starts_with(b"HTTP/1.1 200"), "events refused");
            while !stop1.load(Ordering::Relaxed) {
                if let Ok(k) = s.read(&mut buf) {
                    assert!(k > 0, "the event stream ended");
                    n += k as u64;
                }
            }
            n
        }));
        // Prometheus, once a second.
        let (stop2, at) = (stop.clone(), http.clone());
        observers.push(std::thread::spawn(move || {
            let mut scrapes = 0u64;
            while !stop2.load(Ordering::Relaxed) {
                let mut s = TcpStream::connect(&at).expect("scrape");
                s.write_all(b"GET /metrics HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
                    .expect("scrape");
                let mut page = Vec::new();
                s.read_to_end(&mut page).expect("scrape");
                assert!(page.starts_with(b"HTTP/1.1 200"), "scrape refused");
                scrapes += 1;
                std::thread::sleep(Duration::from_secs(1));
            }
            scrapes
        }));
    }

    let mut up = TcpStream::connect(format!("127.0.0.1:{port}")).expect("connect");
    up.set_nodelay(true).ok();
    let n = (RATE * SECONDS) as u64;
    let start = Instant::now();
    let cpu0 = cpu_s(edge.id());
    for i in 0..n {
        let due = start + Duration::from_secs_f64(i as f64 / RATE);
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        let uav = (i % u64::from(UAVS)) as u32 + 1;
        let frame = encode(&Task {
            header: TaskHeader {
                task_id: i / u64::from(UAVS),
                origin_uav: uav,
                target_id: uav,
                level: CompressionLevel::new(10).expect("level"),
                created_us: now_us(),
                scenario: "all".into(),
                ground_truth: None,
            },
            payload: frames[i as usize % frames.len()].clone(),
        });
        up.write_all(&frame).expect("send");
    }
    drop(up);
    // Until the last task is classified (a lost one fails the run).
    let deadline = Instant::now() + Duration::from_secs(60);
    let r = loop {
        let r = report(&edge, &report_file);
        if r["overall"]["delivered"].as_u64() == Some(n) {
            break r;
        }
        assert!(
            Instant::now() < deadline,
            "only {} of {n} tasks classified",
            r["overall"]["delivered"]
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    let cpu1 = cpu_s(edge.id());
    let cpu = cpu1.0 - cpu0.0;
    let by = [0, 1, 2].map(|i| 1e3 * (cpu1.1[i] - cpu0.1[i]) / n as f64);
    stop.store(true, Ordering::Relaxed);
    let counts: Vec<u64> = observers
        .into_iter()
        .map(|h| h.join().expect("observer"))
        .collect();
    signal(&edge, "-TERM");
    assert!(edge.wait().expect("wait").success(), "the edge failed");
    Run {
        cpu_ms_per_task: 1e3 * cpu / n as f64,
        by_ms_per_task: by,
        delivered: r["overall"]["delivered"].as_u64().unwrap_or(0),
        expired: r["overall"]["expired"].as_u64().unwrap_or(0),
        completion_p99_ms: r["completion_latency"]["p99_ms"]
            .as_f64()
            .unwrap_or(f64::NAN),
        stream_bytes: counts.first().copied().unwrap_or(0),
        scrapes: counts.get(1).copied().unwrap_or(0),
    }
}

/// Two-sided 95 % Student t quantile for `df` degrees of freedom.
fn t95(df: usize) -> f64 {
    const T: [f64; 20] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
        2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086,
    ];
    // Above 20 degrees of freedom 2.086 overstates the interval slightly.
    T.get(df.saturating_sub(1)).copied().unwrap_or(2.086)
}

/// Prints the mean paired difference with its 95 % t interval, also as a
/// share of the mean CPU per task without the listener (`base`).
fn paired(what: &str, diffs: &[f64], base: &[f64]) {
    let n = diffs.len() as f64;
    let mean = diffs.iter().sum::<f64>() / n;
    let sd = (diffs.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    let half = t95(diffs.len() - 1) * sd / n.sqrt();
    let b = base.iter().sum::<f64>() / n;
    println!(
        "{what}: with − without {mean:+.4} ± {half:.4} CPU ms/task = {:+.2} % ± {:.2} % of the edge's {b:.3} ms/task (95 % t interval, n = {})",
        100.0 * mean / b,
        100.0 * half / b,
        diffs.len()
    );
}

fn main() {
    let pairs: usize = std::env::args()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(6);
    assert!(pairs >= 2, "at least 2 pairs");
    let model = repo().join("config/models/efficientnet-lite0.toml");
    if !model.exists() || std::env::var_os("ORT_DYLIB_PATH").is_none() {
        eprintln!(
            "listener_cost: needs the model and ONNX Runtime: run deploy/setup.sh, then `source ~/.cache/a2uav/env`"
        );
        std::process::exit(2);
    }
    let frames = frames();
    let dir = std::env::temp_dir().join(format!("a2uav-listener-cost-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    println!(
        "{pairs} pairs; {RATE} tasks/s ({UAVS} UAVs) for {SECONDS} s of 640×480 frames; 2 workers × 1 thread"
    );
    println!(
        "| pair | without: CPU ms/task | with --http: CPU ms/task | difference | expired (without, with) | p99 completion ms (without, with) | scrapes | stream kB |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    let mut diffs = Vec::new();
    let mut base = Vec::new();
    let mut rest_diffs = Vec::new();
    let mut roles = Vec::new();
    for p in 0..pairs {
        // Alternate which run goes first.
        let (off, on) = if p % 2 == 0 {
            let off = run(&frames, false, &dir);
            (off, run(&frames, true, &dir))
        } else {
            let on = run(&frames, true, &dir);
            (run(&frames, false, &dir), on)
        };
        assert_eq!(off.delivered, on.delivered);
        let d = on.cpu_ms_per_task - off.cpu_ms_per_task;
        println!(
            "| {} | {:.3} | {:.3} | {:+.3} ({:+.2} %) | {}, {} | {:.1}, {:.1} | {} | {} |",
            p + 1,
            off.cpu_ms_per_task,
            on.cpu_ms_per_task,
            d,
            100.0 * d / off.cpu_ms_per_task,
            off.expired,
            on.expired,
            off.completion_p99_ms,
            on.completion_p99_ms,
            on.scrapes,
            on.stream_bytes / 1024
        );
        diffs.push(d);
        base.push(off.cpu_ms_per_task);
        rest_diffs.push(on.by_ms_per_task[2] - off.by_ms_per_task[2]);
        roles.push((off.by_ms_per_task, on.by_ms_per_task));
    }
    println!();
    println!(
        "| pair | inference ms/task (without, with) | preprocess | network + listener + report |"
    );
    println!("|---|---|---|---|");
    for (p, (off, on)) in roles.iter().enumerate() {
        println!(
            "| {} | {:.3}, {:.3} | {:.3}, {:.3} | {:.3}, {:.3} |",
            p + 1,
            off[0],
            on[0],
            off[1],
            on[1],
            off[2],
            on[2]
        );
    }
    println!();
    paired("all threads", &diffs, &base);
    paired("network, listener and report threads", &rest_diffs, &base);

    let _ = std::fs::remove_dir_all(&dir);
}
