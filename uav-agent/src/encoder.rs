//! Frame → JPEG at the assigned compression level.
//!
//! libjpeg-turbo (through the `turbojpeg` crate, linking the system library)
//! is the encoder: on a Raspberry Pi its SIMD paths decide the achievable
//! frame rate (≈ 9× faster than the pure-Rust `image` encoder here; see
//! `docs/benchmarks.md`). Level l maps to quality `101 − l`; chroma is
//! subsampled 4:2:0 as cameras and browsers do.

use a2uav_common::CompressionLevel;
use image::RgbImage;
use thiserror::Error;

#[derive(Debug, Error)]
#[error("JPEG encode failed: {0}")]
pub struct EncodeError(String);

/// A reusable libjpeg-turbo compressor.
pub struct JpegEncoder {
    inner: turbojpeg::Compressor,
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
        Ok(Self { inner })
    }

    /// Encodes `img` at `level` (quality 101 − level).
    pub fn encode(
        &mut self,
        img: &RgbImage,
        level: CompressionLevel,
    ) -> Result<Vec<u8>, EncodeError> {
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
