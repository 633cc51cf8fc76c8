//! Edge throughput in tasks/s: the full `serve` path (TCP, decode,
//! preprocess, batched ONNX Runtime, accounting) against a bare ort loop on
//! the same model and images (preprocessed once, `session.run` only).
//!
//! `cargo bench -p a2uav-edge --bench edge_throughput`
//!
//! Needs `deploy/setup.sh` and the shared ImageNet sample.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use a2uav_common::CompressionLevel;
use a2uav_common::clock::now_us;
use a2uav_common::planning::deadline::DeadlineMode;
use a2uav_common::wire::uav_to_edge::{Limits, Task, TaskHeader, encode};
use a2uav_edge::classifier::Classifier;
use a2uav_edge::config::ServeConfig;
use tokio::io::AsyncWriteExt;

const N: usize = 256;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The first N sample images re-encoded at level 10 (what a UAV would send).
fn jpegs() -> Vec<Vec<u8>> {
    let dir = std::env::var_os("A2UAV_DATASETS")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo().join("../shared/datasets"))
        .join("imagenet-sample");
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)
        .expect("dataset")
        .map(|e| e.expect("entry").path())
        .collect();
    paths.sort();
    paths
        .iter()
        .take(N)
        .map(|p| {
            let img = image::open(p).expect("image").to_rgb8();
            turbojpeg::compress_image(&img, 91, turbojpeg::Subsamp::Sub2x2)
                .expect("encode")
                .to_vec()
        })
        .collect()
}

fn model() -> PathBuf {
    repo().join("config/models/efficientnet-lite0.toml")
}

fn bare_loop(jpegs: &[Vec<u8>], batch: usize) -> f64 {
    let mut clf = Classifier::load(&model(), 0).expect("model");
    let len = clf.image_len();
    let mut tensors = vec![0.0f32; jpegs.len() * len];
    for (j, out) in jpegs.iter().zip(tensors.chunks_exact_mut(len)) {
        clf.preprocess(j, out).expect("preprocess");
    }
    clf.classify_tensors(&tensors[..batch * len])
        .expect("warm-up");
    let start = Instant::now();
    for chunk in tensors.chunks(batch * len) {
        clf.classify_tensors(chunk).expect("run");
    }
    jpegs.len() as f64 / start.elapsed().as_secs_f64()
}

fn serve_path(jpegs: &[Vec<u8>], max_batch: usize) -> f64 {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime");
    rt.block_on(async {
        let probe = std::net::TcpListener::bind("127.0.0.1:0").expect("probe");
        let addr = probe.local_addr().expect("addr").to_string();
        drop(probe);
        let cfg = ServeConfig {
            listen: addr.clone(),
            model: model(),
            deadline_us: 60_000_000,
            deadline_mode: DeadlineMode::Arrival,
            workers: 1,
            intra_threads: 0,
            max_batch,
            queue: 512,
            limits: Limits::default(),
            report: None,
            record: None,
            drain: Duration::from_secs(5),
            tls: None,
            tcp_tls: None,
            fleet_tree: None,
            http: None,
            http_token: None,
        };
        let (done_tx, done_rx) = tokio::sync::oneshot::channel::<()>();
        let (_req_tx, req_rx) = tokio::sync::mpsc::channel(1);
        let server = tokio::spawn(a2uav_edge::serve::run(
            cfg,
            Default::default(),
            async {
                done_rx.await.ok();
            },
            req_rx,
        ));
        let mut stream = loop {
            match tokio::net::TcpStream::connect(&addr).await {
                Ok(s) => break s,
                Err(_) => tokio::time::sleep(Duration::from_millis(20)).await,
            }
        };
        let frames: Vec<Vec<u8>> = jpegs
            .iter()
            .enumerate()
            .map(|(i, j)| {
                encode(&Task {
                    header: TaskHeader {
                        task_id: i as u64,
                        origin_uav: 1,
                        target_id: 1,
                        level: CompressionLevel::new(10).expect("level"),
                        created_us: now_us(),
                        scenario: "all".into(),
                        ground_truth: None,
                    },
                    payload: j.clone(),
                })
            })
            .collect();
        let start = Instant::now();
        for f in &frames {
            stream.write_all(f).await.expect("send");
        }
        drop(stream);
        let _ = done_tx.send(());
        let report = server.await.expect("join").expect("serve");
        assert_eq!(report.overall.delivered as usize, jpegs.len());
        jpegs.len() as f64 / start.elapsed().as_secs_f64()
    })
}

fn main() {
    let jpegs = jpegs();
    println!(
        "EfficientNet-Lite0, {} ImageNet images at level 10, 1 worker, all cores",
        jpegs.len()
    );
    println!("| path | batch | tasks/s |");
    println!("|---|---|---|");
    for b in [1, 8] {
        println!(
            "| bare ort loop (session.run on ready tensors) | {b} | {:.1} |",
            bare_loop(&jpegs, b)
        );
    }
    for b in [1, 8] {
        println!(
            "| a2uav-edge serve (TCP + decode + preprocess + ort + report) | {b} | {:.1} |",
            serve_path(&jpegs, b)
        );
    }
}
