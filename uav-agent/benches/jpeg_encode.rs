//! JPEG encode time per frame: libjpeg-turbo (what the agent uses) vs the
//! pure-Rust `image` encoder, at 640×480 and 224×224, levels 1/50/100.
//!
//! `cargo bench -p a2uav-agent --bench jpeg_encode`
//!
//! Frames are a real ImageNet photo from `$A2UAV_DATASETS/imagenet-sample`
//! (default `../shared/datasets`) resized to each size. Without the
//! dataset the bench stops and says where it looked (a synthetic test
//! pattern compresses far better than a photo, so its timings would not be
//! the ones the docs describe).

use std::path::PathBuf;

use a2uav_agent::encoder::{JpegEncoder, encode_with_image_crate};
use a2uav_common::CompressionLevel;
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use image::RgbImage;

fn frame(w: u32, h: u32) -> RgbImage {
    let dir = std::env::var_os("A2UAV_DATASETS")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/datasets"))
        .join("imagenet-sample");
    // The first photo in name order, so every run encodes the same one.
    let mut photos: Vec<PathBuf> = std::fs::read_dir(&dir)
        .map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    photos.sort();
    let photo = photos.first().and_then(|p| image::open(p).ok());
    match photo {
        Some(p) => {
            image::imageops::resize(&p.to_rgb8(), w, h, image::imageops::FilterType::Triangle)
        }
        None => {
            eprintln!(
                "jpeg_encode: no readable image in {}.\n\
                 This bench encodes a real photo. Point A2UAV_DATASETS at the folder holding \
                 imagenet-sample/ (see the README's setup).",
                dir.display()
            );
            std::process::exit(2);
        }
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
