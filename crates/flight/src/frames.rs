//! The frame source: the scheduled frames of a log's camera stream, read and described on a
//! worker thread ahead of the filter.

use std::path::PathBuf;
use std::sync::mpsc;

use vanspr_camera::Camera;
use vanspr_runlog::RunLog;
use vanspr_vision::image_io::read_gray;
use vanspr_vision::{Features, FrameMatcher, MatchOptions, NoUpdate};

/// A frame read and described by the worker: its features and, when asked for, its pixels
/// (for describing it again at another octave).
pub struct ReadFrame {
    /// The frame's features.
    pub features: Features,
    /// The frame's gray pixels, row-major.
    pub pixels: Option<Vec<u8>>,
}

type FrameFeatures = Result<ReadFrame, NoUpdate>;

/// Reads and describes the scheduled frames on a worker thread, ahead of the filter: a
/// frame's features do not depend on the filter, so this half of the vision step runs on the
/// second core while the main thread renders and updates.
pub struct FrameReader {
    receiver: Option<mpsc::Receiver<FrameFeatures>>,
    worker: Option<std::thread::JoinHandle<()>>,
}

impl FrameReader {
    /// Start reading the frames at `indices` of the log's camera stream, in order, keeping
    /// each frame's pixels beside its features if `keep_pixels`.
    pub fn spawn(
        log: &RunLog,
        indices: &[usize],
        camera: &Camera,
        options: MatchOptions,
        keep_pixels: bool,
    ) -> Self {
        let files: Vec<PathBuf> = log.camera.as_ref().map_or_else(Vec::new, |c| {
            indices
                .iter()
                .map(|&i| log.dir.join("cam0/data").join(&c.frames[i].filename))
                .collect()
        });
        let (sender, receiver) = mpsc::sync_channel::<FrameFeatures>(4);
        let camera = *camera;
        let worker = std::thread::spawn(move || {
            let Ok(mut sift) = FrameMatcher::new(options) else {
                return;
            };
            for path in files {
                let features = match read_gray(&path, 1) {
                    Ok(image) if [image.width, image.height] == camera.size => sift
                        .frame_features(&image.pixels, &camera)
                        .map(|features| ReadFrame {
                            features,
                            pixels: keep_pixels.then_some(image.pixels),
                        }),
                    Ok(image) => Err(NoUpdate::Frame(format!(
                        "{} is {}x{}; cam0/sensor.yaml says {}x{}",
                        path.display(),
                        image.width,
                        image.height,
                        camera.size[0],
                        camera.size[1]
                    ))),
                    Err(e) => Err(NoUpdate::Frame(e.to_string())),
                };
                if sender.send(features).is_err() {
                    return;
                }
            }
        });
        Self {
            receiver: Some(receiver),
            worker: Some(worker),
        }
    }

    /// The next frame, or why it gives none.
    pub fn next(&self, stamp_ns: i64) -> Result<ReadFrame, String> {
        match self.receiver.as_ref().map(|r| r.recv()) {
            Some(Ok(Ok(frame))) => Ok(frame),
            Some(Ok(Err(no_update))) => Err(no_update.to_string()),
            _ => Err(format!("frame at {stamp_ns} ns: the frame reader stopped")),
        }
    }
}

impl Drop for FrameReader {
    fn drop(&mut self) {
        // Closing the channel first lets a worker blocked on a full channel finish.
        self.receiver = None;
        if let Some(worker) = self.worker.take() {
            let _ = worker.join();
        }
    }
}
