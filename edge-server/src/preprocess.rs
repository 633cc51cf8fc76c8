//! JPEG bytes → the network's input tensor. One function, [`jpeg_to_tensor`],
//! serves both the edge's inference path (`serve`) and A²-TA (`analyze`), so
//! the Q table is measured on exactly the pixels the edge later classifies.
//!
//! The pipeline, and why each step is the way it is:
//!
//! 1. **Decode at the scale the model needs** ([`decode_for_model`]).
//!    libjpeg-turbo can decode straight to m/8 of the size (m = 1..8) by
//!    running a smaller inverse DCT per block, so a 1920×1080 frame that
//!    has to cover a shorter side of 256 is decoded at 4/8, a quarter of
//!    its pixels, instead of being decoded in full and then shrunk. We take
//!    the smallest m of 1, 2, 4, 8 ([`DCT_SCALES`]: the others are slower
//!    than a full decode, measured) whose shorter side still covers 1.5 ×
//!    `resize_shorter` ([`DCT_MARGIN`], measured): the antialiased resize
//!    after it then always shrinks by at least 1.5×, which is what keeps
//!    top-1 where it was. Memory follows: a hostile header of
//!    16 384 × 16 384 decodes at 1/8.
//! 2. **Resize the shorter side to `resize_shorter` and centre-crop
//!    `input_size`** in one pass ([`to_tensor`]): `fast_image_resize`'s
//!    SIMD convolution with the bilinear filter (Pillow's antialiased
//!    bilinear, the reference the model's accuracy was measured with),
//!    computing only the crop's pixels.
//! 3. **Normalise** `(x − mean) / std` per channel into CHW floats.
//!
//! The previous pipeline (full decode, then the `image` crate's triangle
//! filter over the whole image, then the crop) stays as
//! [`reference_jpeg_to_tensor`]: `tests/model_accuracy.rs` checks the two
//! against each other on the 800 sample images (top-1 within 0.5 points)
//! and `benches/edge_throughput.rs` times both. Measured figures are in
//! docs/benchmarks.md.
//!
//! Pure: bytes in, floats out.

use fast_image_resize::images::{Image, ImageRef};
use fast_image_resize::{FilterType, PixelType, ResizeAlg, ResizeOptions, Resizer};
use image::{RgbImage, imageops};
use thiserror::Error;

use crate::model::ModelSpec;

#[derive(Debug, Error)]
pub enum PreprocessError {
    #[error("JPEG decode failed: {0}")]
    Decode(String),
    #[error("image of {width}x{height} is too small or too large to classify")]
    BadSize { width: u32, height: u32 },
    #[error("resize failed: {0}")]
    Resize(String),
}

/// Names this preprocessing in caches of its results (A²-TA's per-image
/// cache): change it whenever the pixels fed to the model change.
pub const PREPROCESSING: &str = "dct-scaled decode + fast_image_resize bilinear crop v1";

/// Largest width or height accepted, in the JPEG's header.
pub const MAX_SIDE: u32 = 16_384;

/// Size of a `dim`-pixel side decoded at m/8 (libjpeg-turbo's `TJSCALED`).
fn scaled(dim: u32, m: u32) -> u32 {
    (dim * m).div_ceil(8)
}

/// The scales m/8 the decoder may use: those libjpeg-turbo has fast
/// reduced inverse DCTs for (1/8, 1/4, 1/2) and full size. The others are
/// slower than a full decode: measured (`edge_throughput` bench, 2 cores)
/// a 640×480 frame took 2.73 ms at 7/8 against 1.29 ms in full, and a
/// 1920×1080 frame 6.72 ms at 3/8 against 6.84 ms in full.
pub const DCT_SCALES: [u32; 4] = [1, 2, 4, 8];

/// The smallest DCT scale m/8 of [`DCT_SCALES`] at which a `width` ×
/// `height` JPEG's shorter side is still at least `need` pixels; 8 (full
/// size) when even that is smaller.
pub fn dct_scale(width: u32, height: u32, need: u32) -> u32 {
    let short = width.min(height);
    DCT_SCALES
        .into_iter()
        .find(|&m| scaled(short, m) >= need)
        .unwrap_or(8)
}

fn check_size(width: u32, height: u32) -> Result<(), PreprocessError> {
    if width == 0 || height == 0 || width > MAX_SIDE || height > MAX_SIDE {
        return Err(PreprocessError::BadSize { width, height });
    }
    Ok(())
}

/// Decodes a JPEG into 8-bit RGB at the smallest DCT scale whose shorter
/// side still covers `need` pixels (see [`dct_scale`]). The header's size is
/// checked before any pixel buffer is allocated.
pub fn decode_scaled(bytes: &[u8], need: u32) -> Result<RgbImage, PreprocessError> {
    let err = |e: turbojpeg::Error| PreprocessError::Decode(e.to_string());
    let mut d = turbojpeg::Decompressor::new().map_err(err)?;
    let header = d.read_header(bytes).map_err(err)?;
    let side = |v: usize| u32::try_from(v).unwrap_or(u32::MAX);
    let (w, h) = (side(header.width), side(header.height));
    check_size(w, h)?;
    let m = dct_scale(w, h, need);
    let (sw, sh) = (scaled(w, m), scaled(h, m));
    let (swu, shu) = (sw as usize, sh as usize);
    let mut pixels = vec![0u8; 3 * swu * shu];
    // TurboJPEG 2.x picks the largest scaling factor whose output fits the
    // given width and height; m/8 is one of its factors, so this is m/8.
    d.decompress(
        bytes,
        turbojpeg::Image {
            pixels: pixels.as_mut_slice(),
            width: swu,
            pitch: 3 * swu,
            height: shu,
            format: turbojpeg::PixelFormat::RGB,
        },
    )
    .map_err(err)?;
    RgbImage::from_raw(sw, sh, pixels)
        .ok_or_else(|| PreprocessError::Decode("decoded buffer of the wrong size".into()))
}

/// How far above `resize_shorter` the decoded shorter side must stay: the
/// DCT scale only takes a JPEG down to 1.5× what the resize needs, and the
/// antialiased resize does the rest. Measured on the 800 sample images
/// (EfficientNet-Lite0, correct of 800; full decode 709): the shorter side
/// covering 256 → 704, 288 → 704, 320 → 706, 352 → 709, 384 → 709,
/// 512 → 709 (those runs allowed every m/8; 95 of the 800 were scaled).
/// Scaling all the way down in the DCT lost 0.6 points; from 1.375× on,
/// nothing. A 1920×1080 frame decodes at 4/8 (960×540, a quarter of its
/// pixels).
pub const DCT_MARGIN: f64 = 1.5;

/// [`decode_scaled`] at the scale `spec`'s resize needs, with [`DCT_MARGIN`].
pub fn decode_for_model(bytes: &[u8], spec: &ModelSpec) -> Result<RgbImage, PreprocessError> {
    decode_scaled(
        bytes,
        (f64::from(spec.resize_shorter) * DCT_MARGIN).ceil() as u32,
    )
}

/// Decodes a JPEG into 8-bit RGB at full size (A²-TA's source images, which
/// it re-encodes at every level, and the reference pipeline). The header's
/// size is checked before the pixels are allocated.
pub fn decode_jpeg(bytes: &[u8]) -> Result<RgbImage, PreprocessError> {
    decode_scaled(bytes, u32::MAX)
}

/// The resized size of a `w` × `h` image whose shorter side becomes
/// `spec.resize_shorter` (never below the crop), and the crop's top-left.
fn geometry(w: u32, h: u32, spec: &ModelSpec) -> (u32, u32, u32, u32) {
    let s = spec.input_size;
    let scale = f64::from(spec.resize_shorter) / f64::from(w.min(h));
    let nw = ((f64::from(w) * scale).round() as u32).max(s);
    let nh = ((f64::from(h) * scale).round() as u32).max(s);
    (nw, nh, (nw - s) / 2, (nh - s) / 2)
}

/// Writes `(x − mean) / std` of interleaved RGB `pixels` (S·S of them) into
/// `out` as CHW.
fn normalise(pixels: &[u8], spec: &ModelSpec, out: &mut [f32]) {
    let plane = spec.tensor_len() / 3;
    debug_assert_eq!(out.len(), spec.tensor_len());
    let inv = spec.std.map(|s| 1.0 / s);
    let (r, rest) = out.split_at_mut(plane);
    let (g, b) = rest.split_at_mut(plane);
    for (i, p) in pixels.chunks_exact(3).take(plane).enumerate() {
        r[i] = (f32::from(p[0]) - spec.mean[0]) * inv[0];
        g[i] = (f32::from(p[1]) - spec.mean[1]) * inv[1];
        b[i] = (f32::from(p[2]) - spec.mean[2]) * inv[2];
    }
}

/// Resize + centre crop + normalise `img` into `out` (length 3·S·S, CHW):
/// one SIMD bilinear pass that computes only the crop's pixels.
pub fn to_tensor(img: &RgbImage, spec: &ModelSpec, out: &mut [f32]) -> Result<(), PreprocessError> {
    let (w, h) = img.dimensions();
    check_size(w, h)?;
    let s = spec.input_size;
    let (nw, nh, left, top) = geometry(w, h, spec);
    let (sx, sy) = (f64::from(nw) / f64::from(w), f64::from(nh) / f64::from(h));
    let (x0, y0) = (f64::from(left) / sx, f64::from(top) / sy);
    // Clamped: when the crop spans a whole side, s / sx can come out a
    // rounding error past the image, which the resizer refuses.
    let crop_w = (f64::from(s) / sx).min(f64::from(w) - x0);
    let crop_h = (f64::from(s) / sy).min(f64::from(h) - y0);
    let src = ImageRef::new(w, h, img.as_raw(), PixelType::U8x3)
        .map_err(|e| PreprocessError::Resize(e.to_string()))?;
    let mut dst = Image::new(s, s, PixelType::U8x3);
    let options = ResizeOptions::new()
        .resize_alg(ResizeAlg::Convolution(FilterType::Bilinear))
        .crop(x0, y0, crop_w, crop_h);
    Resizer::new()
        .resize(&src, &mut dst, &options)
        .map_err(|e| PreprocessError::Resize(e.to_string()))?;
    normalise(dst.buffer(), spec, out);
    Ok(())
}

/// Decodes and preprocesses one JPEG into `out`: the one preprocessing
/// function of `serve` and `analyze`.
pub fn jpeg_to_tensor(
    bytes: &[u8],
    spec: &ModelSpec,
    out: &mut [f32],
) -> Result<(), PreprocessError> {
    to_tensor(&decode_for_model(bytes, spec)?, spec, out)
}

/// The previous pipeline, kept to measure [`jpeg_to_tensor`] against: full
/// decode, the `image` crate's triangle filter over the whole image, crop.
pub fn reference_jpeg_to_tensor(
    bytes: &[u8],
    spec: &ModelSpec,
    out: &mut [f32],
) -> Result<(), PreprocessError> {
    reference_to_tensor(&decode_jpeg(bytes)?, spec, out)
}

/// The resize and crop of [`reference_jpeg_to_tensor`].
pub fn reference_to_tensor(
    img: &RgbImage,
    spec: &ModelSpec,
    out: &mut [f32],
) -> Result<(), PreprocessError> {
    let (w, h) = img.dimensions();
    check_size(w, h)?;
    let s = spec.input_size;
    let (nw, nh, left, top) = geometry(w, h, spec);
    let resized = imageops::resize(img, nw, nh, imageops::FilterType::Triangle);
    let crop = imageops::crop_imm(&resized, left, top, s, s).to_image();
    normalise(crop.as_raw(), spec, out);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn spec(input_size: u32, resize_shorter: u32) -> ModelSpec {
        ModelSpec {
            name: "t".into(),
            onnx: PathBuf::from("m.onnx"),
            labels: PathBuf::from("l.tsv"),
            input: "input".into(),
            output: "logits".into(),
            input_size,
            resize_shorter,
            mean: [127.0; 3],
            std: [128.0; 3],
            execution_providers: vec![crate::model::Provider::Cpu],
        }
    }

    /// A smooth colour field, so that scaled decoding and resizing keep it.
    fn gradient(w: u32, h: u32) -> RgbImage {
        RgbImage::from_fn(w, h, |x, y| {
            image::Rgb([
                (x * 255 / w.max(1)) as u8,
                (y * 255 / h.max(1)) as u8,
                ((x + y) * 127 / (w + h).max(1)) as u8,
            ])
        })
    }

    fn jpeg(img: &RgbImage) -> Vec<u8> {
        turbojpeg::compress_image(img, 95, turbojpeg::Subsamp::Sub2x2)
            .unwrap()
            .to_vec()
    }

    #[test]
    fn normalises_into_chw() {
        let mut img = RgbImage::from_pixel(8, 4, image::Rgb([255, 127, 0]));
        img.put_pixel(0, 0, image::Rgb([0, 0, 0]));
        for f in [to_tensor, reference_to_tensor] {
            let mut out = vec![0.0; 3 * 16];
            f(&img, &spec(4, 4), &mut out).unwrap();
            // Centre crop of an 8x4 image at shorter side 4: columns 2..6, all uniform.
            assert!((out[0] - 1.0).abs() < 1e-6, "R plane first: {}", out[0]);
            assert!(out[16].abs() < 1e-6, "G plane second: {}", out[16]);
            assert!(
                (out[32] + 127.0 / 128.0).abs() < 1e-6,
                "B plane third: {}",
                out[32]
            );
        }
    }

    #[test]
    fn a_crop_spanning_the_whole_side_is_not_refused() {
        // resize_shorter == input_size: 720x405 → 398x224, the crop spans
        // the whole height, where 224 / (224 / 405) is a hair over 405.
        let img = gradient(720, 405);
        let mut out = vec![0.0; 3 * 224 * 224];
        to_tensor(&img, &spec(224, 224), &mut out).unwrap();
        reference_to_tensor(&img, &spec(224, 224), &mut out).unwrap();
    }

    #[test]
    fn a_full_decode_also_checks_the_header_first() {
        let mut bytes = jpeg(&RgbImage::from_pixel(16, 16, image::Rgb([1, 2, 3])));
        let sof = bytes.windows(2).position(|w| w == [0xFF, 0xC0]).unwrap();
        bytes[sof + 7..sof + 9].copy_from_slice(&20_000u16.to_be_bytes());
        assert!(matches!(
            decode_jpeg(&bytes),
            Err(PreprocessError::BadSize { width: 20_000, .. })
        ));
    }

    #[test]
    fn the_dct_scale_is_the_smallest_that_covers_the_resize() {
        // 1080 at 2/8 is 270 >= 256, at 1/8 only 135.
        assert_eq!(dct_scale(1920, 1080, 256), 2);
        assert_eq!(dct_scale(1920, 1080, 384), 4);
        // 480 at 4/8 is 240 < 256 and 5/8 to 7/8 are not used: full size.
        assert_eq!(dct_scale(640, 480, 256), 8);
        assert_eq!(dct_scale(500, 375, 256), 8);
        // Already smaller than the resize: full size, never upscaled here.
        assert_eq!(dct_scale(200, 100, 256), 8);
        // Exactly covered.
        assert_eq!(dct_scale(2048, 2048, 256), 1);
        assert_eq!(dct_scale(1024, 1024, 512), 4);
    }

    #[test]
    fn decodes_at_the_scale_libjpeg_turbo_gives() {
        for (w, h, need, expect) in [
            (1920, 1080, 256, (480, 270)),
            (1920, 1080, 384, (960, 540)),
            (1001, 1001, 256, (501, 501)),
            (640, 480, 256, (640, 480)),
            (100, 60, 256, (100, 60)),
        ] {
            let img = decode_scaled(&jpeg(&gradient(w, h)), need).unwrap();
            assert_eq!(img.dimensions(), expect, "{w}x{h}");
        }
    }

    #[test]
    fn a_model_decode_keeps_the_margin_above_the_resize() {
        // 256 × 1.5 = 384: 1080 at 4/8 is 540 (2/8 would be 270).
        let img = decode_for_model(&jpeg(&gradient(1920, 1080)), &spec(224, 256)).unwrap();
        assert_eq!(img.dimensions(), (960, 540));
        // A sample-sized photo is decoded in full.
        let img = decode_for_model(&jpeg(&gradient(500, 375)), &spec(224, 256)).unwrap();
        assert_eq!(img.dimensions(), (500, 375));
    }

    #[test]
    fn the_fast_path_agrees_with_the_reference_on_a_smooth_image() {
        // Large frame: scaled decode (4/8) + SIMD crop-resize against full
        // decode + triangle resize. Measured: they differ by at most one
        // grey level. The gradient rises about 0.56 levels per output pixel
        // across, so a crop two or more pixels off, or a wrong scale, fails.
        let sp = spec(224, 256);
        let bytes = jpeg(&gradient(1920, 1080));
        let (mut fast, mut slow) = (vec![0.0; 3 * 224 * 224], vec![0.0; 3 * 224 * 224]);
        jpeg_to_tensor(&bytes, &sp, &mut fast).unwrap();
        reference_jpeg_to_tensor(&bytes, &sp, &mut slow).unwrap();
        let worst = fast
            .iter()
            .zip(&slow)
            .map(|(a, b)| (a - b).abs() * 128.0)
            .fold(0.0f32, f32::max);
        assert!(worst <= 1.0, "largest difference {worst} grey levels");
    }

    #[test]
    fn truncated_jpeg_is_an_error() {
        let img = RgbImage::from_pixel(32, 32, image::Rgb([10, 200, 30]));
        let bytes = jpeg(&img);
        assert!(decode_jpeg(&bytes).is_ok());
        assert!(decode_scaled(&bytes, 16).is_ok());
        for bad in [&bytes[..bytes.len() / 3], b"not a jpeg".as_slice()] {
            assert!(matches!(decode_jpeg(bad), Err(PreprocessError::Decode(_))));
            assert!(matches!(
                decode_scaled(bad, 16),
                Err(PreprocessError::Decode(_))
            ));
        }
    }

    #[test]
    fn an_oversized_header_is_refused_before_decoding() {
        // A real JPEG whose SOF0 claims 20000 x 20000: refused by size, not
        // decoded (which would allocate 1.2 GB at full scale).
        let mut bytes = jpeg(&RgbImage::from_pixel(16, 16, image::Rgb([1, 2, 3])));
        let sof = bytes
            .windows(2)
            .position(|w| w == [0xFF, 0xC0])
            .expect("baseline SOF0 marker");
        // Marker, length (2), precision (1), height (2), width (2).
        bytes[sof + 5..sof + 7].copy_from_slice(&20_000u16.to_be_bytes());
        bytes[sof + 7..sof + 9].copy_from_slice(&20_000u16.to_be_bytes());
        match decode_scaled(&bytes, 256) {
            Err(PreprocessError::BadSize { width, height }) => {
                assert_eq!((width, height), (20_000, 20_000));
            }
            other => panic!("expected BadSize, got {other:?}"),
        }
    }
}
