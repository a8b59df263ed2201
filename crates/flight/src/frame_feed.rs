//! Frames that arrive while the run flies (`vanspr fly --frames-live`): the camera's process
//! writes each frame into the log's `cam0/data/` as `<stamp ns>.png` (or `.jpg`), and the
//! run takes it when it appears. A frame must appear whole: written under another name and
//! renamed (a name that is not a stamp and an image extension is never taken). A frame whose
//! stamp is not after the last one taken is set aside and counted.
//!
//! The filter then runs [`FRAME_HORIZON_S`] behind the IMU, so that a frame arriving after
//! its capture (a camera stamps its frames late) is still ahead of the filter when it comes;
//! the outputs bridge the horizon along the IMU.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::Duration;

/// How far the filter runs behind the IMU when frames arrive live, seconds: at least a
/// frame's stamp latency and the time to see it appear.
pub const FRAME_HORIZON_S: f64 = 0.5;
/// How often the folder is looked at.
const POLL: Duration = Duration::from_millis(5);

#[derive(Default)]
struct Seen {
    /// (stamp, file name) in the order taken.
    frames: Vec<(i64, String)>,
    ended: bool,
    set_aside: usize,
    /// Why the device that fills the folder stopped, where it failed.
    device_failure: Option<String>,
}

/// Frames arriving in a folder, shared by its watcher, the frame reader and the loop.
#[derive(Default)]
pub struct LiveFrames {
    seen: Mutex<Seen>,
    signal: Condvar,
    stop: AtomicBool,
    /// The folder watched.
    folder: std::sync::OnceLock<PathBuf>,
}

impl LiveFrames {
    fn lock(&self) -> MutexGuard<'_, Seen> {
        self.seen.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Frame `k` if it has arrived (stamp and file name); None otherwise.
    pub fn arrived(&self, k: usize) -> Option<(i64, String)> {
        self.lock().frames.get(k).cloned()
    }

    /// Frame `k`, waiting for it; None once no more will come.
    pub fn wait_for(&self, k: usize) -> Option<(i64, String)> {
        let mut seen = self.lock();
        while seen.frames.len() <= k && !seen.ended {
            seen = self.signal.wait(seen).unwrap_or_else(|p| p.into_inner());
        }
        seen.frames.get(k).cloned()
    }

    /// Frames arrived so far.
    pub fn len(&self) -> usize {
        self.lock().frames.len()
    }

    /// Whether none has arrived.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Frames set aside as out of order.
    pub fn set_aside(&self) -> usize {
        self.lock().set_aside
    }

    /// The folder the frames appear in, once it is watched.
    pub fn folder(&self) -> Option<&Path> {
        self.folder.get().map(PathBuf::as_path)
    }

    /// Why the device filling the folder failed, if it did.
    pub fn device_failure(&self) -> Option<String> {
        self.lock().device_failure.clone()
    }

    /// No more frames: the run is over.
    pub fn end(&self) {
        self.stop.store(true, Ordering::Relaxed);
        self.lock().ended = true;
        self.signal.notify_all();
    }

    fn take(&self, stamp_ns: i64, name: String) {
        let mut seen = self.lock();
        if seen
            .frames
            .last()
            .is_some_and(|(last, _)| stamp_ns <= *last)
        {
            seen.set_aside += 1;
            return;
        }
        seen.frames.push((stamp_ns, name));
        drop(seen);
        self.signal.notify_all();
    }

    /// Watch `folder` on a thread of its own until [`Self::end`], taking the frames stamped
    /// after `after_ns`.
    pub fn watch(self: &Arc<Self>, folder: PathBuf, after_ns: i64) -> std::thread::JoinHandle<()> {
        let _ = self.folder.set(folder.clone());
        let frames = Arc::clone(self);
        std::thread::spawn(move || {
            let mut known: BTreeSet<String> = BTreeSet::new();
            while !frames.stop.load(Ordering::Relaxed) {
                let mut new: Vec<(i64, String)> = listed(&folder)
                    .into_iter()
                    .filter(|(_, name)| !known.contains(name))
                    .collect();
                new.sort();
                for (stamp_ns, name) in new {
                    known.insert(name.clone());
                    if stamp_ns > after_ns {
                        frames.take(stamp_ns, name);
                    }
                }
                std::thread::sleep(POLL);
            }
        })
    }
}

/// A camera, or a video played as one, whose frames a live run takes as they come.
#[derive(Clone, Debug, PartialEq)]
pub enum FrameDevice {
    /// A camera OpenCV opens by index (`/dev/video<index>`): each frame stamped by the run's
    /// clock as it is grabbed.
    Camera(i32),
    /// A video file played at its own pace: each frame stamped the handoff plus its container
    /// time plus `offset_s`.
    Video {
        /// The file.
        path: PathBuf,
        /// Seconds added to each frame's container time after the handoff.
        offset_s: f64,
    },
}

/// Record the frames `device` gives into `folder` as `<stamp>.png`, each written under a
/// temporary name and renamed, on a thread of its own, until the device gives no more or the
/// feed ends; a frame not of `resolution` stops it. A device that fails is recorded in `feed`
/// (`LiveFrames::device_failure`); the run goes on, coasting.
pub fn record_device(
    device: FrameDevice,
    folder: PathBuf,
    realtime: crate::realtime::Realtime,
    handoff_ns: i64,
    resolution: [u32; 2],
    feed: Arc<LiveFrames>,
) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        if !realtime.wait_until_unless(handoff_ns, &feed.stop) {
            return;
        }
        let mut visit = |frame: vanspr_vision::video::VideoFrame| -> Result<(), String> {
            if feed.stop.load(Ordering::Relaxed) {
                return Err("the run ended".into());
            }
            let size = [frame.gray.width(), frame.gray.height()];
            if size != resolution {
                return Err(format!(
                    "frame {} is {}x{}; cam0/sensor.yaml says {}x{}",
                    frame.index, size[0], size[1], resolution[0], resolution[1]
                ));
            }
            let stamp_ns = match &device {
                FrameDevice::Camera(_) => realtime.now_ns().unwrap_or(handoff_ns),
                FrameDevice::Video { offset_s, .. } => {
                    let stamp_ns =
                        handoff_ns + ((frame.container_time_s + offset_s) * 1e9).round() as i64;
                    if !realtime.wait_until_unless(stamp_ns, &feed.stop) {
                        return Err("the run ended".into());
                    }
                    stamp_ns
                }
            };
            let partial = folder.join(format!("{stamp_ns}.png.part"));
            frame
                .gray
                .save_with_format(&partial, image::ImageFormat::Png)
                .map_err(|e| format!("{}: {e}", partial.display()))?;
            std::fs::rename(&partial, folder.join(format!("{stamp_ns}.png")))
                .map_err(|e| format!("{}: {e}", partial.display()))
        };
        let read = match &device {
            FrameDevice::Camera(index) => {
                vanspr_vision::video::for_each_camera_frame(*index, &mut visit)
            }
            FrameDevice::Video { path, .. } => {
                vanspr_vision::video::for_each_video_frame(path, &mut visit)
            }
        };
        if let Err(e) = read {
            if !feed.stop.load(Ordering::Relaxed) {
                feed.lock().device_failure = Some(e.to_string());
            }
        }
    })
}

/// The frames in `folder` now: regular files named `<stamp ns>.<png|jpg|jpeg>`.
fn listed(folder: &Path) -> Vec<(i64, String)> {
    let Ok(entries) = std::fs::read_dir(folder) else {
        return Vec::new();
    };
    entries
        .flatten()
        .filter(|e| e.file_type().is_ok_and(|t| t.is_file()))
        .filter_map(|e| {
            let name = e.file_name().into_string().ok()?;
            let (stem, extension) = name.rsplit_once('.')?;
            let image = ["png", "jpg", "jpeg"].contains(&extension.to_ascii_lowercase().as_str());
            let stamp = stem
                .bytes()
                .all(|b| b.is_ascii_digit())
                .then(|| stem.parse().ok())??;
            image.then_some((stamp, name))
        })
        .collect()
}

/// Live frames as a run's option.
pub type FrameFeed = crate::realtime::Shared<LiveFrames>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_are_taken_as_they_appear_in_stamp_order() {
        let dir = tempfile::tempdir().expect("dir");
        let frames = Arc::new(LiveFrames::default());
        let watcher = frames.watch(dir.path().to_path_buf(), 100);
        std::fs::write(dir.path().join("50.png"), b"x").expect("write");
        std::fs::write(dir.path().join("200.png"), b"x").expect("write");
        std::fs::write(dir.path().join("300.png.tmp"), b"x").expect("write");
        std::fs::write(dir.path().join("notes.txt"), b"x").expect("write");
        assert_eq!(frames.wait_for(0), Some((200, "200.png".into())));
        std::thread::sleep(Duration::from_millis(30));
        std::fs::write(dir.path().join("150.jpg"), b"x").expect("write");
        std::fs::write(dir.path().join("400.JPG"), b"x").expect("write");
        assert_eq!(frames.wait_for(1), Some((400, "400.JPG".into())));
        std::thread::sleep(Duration::from_millis(30));
        assert_eq!(frames.set_aside(), 1, "150 arrived after 400");
        assert_eq!(
            frames.len(),
            2,
            "50 is before the handoff; the temporary file is no frame"
        );
        frames.end();
        assert_eq!(frames.wait_for(2), None);
        watcher.join().expect("joined");
    }
}
