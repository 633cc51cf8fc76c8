//! Edge throughput in tasks/s: the full `serve` path (TCP, decode,
//! preprocess, batched ONNX Runtime, accounting) against a bare ort loop on
//! the same model and images (preprocessed once, `session.run` only), for
//! the sample photos as they are (≈ 500×375), scaled to 640×480 and
//! 1920×1080 frames, and 1920×1080 frames as an agent with
//! `encode_shorter_side = 384` or `512` sends them (scaled at the UAV); then the CPU time per task of each stage on one
//! thread, for the previous preprocessing (full decode, `image` triangle
//! resize) and the current one (scaled DCT decode, SIMD crop-resize).
//!
//! `cargo bench -p a2uav-edge --bench edge_throughput`
//!
//! Needs `deploy/setup.sh` and the shared ImageNet sample; stops with what
//! to run when either is missing.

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

/// The first N sample images' file names, sorted.
fn sample() -> Vec<PathBuf> {
    let dir = std::env::var_os("A2UAV_DATASETS")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo().join("../shared/datasets"))
        .join("imagenet-sample");
    let Ok(entries) = std::fs::read_dir(&dir) else {
        eprintln!(
            "edge_throughput: no ImageNet sample at {} (set A2UAV_DATASETS to the folder holding imagenet-sample/)",
            dir.display()
        );
        std::process::exit(2);
    };
    let mut paths: Vec<PathBuf> = entries.map(|e| e.expect("entry").path()).collect();
    paths.sort();
    paths.truncate(N);
    paths
}

/// Those images re-encoded at level 10 (what a UAV would send), at their
/// own size or scaled to `size` (a camera frame), by the agent's encoder,
/// which scales them down to `shorter_side` first when given.
fn jpegs(size: Option<(u32, u32)>, shorter_side: Option<u32>) -> Vec<Vec<u8>> {
    let mut enc = a2uav_agent::encoder::JpegEncoder::new()
        .expect("encoder")
        .with_shorter_side(shorter_side);
    let level = CompressionLevel::new(10).expect("level");
    sample()
        .iter()
        .map(|p| {
            let mut img = image::open(p).expect("image").to_rgb8();
            if let Some((w, h)) = size {
                img = image::imageops::resize(&img, w, h, image::imageops::FilterType::Triangle);
            }
            enc.encode(&img, level).expect("encode")
        })
        .collect()
}

fn model() -> PathBuf {
    repo().join("config/models/efficientnet-lite0.toml")
}

fn load(intra_threads: usize) -> Classifier {
    Classifier::load(&model(), intra_threads).unwrap_or_else(|e| {
        eprintln!("edge_throughput: {e}\n(run deploy/setup.sh, then source ~/.cache/a2uav/env)");
        std::process::exit(2);
    })
}

fn bare_loop(jpegs: &[Vec<u8>], batch: usize) -> f64 {
    let mut clf = load(0);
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

fn serve_path(jpegs: &[Vec<u8>], workers: usize, intra_threads: usize, max_batch: usize) -> f64 {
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
            workers,
            intra_threads,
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

/// Milliseconds per call of `f` over `items`, after one warm-up call.
fn per_item<T>(items: &[T], mut f: impl FnMut(&T)) -> f64 {
    f(&items[0]);
    let start = Instant::now();
    for it in items {
        f(it);
    }
    start.elapsed().as_secs_f64() * 1e3 / items.len() as f64
}

/// CPU time per task of each stage on one thread (ONNX Runtime with one
/// intra-op thread), previous preprocessing against the current one.
fn stages(label: &str, jpegs: &[Vec<u8>]) {
    use a2uav_edge::preprocess::{decode_for_model, decode_jpeg, reference_to_tensor, to_tensor};
    let mut clf = load(1);
    let spec = clf.spec().clone();
    let len = clf.image_len();
    let all = jpegs;
    let jpegs = &jpegs[..64.min(jpegs.len())];
    let mut out = vec![0.0f32; len];
    let full: Vec<_> = jpegs
        .iter()
        .map(|j| decode_jpeg(j).expect("decode"))
        .collect();
    let scaled: Vec<_> = jpegs
        .iter()
        .map(|j| decode_for_model(j, &spec).expect("decode"))
        .collect();
    let decode_full = per_item(jpegs, |j| drop(decode_jpeg(j).expect("decode")));
    let decode_scaled = per_item(jpegs, |j| drop(decode_for_model(j, &spec).expect("decode")));
    let resize_ref = per_item(&full, |i| {
        reference_to_tensor(i, &spec, &mut out).expect("resize")
    });
    let resize_fast = per_item(&scaled, |i| to_tensor(i, &spec, &mut out).expect("resize"));
    let tensors: Vec<Vec<f32>> = scaled
        .iter()
        .map(|i| {
            let mut t = vec![0.0f32; len];
            to_tensor(i, &spec, &mut t).expect("resize");
            t
        })
        .collect();
    let infer = per_item(&tensors, |t| drop(clf.classify_tensors(t).expect("run")));
    // Top-1 of both paths on every image of the set.
    let truths: Vec<u16> = sample()
        .iter()
        .map(|p| {
            let name = p.file_name().and_then(|n| n.to_str()).expect("name");
            let wnid = a2uav_common::planning::labels::wnid_of_file_name(name).expect("wnid");
            clf.labels().class_of(wnid).expect("class")
        })
        .collect();
    let mut correct = |pre: &dyn Fn(&[u8], &mut [f32])| -> usize {
        all.iter()
            .zip(&truths)
            .filter(|(j, truth)| {
                let mut t = vec![0.0f32; len];
                pre(j, &mut t);
                clf.classify_tensors(&t).expect("run")[0].class == **truth
            })
            .count()
    };
    let previous_ok = correct(&|j, t| {
        a2uav_edge::preprocess::reference_jpeg_to_tensor(j, &spec, t).expect("reference")
    });
    let current_ok =
        correct(&|j, t| a2uav_edge::preprocess::jpeg_to_tensor(j, &spec, t).expect("current"));
    let (w, h) = full[0].dimensions();
    let (sw, sh) = scaled[0].dimensions();
    println!(
        "| {label} | previous: full decode ({w}×{h}) + triangle resize | {decode_full:.2} | {resize_ref:.2} | {infer:.2} | {:.2} | {previous_ok}/{} |",
        decode_full + resize_ref + infer,
        all.len()
    );
    println!(
        "| {label} | current: scaled decode ({sw}×{sh}) + SIMD crop-resize | {decode_scaled:.2} | {resize_fast:.2} | {infer:.2} | {:.2} | {current_ok}/{} |",
        decode_scaled + resize_fast + infer,
        all.len()
    );
}

fn main() {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let sets = [
        ("sample photos (≈ 500×375)", jpegs(None, None)),
        ("640×480", jpegs(Some((640, 480)), None)),
        ("1920×1080", jpegs(Some((1920, 1080)), None)),
        (
            "1920×1080, scaled at the UAV to 683×384",
            jpegs(Some((1920, 1080)), Some(384)),
        ),
        (
            "1920×1080, scaled at the UAV to 910×512",
            jpegs(Some((1920, 1080)), Some(512)),
        ),
    ];
    println!("EfficientNet-Lite0, {N} ImageNet images at level 10 per frame size, {cores} cores");
    println!();
    println!("| frames | path | workers × ORT threads | batch | tasks/s |");
    println!("|---|---|---|---|---|");
    for (label, jpegs) in &sets {
        for b in [1, 8] {
            println!(
                "| {label} | bare ort loop (session.run on ready tensors) | 1 × all | {b} | {:.1} |",
                bare_loop(jpegs, b)
            );
        }
        for (workers, threads) in [(1, 0), (cores, 1)] {
            let t = if threads == 0 {
                "all".to_string()
            } else {
                threads.to_string()
            };
            for b in [1, 8] {
                println!(
                    "| {label} | a2uav-edge serve (TCP + decode + preprocess + ort + report) | {workers} × {t} | {b} | {:.1} |",
                    serve_path(jpegs, workers, threads, b)
                );
            }
        }
    }
    println!();
    println!("CPU time per task on one thread (ms; ONNX Runtime with 1 intra-op thread, batch 1):");
    println!();
    println!(
        "| frames | preprocessing | decode | resize + crop + normalise | inference | total | top-1 |"
    );
    println!("|---|---|---|---|---|---|---|");
    for (label, jpegs) in &sets {
        stages(label, jpegs);
    }
}
