//! JPEG encode time per frame: libjpeg-turbo (what the agent uses) vs the
//! pure-Rust `image` encoder, at 640×480 and 224×224, levels 1/50/100.
//!
//! `cargo bench -p a2uav-agent --bench jpeg_encode`
//!
//! Frames are a real ImageNet photo from `$A2UAV_DATASETS/imagenet-sample`
//! (default `../shared/datasets`) resized to each size, or the synthetic
//! test pattern if the dataset is absent.

use std::path::PathBuf;

use a2uav_agent::encoder::{JpegEncoder, encode_with_image_crate};
use a2uav_agent::source::{FrameSource, TestPattern};
use a2uav_common::CompressionLevel;
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use image::RgbImage;

fn frame(w: u32, h: u32) -> RgbImage {
    let dir = std::env::var_os("A2UAV_DATASETS")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/datasets"))
        .join("imagenet-sample");
    let photo = std::fs::read_dir(&dir)
        .ok()
        .and_then(|mut d| d.find_map(|e| e.ok()))
        .and_then(|e| image::open(e.path()).ok());
    match photo {
        Some(p) => {
            image::imageops::resize(&p.to_rgb8(), w, h, image::imageops::FilterType::Triangle)
        }
        None => TestPattern::new(w, h).next_frame().image.clone(),
    }
}

fn bench(c: &mut Criterion) {
    let mut turbo = JpegEncoder::new().expect("libjpeg-turbo");
    for (w, h) in [(640, 480), (224, 224)] {
        let img = frame(w, h);
        let mut g = c.benchmark_group(format!("jpeg_encode_{w}x{h}"));
        for level in [1u32, 50, 100] {
            let l = CompressionLevel::new(level).expect("level");
            g.bench_with_input(BenchmarkId::new("libjpeg-turbo", level), &l, |b, l| {
                b.iter(|| turbo.encode(&img, *l).expect("encode"));
            });
            g.bench_with_input(BenchmarkId::new("image-crate", level), &l, |b, l| {
                b.iter(|| encode_with_image_crate(&img, *l).expect("encode"));
            });
        }
        g.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
