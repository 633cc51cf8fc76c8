//! JPEG bytes → the network's input tensor.
//!
//! Decode with libjpeg-turbo, resize the shorter side to `resize_shorter`
//! (bilinear, antialiased when shrinking, like Pillow's), centre-crop
//! `input_size`, normalise `(x − mean) / std` per channel, lay out CHW.
//! Pure: bytes in, floats out.

use image::{RgbImage, imageops};
use thiserror::Error;

use crate::model::ModelSpec;

#[derive(Debug, Error)]
pub enum PreprocessError {
    #[error("JPEG decode failed: {0}")]
    Decode(String),
    #[error("image of {width}x{height} is too small or too large to classify")]
    BadSize { width: u32, height: u32 },
}

/// Decodes a JPEG into 8-bit RGB.
pub fn decode_jpeg(bytes: &[u8]) -> Result<RgbImage, PreprocessError> {
    let img: RgbImage =
        turbojpeg::decompress_image(bytes).map_err(|e| PreprocessError::Decode(e.to_string()))?;
    Ok(img)
}

/// Resize + centre crop + normalise `img` into `out` (length 3·S·S, CHW).
pub fn to_tensor(img: &RgbImage, spec: &ModelSpec, out: &mut [f32]) -> Result<(), PreprocessError> {
    let (w, h) = img.dimensions();
    let s = spec.input_size;
    if w == 0 || h == 0 || w > 16_384 || h > 16_384 {
        return Err(PreprocessError::BadSize {
            width: w,
            height: h,
        });
    }
    let short = w.min(h) as f64;
    let scale = f64::from(spec.resize_shorter) / short;
    let nw = ((f64::from(w) * scale).round() as u32).max(s);
    let nh = ((f64::from(h) * scale).round() as u32).max(s);
    let resized = imageops::resize(img, nw, nh, imageops::FilterType::Triangle);
    let left = (nw - s) / 2;
    let top = (nh - s) / 2;
    let plane = (s * s) as usize;
    debug_assert_eq!(out.len(), 3 * plane);
    for y in 0..s {
        for x in 0..s {
            let p = resized.get_pixel(left + x, top + y).0;
            let i = (y * s + x) as usize;
            for c in 0..3 {
                out[c * plane + i] = (f32::from(p[c]) - spec.mean[c]) / spec.std[c];
            }
        }
    }
    Ok(())
}

/// Decodes and preprocesses one JPEG into `out`.
pub fn jpeg_to_tensor(
    bytes: &[u8],
    spec: &ModelSpec,
    out: &mut [f32],
) -> Result<(), PreprocessError> {
    to_tensor(&decode_jpeg(bytes)?, spec, out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn spec() -> ModelSpec {
        ModelSpec {
            name: "t".into(),
            onnx: PathBuf::from("m.onnx"),
            labels: PathBuf::from("l.tsv"),
            input: "input".into(),
            output: "logits".into(),
            input_size: 4,
            resize_shorter: 4,
            mean: [127.0; 3],
            std: [128.0; 3],
            execution_providers: vec![crate::model::Provider::Cpu],
        }
    }

    #[test]
    fn normalises_into_chw() {
        let mut img = RgbImage::from_pixel(8, 4, image::Rgb([255, 127, 0]));
        img.put_pixel(0, 0, image::Rgb([0, 0, 0]));
        let mut out = vec![0.0; 3 * 16];
        to_tensor(&img, &spec(), &mut out).unwrap();
        // Centre crop of an 8x4 image at shorter side 4: columns 2..6, all uniform.
        assert!((out[0] - 1.0).abs() < 1e-6, "R plane first: {}", out[0]);
        assert!(out[16].abs() < 1e-6, "G plane second: {}", out[16]);
        assert!(
            (out[32] + 127.0 / 128.0).abs() < 1e-6,
            "B plane third: {}",
            out[32]
        );
    }

    #[test]
    fn truncated_jpeg_is_an_error() {
        let img = RgbImage::from_pixel(32, 32, image::Rgb([10, 200, 30]));
        let jpeg = turbojpeg::compress_image(&img, 90, turbojpeg::Subsamp::Sub2x2).unwrap();
        assert!(decode_jpeg(&jpeg).is_ok());
        assert!(matches!(
            decode_jpeg(&jpeg[..jpeg.len() / 3]),
            Err(PreprocessError::Decode(_))
        ));
        assert!(matches!(
            decode_jpeg(b"not a jpeg"),
            Err(PreprocessError::Decode(_))
        ));
    }
}
