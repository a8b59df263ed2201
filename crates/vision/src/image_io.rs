//! Frames from files: 8- or 16-bit grayscale PNG (the run-log's `cam0/data`), or colour
//! photos (JPEG, PNG) taken to luma, optionally box-downsampled by a whole factor.
//!
//! The `image` crate decodes because it is pure Rust, already robust to malformed files, and
//! reports what is wrong with them.

use std::path::Path;

/// An 8-bit gray image, row-major from the top-left pixel.
#[derive(Clone, Debug, PartialEq)]
pub struct GrayImage {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Intensity.
    pub pixels: Vec<u8>,
}

const MAX_SIDE_PX: u32 = 16_384;
const MAX_DECODED_BYTES: u64 = 512 << 20;

/// Why a frame could not be read.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {message}")]
pub struct FrameError {
    /// The file.
    pub path: String,
    /// What is wrong with it.
    pub message: String,
}

/// Read a frame as 8-bit gray: 16-bit grayscale keeps its high byte, colour becomes Rec. 601
/// luma. A `factor` above 1 averages factor x factor blocks (the spec's pixel-centre rule:
/// a coordinate c maps to (c + 0.5) / factor - 0.5); the image must divide evenly.
pub fn read_gray(path: &Path, factor: u32) -> Result<GrayImage, FrameError> {
    let error = |message: String| FrameError {
        path: path.display().to_string(),
        message,
    };
    let bytes = vanspr_files::read_regular(path).map_err(|e| error(e.to_string()))?;
    decode_gray(path, &bytes, factor)
}

/// [`read_gray`] on the bytes of a file read from `path` (named in errors). Images are
/// limited to 16,384 pixels a side and 512 MiB decoded, so a header claiming a huge image is
/// refused before its pixels are allocated.
pub fn decode_gray(path: &Path, bytes: &[u8], factor: u32) -> Result<GrayImage, FrameError> {
    let error = |message: String| FrameError {
        path: path.display().to_string(),
        message,
    };
    let mut reader = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| error(e.to_string()))?;
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_SIDE_PX);
    limits.max_image_height = Some(MAX_SIDE_PX);
    limits.max_alloc = Some(MAX_DECODED_BYTES);
    reader.limits(limits);
    let decoded = reader
        .decode()
        .map_err(|e| error(format!("cannot decode: {e}")))?;
    let luma = decoded.to_luma8();
    let (width, height) = luma.dimensions();
    let pixels = luma.into_raw();
    if factor <= 1 {
        return Ok(GrayImage {
            width,
            height,
            pixels,
        });
    }
    if width % factor != 0 || height % factor != 0 {
        return Err(error(format!(
            "{width}x{height} does not divide by {factor}"
        )));
    }
    let (w, h) = (width / factor, height / factor);
    let area = factor * factor;
    let mut out = vec![0u8; (w * h) as usize];
    for r in 0..h {
        for c in 0..w {
            let mut sum = 0u32;
            for dr in 0..factor {
                let row = ((r * factor + dr) * width + c * factor) as usize;
                sum += pixels[row..row + factor as usize]
                    .iter()
                    .map(|p| *p as u32)
                    .sum::<u32>();
            }
            out[(r * w + c) as usize] = ((sum + area / 2) / area) as u8;
        }
    }
    Ok(GrayImage {
        width: w,
        height: h,
        pixels: out,
    })
}

/// Write an 8-bit gray PNG atomically (a temporary file renamed into place).
pub fn write_gray_png(path: &Path, image: &GrayImage) -> Result<(), FrameError> {
    let error = |message: String| FrameError {
        path: path.display().to_string(),
        message,
    };
    let buffer = image::GrayImage::from_raw(image.width, image.height, image.pixels.clone())
        .ok_or_else(|| error("pixel count does not match the size".into()))?;
    let tmp = path.with_extension("png.tmp");
    buffer
        .save_with_format(&tmp, image::ImageFormat::Png)
        .map_err(|e| error(e.to_string()))?;
    std::fs::rename(&tmp, path).map_err(|e| error(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_downsampling_averages_blocks_and_a_corrupt_file_names_itself() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("f.png");
        let pixels: Vec<u8> = (0..16u32 * 8)
            .map(|i| if (i % 16) < 8 { 10 } else { 200 })
            .collect();
        write_gray_png(
            &path,
            &GrayImage {
                width: 16,
                height: 8,
                pixels,
            },
        )
        .expect("write");
        let small = read_gray(&path, 4).expect("read");
        assert_eq!((small.width, small.height), (4, 2));
        assert_eq!(small.pixels, vec![10, 10, 200, 200, 10, 10, 200, 200]);
        assert!(read_gray(&path, 3)
            .expect_err("3 does not divide 16 x 8")
            .message
            .contains("does not divide"));
        std::fs::write(&path, b"\x89PNG\r\n\x1a\nnot really").expect("write");
        let e = read_gray(&path, 1).expect_err("not a PNG");
        assert!(
            e.to_string().contains("f.png") && e.message.contains("decode"),
            "{e}"
        );
        assert!(read_gray(&dir.path().join("missing.png"), 1).is_err());
    }
}
