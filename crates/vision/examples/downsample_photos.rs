//! Make the repository's copies of real photos: each JPEG or PNG in SOURCE_DIR is taken to
//! Rec. 601 luma and box-averaged by FACTOR with the same `read_gray` that flies frames, then
//! written losslessly as 8-bit gray PNG into DEST_DIR under its own stem. A test that reads the
//! copy at factor 1 therefore sees exactly the pixels it saw reading the original at FACTOR.
//!
//!     cargo run --release -p vanspr-vision --example downsample_photos -- SOURCE_DIR DEST_DIR FACTOR

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use vanspr_vision::image_io::read_gray;

fn downsample_all(source: &Path, dest: &Path, factor: u32) -> Result<usize, String> {
    let mut photos: Vec<PathBuf> = std::fs::read_dir(source)
        .map_err(|e| format!("{}: {e}", source.display()))?
        .filter_map(|entry| entry.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "jpg" | "jpeg" | "png"))
        })
        .collect();
    photos.sort();
    std::fs::create_dir_all(dest).map_err(|e| format!("{}: {e}", dest.display()))?;
    for photo in &photos {
        let gray = read_gray(photo, factor).map_err(|e| e.to_string())?;
        let stem = photo
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("photo");
        let out = dest.join(format!("{stem}.png"));
        image::GrayImage::from_raw(gray.width, gray.height, gray.pixels)
            .ok_or_else(|| format!("{}: pixel count does not match its size", photo.display()))?
            .save(&out)
            .map_err(|e| format!("{}: {e}", out.display()))?;
        println!(
            "{} -> {} ({}x{})",
            photo.display(),
            out.display(),
            gray.width,
            gray.height
        );
    }
    Ok(photos.len())
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [source, dest, factor] = args.as_slice() else {
        eprintln!("usage: downsample_photos SOURCE_DIR DEST_DIR FACTOR");
        return ExitCode::from(2);
    };
    let Ok(factor) = factor.parse::<u32>() else {
        eprintln!("downsample_photos: FACTOR must be a whole number, got {factor:?}");
        return ExitCode::from(2);
    };
    match downsample_all(Path::new(source), Path::new(dest), factor) {
        Ok(count) => {
            println!("{count} photos written");
            ExitCode::SUCCESS
        }
        Err(message) => {
            eprintln!("downsample_photos: {message}");
            ExitCode::FAILURE
        }
    }
}
