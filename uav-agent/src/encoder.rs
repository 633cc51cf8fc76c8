//! Frame → JPEG at the assigned compression level.
//!
//! libjpeg-turbo (through the `turbojpeg` crate, linking the system library)
//! is the encoder: on a Raspberry Pi its SIMD paths decide the achievable
//! frame rate (≈ 9× faster than the pure-Rust `image` encoder here; see
//! `docs/benchmarks.md`). Level l maps to quality `101 − l`; chroma is
//! subsampled 4:2:0 as cameras and browsers do.
//!
//! Optionally ([`JpegEncoder::with_shorter_side`], the agent's
//! `encode_shorter_side`) a frame larger than the edge's model needs is
//! first scaled down, aspect kept, so that its shorter side is that many
//! pixels. Why: the edge resizes every frame to the model's input (224 px
//! for EfficientNet-Lite0) anyway, and a 1920×1080 JPEG costs it 6.4 ms of
//! entropy decoding that no DCT scale skips, a third of its CPU per task
//! (docs/benchmarks.md), besides ten times the radio bytes the Q table was
//! measured with. Scaled at the UAV, the frame is also cheaper to encode.
//! The filter is the edge's (SIMD bilinear with antialiasing, the
//! `fast_image_resize` crate).

use std::borrow::Cow;

use a2uav_common::CompressionLevel;
use fast_image_resize::images::{Image, ImageRef};
use fast_image_resize::{FilterType, PixelType, ResizeAlg, ResizeOptions, Resizer};
use image::RgbImage;
use thiserror::Error;

#[derive(Debug, Error)]
#[error("JPEG encode failed: {0}")]
pub struct EncodeError(String);

/// A reusable libjpeg-turbo compressor.
pub struct JpegEncoder {
    inner: turbojpeg::Compressor,
    shorter_side: Option<u32>,
    resizer: Resizer,
}

impl std::fmt::Debug for JpegEncoder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("JpegEncoder").finish_non_exhaustive()
    }
}

impl JpegEncoder {
    pub fn new() -> Result<Self, EncodeError> {
        let mut inner = turbojpeg::Compressor::new().map_err(|e| EncodeError(e.to_string()))?;
        inner.set_subsamp(turbojpeg::Subsamp::Sub2x2);
        Ok(Self {
            inner,
            shorter_side: None,
            resizer: Resizer::new(),
        })
    }

    /// Frames whose shorter side is longer than `px` are scaled down to it
    /// before encoding (`None`: encoded as they are).
    pub fn with_shorter_side(mut self, px: Option<u32>) -> Self {
        self.shorter_side = px;
        self
    }

    /// Encodes `img` at `level` (quality 101 − level), scaled down first
    /// when it is larger than [`with_shorter_side`](Self::with_shorter_side).
    pub fn encode(
        &mut self,
        img: &RgbImage,
        level: CompressionLevel,
    ) -> Result<Vec<u8>, EncodeError> {
        let img = match self.shorter_side {
            Some(px) => fit_shorter_side(&mut self.resizer, img, px)?,
            None => Cow::Borrowed(img),
        };
        self.inner.set_quality(i32::from(level.jpeg_quality()));
        let (w, h) = img.dimensions();
        let image = turbojpeg::Image {
            pixels: img.as_raw().as_slice(),
            width: w as usize,
            pitch: w as usize * 3,
            height: h as usize,
            format: turbojpeg::PixelFormat::RGB,
        };
        self.inner
            .compress_to_vec(image)
            .map_err(|e| EncodeError(e.to_string()))
    }
}

/// The size of a `w` × `h` frame scaled so that its shorter side is `px`,
/// aspect kept (rounded, at least 1); `None` when it is no larger already.
pub fn fitted_size(w: u32, h: u32, px: u32) -> Option<(u32, u32)> {
    let short = w.min(h);
    if short <= px || px == 0 {
        return None;
    }
    let f = f64::from(px) / f64::from(short);
    let scale = |v: u32| ((f64::from(v) * f).round() as u32).max(1);
    Some(if w <= h {
        (px, scale(h))
    } else {
        (scale(w), px)
    })
}

/// `img` scaled down so that its shorter side is `px` (borrowed as it is
/// when it is no larger).
pub fn fit_shorter_side<'a>(
    resizer: &mut Resizer,
    img: &'a RgbImage,
    px: u32,
) -> Result<Cow<'a, RgbImage>, EncodeError> {
    let (w, h) = img.dimensions();
    let Some((nw, nh)) = fitted_size(w, h, px) else {
        return Ok(Cow::Borrowed(img));
    };
    let src = ImageRef::new(w, h, img.as_raw(), PixelType::U8x3)
        .map_err(|e| EncodeError(format!("downscale: {e}")))?;
    let mut dst = Image::new(nw, nh, PixelType::U8x3);
    let options = ResizeOptions::new().resize_alg(ResizeAlg::Convolution(FilterType::Bilinear));
    resizer
        .resize(&src, &mut dst, &options)
        .map_err(|e| EncodeError(format!("downscale: {e}")))?;
    RgbImage::from_raw(nw, nh, dst.into_vec())
        .map(Cow::Owned)
        .ok_or_else(|| EncodeError("downscale: buffer size".into()))
}

/// The pure-Rust `image` encoder at the same level, kept for the benchmark
/// that justifies libjpeg-turbo.
pub fn encode_with_image_crate(
    img: &RgbImage,
    level: CompressionLevel,
) -> Result<Vec<u8>, EncodeError> {
    let mut out = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, level.jpeg_quality())
        .encode_image(img)
        .map_err(|e| EncodeError(e.to_string()))?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pattern() -> RgbImage {
        RgbImage::from_fn(160, 120, |x, y| {
            image::Rgb([(x * 3) as u8, (y * 5) as u8, ((x ^ y) * 7) as u8])
        })
    }

    #[test]
    fn the_fitted_size_keeps_the_aspect_and_never_enlarges() {
        assert_eq!(fitted_size(1920, 1080, 384), Some((683, 384)));
        assert_eq!(fitted_size(1080, 1920, 384), Some((384, 683)));
        assert_eq!(fitted_size(640, 480, 480), None, "already that size");
        assert_eq!(fitted_size(500, 375, 384), None, "smaller: left alone");
        assert_eq!(fitted_size(4000, 3, 2), Some((2667, 2)));
        assert_eq!(fitted_size(100, 100, 0), None);
    }

    /// A 160 × 120 frame with a shorter side of 60 is sent as 80 × 60, with
    /// the same picture (a smooth gradient survives the scaling within a
    /// few grey levels); a frame already small enough is sent as it is.
    #[test]
    fn a_large_frame_is_scaled_to_the_shorter_side_before_encoding() {
        let smooth = RgbImage::from_fn(160, 120, |x, y| image::Rgb([x as u8, (y * 2) as u8, 128]));
        let mut enc = JpegEncoder::new().unwrap().with_shorter_side(Some(60));
        let level = CompressionLevel::BEST;
        let small = enc.encode(&smooth, level).unwrap();
        let back: RgbImage = turbojpeg::decompress_image(&small).unwrap();
        assert_eq!(back.dimensions(), (80, 60));
        for (x, y) in [(10, 10), (40, 30), (70, 50)] {
            let want = smooth.get_pixel(2 * x, 2 * y).0;
            let got = back.get_pixel(x, y).0;
            for c in 0..3 {
                let d = (i32::from(want[c]) - i32::from(got[c])).abs();
                assert!(d <= 4, "({x}, {y}) channel {c}: {got:?} vs {want:?}");
            }
        }
        let full = JpegEncoder::new().unwrap().encode(&smooth, level).unwrap();
        assert!(
            small.len() < full.len(),
            "{} vs {}",
            small.len(),
            full.len()
        );
        let mut wide = JpegEncoder::new().unwrap().with_shorter_side(Some(120));
        let same: RgbImage =
            turbojpeg::decompress_image(&wide.encode(&smooth, level).unwrap()).unwrap();
        assert_eq!(same.dimensions(), (160, 120));
    }

    #[test]
    fn lower_level_means_more_bytes() {
        let mut enc = JpegEncoder::new().unwrap();
        let img = pattern();
        let best = enc.encode(&img, CompressionLevel::BEST).unwrap();
        let mid = enc
            .encode(&img, CompressionLevel::new(50).unwrap())
            .unwrap();
        let worst = enc.encode(&img, CompressionLevel::WORST).unwrap();
        assert!(
            best.len() > mid.len() && mid.len() > worst.len(),
            "{} {} {}",
            best.len(),
            mid.len(),
            worst.len()
        );
        assert_eq!(&best[..2], &[0xFF, 0xD8], "SOI marker");
        let back: RgbImage = turbojpeg::decompress_image(&mid).unwrap();
        assert_eq!(back.dimensions(), (160, 120));
    }

    #[test]
    fn image_crate_encoder_agrees_on_dimensions() {
        let img = pattern();
        let jpeg = encode_with_image_crate(&img, CompressionLevel::new(50).unwrap()).unwrap();
        let back: RgbImage = turbojpeg::decompress_image(&jpeg).unwrap();
        assert_eq!(back.dimensions(), (160, 120));
    }
}
