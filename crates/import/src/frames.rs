//! A folder of frames paired with the camera's trigger events, and written as the run log's
//! grayscale PNGs.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};

use vanspr_runlog::FrameRef;

use crate::px4::CameraEvent;

/// The extensions of the image files a frames folder may hold.
const IMAGE_EXTENSIONS: [&str; 3] = ["png", "jpg", "jpeg"];

/// The image files in `dir`, in the order their names sort with their digits read as numbers
/// (`frame_9.png` before `frame_10.png`). Entries that are not regular files are refused by name.
pub fn list(dir: &Path) -> Result<Vec<PathBuf>> {
    let entries = std::fs::read_dir(dir)
        .with_context(|| format!("cannot read the frames folder {}", dir.display()))?;
    let mut frames = Vec::new();
    for entry in entries {
        let entry =
            entry.with_context(|| format!("cannot read the frames folder {}", dir.display()))?;
        let path = entry.path();
        let is_image = path
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| IMAGE_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()));
        if !is_image {
            continue;
        }
        vanspr_files::require_regular(&path)
            .with_context(|| format!("frame {}", path.display()))?;
        frames.push(path);
    }
    frames.sort_by_key(|path| natural_key(path));
    Ok(frames)
}

/// A name as runs of text and of numbers, so that numbers compare by value.
fn natural_key(path: &Path) -> Vec<(String, u128)> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let mut key = Vec::new();
    let mut text = String::new();
    let mut digits = String::new();
    for c in name.chars() {
        if c.is_ascii_digit() {
            digits.push(c);
        } else {
            if !digits.is_empty() {
                key.push((
                    std::mem::take(&mut text),
                    digits.parse().unwrap_or(u128::MAX),
                ));
                digits.clear();
            }
            text.push(c);
        }
    }
    key.push((text, digits.parse().unwrap_or(0)));
    key
}

/// Pair the `frames` (in order) with the camera's `events` (in order), one to one. The counts
/// must agree: a frame without its event would be stamped by guess.
pub fn pair<'a>(
    frames: &'a [PathBuf],
    events: &[CameraEvent],
    events_topic: &str,
    dir: &Path,
) -> Result<Vec<(i64, &'a Path)>> {
    if frames.is_empty() {
        bail!(
            "{}: no frames (PNG or JPEG files) in the folder",
            dir.display()
        );
    }
    if events.is_empty() {
        bail!(
            "the log has no {events_topic} events to stamp the {} frames of {} with",
            frames.len(),
            dir.display()
        );
    }
    if frames.len() != events.len() {
        bail!(
            "frames and triggers do not pair: {} holds {} frames but the log has {} {events_topic} events (sequence {} to {}); each frame needs its event, in order",
            dir.display(),
            frames.len(),
            events.len(),
            events[0].seq,
            events[events.len() - 1].seq
        );
    }
    Ok(events
        .iter()
        .map(|e| e.t_ns)
        .zip(frames.iter().map(PathBuf::as_path))
        .collect())
}

/// Decode the image at `from`, make it 8-bit grayscale, check its size, and write it to `to`
/// as PNG.
pub fn write_grayscale(from: &Path, to: &Path, resolution: [u32; 2]) -> Result<()> {
    let bytes = vanspr_files::read_regular(from)
        .with_context(|| format!("cannot read frame {}", from.display()))?;
    let image = image::load_from_memory(&bytes)
        .with_context(|| format!("frame {} does not decode", from.display()))?;
    let gray = image.into_luma8();
    if gray.dimensions() != (resolution[0], resolution[1]) {
        bail!(
            "frame {} is {}x{} px but the camera file states resolution {}x{}",
            from.display(),
            gray.width(),
            gray.height(),
            resolution[0],
            resolution[1]
        );
    }
    let mut png = Vec::new();
    gray.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .with_context(|| format!("cannot encode frame {}", from.display()))?;
    vanspr_files::write_atomically(to, &png).map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}

/// How a video's frames are stamped.
pub enum VideoStamps<'a> {
    /// The n-th frame at the n-th camera event of `topic`.
    Events {
        /// The events' topic, for messages.
        topic: &'a str,
        /// The events' stamps, in order.
        stamps: Vec<i64>,
    },
    /// Each frame at its container time stamp after `log_ns` (the log's time of the video's
    /// start).
    ContainerPlus {
        /// The log's time of the video's first instant, ns.
        log_ns: i64,
    },
}

/// Decode the video at `video`, stamp its frames as `stamping` says, check each against the
/// camera's `resolution`, and write them into `data_dir` as gray PNGs.
pub fn write_video(
    video: &Path,
    stamping: &VideoStamps<'_>,
    data_dir: &Path,
    resolution: [u32; 2],
) -> Result<Vec<FrameRef>> {
    let mut refs: Vec<FrameRef> = Vec::new();
    let decoded = vanspr_vision::video::for_each_video_frame(video, &mut |frame| {
        let t_ns = match stamping {
            VideoStamps::Events { topic, stamps } => *stamps.get(frame.index).ok_or_else(|| {
                format!(
                    "frames and triggers do not pair: the video has more frames than the log's {} {topic} events",
                    stamps.len()
                )
            })?,
            VideoStamps::ContainerPlus { log_ns } => log_ns + (frame.container_time_s * 1e9).round() as i64,
        };
        if refs.last().is_some_and(|last| t_ns <= last.t_ns) {
            return Err(format!(
                "frame {} is stamped {t_ns} ns, not after the frame before it",
                frame.index
            ));
        }
        if frame.gray.dimensions() != (resolution[0], resolution[1]) {
            return Err(format!(
                "the video's frames are {}x{} px but the camera file states resolution {}x{}",
                frame.gray.width(),
                frame.gray.height(),
                resolution[0],
                resolution[1]
            ));
        }
        let filename = format!("{t_ns}.png");
        let mut png = Vec::new();
        frame
            .gray
            .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
            .map_err(|e| format!("cannot encode frame {}: {e}", frame.index))?;
        vanspr_files::write_atomically(&data_dir.join(&filename), &png).map_err(|e| e.to_string())?;
        refs.push(FrameRef { t_ns, filename });
        Ok(())
    })
    .map_err(|e| anyhow::anyhow!("{}: {e}", video.display()))?;
    if let VideoStamps::Events { topic, stamps } = stamping {
        if decoded != stamps.len() {
            bail!(
                "frames and triggers do not pair: the video {} holds {decoded} frames but the log has {} {topic} events",
                video.display(),
                stamps.len()
            );
        }
    }
    Ok(refs)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_sort_with_their_numbers_read_as_numbers() {
        let mut names: Vec<PathBuf> = ["f10.png", "f9.png", "f100.png", "a.png", "f09b.png"]
            .iter()
            .map(PathBuf::from)
            .collect();
        names.sort_by_key(|path| natural_key(path));
        let sorted: Vec<_> = names
            .iter()
            .map(|p| p.to_string_lossy().into_owned())
            .collect();
        assert_eq!(
            sorted,
            ["a.png", "f9.png", "f09b.png", "f10.png", "f100.png"]
        );
    }

    #[test]
    fn frames_pair_with_events_one_to_one_or_are_refused_with_both_counts() {
        let frames: Vec<PathBuf> = ["a1.png", "a2.png"].iter().map(PathBuf::from).collect();
        let events = |n: u32| -> Vec<CameraEvent> {
            (0..n)
                .map(|seq| CameraEvent {
                    t_ns: 1_000 + i64::from(seq) * 100,
                    seq,
                })
                .collect()
        };
        let dir = Path::new("frames");
        let paired = pair(&frames, &events(2), "camera_capture", dir).expect("pairs");
        assert_eq!(
            paired,
            vec![(1_000, Path::new("a1.png")), (1_100, Path::new("a2.png"))]
        );
        let err = pair(&frames, &events(3), "camera_capture", dir)
            .expect_err("3 events")
            .to_string();
        assert!(
            err.contains("2 frames") && err.contains("3 camera_capture events (sequence 0 to 2)"),
            "{err}"
        );
        let err = pair(&frames, &[], "camera_trigger", dir)
            .expect_err("none")
            .to_string();
        assert!(err.contains("no camera_trigger events"), "{err}");
    }
}
