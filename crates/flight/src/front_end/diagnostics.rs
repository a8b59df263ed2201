//! The front end's diagnostic pictures: the frame beside its render, with the matches, for
//! one frame in `DIAGNOSTIC_EVERY`, written on their own threads.

use std::path::{Path, PathBuf};

use vanspr_render::View;
use vanspr_runlog::{CameraStream, RunLog};
use vanspr_vision::image_io::{read_gray, GrayImage};
use vanspr_vision::FrameMatches;

use crate::frames::frame_path;

/// Where one frame in `DIAGNOSTIC_EVERY` gets its side-by-side picture.
pub struct Diagnostics<'a> {
    dir: PathBuf,
    log: &'a RunLog,
    camera_stream: &'a CameraStream,
    /// Pictures being written, each on its own thread: decoding the frame again and encoding
    /// the picture were 1 % of a run's CPU time on the main thread. They finish before the
    /// front end is dropped, so before the run's output is committed.
    writers: Vec<std::thread::JoinHandle<()>>,
}

impl<'a> Diagnostics<'a> {
    /// Pictures of `log`'s frames into `dir`.
    pub fn new(dir: &Path, log: &'a RunLog, camera_stream: &'a CameraStream) -> Self {
        Self {
            dir: dir.to_path_buf(),
            log,
            camera_stream,
            writers: Vec::new(),
        }
    }

    /// Write `diagnostics/<stamp>.png`: the frame | the render, with the matches. Best effort:
    /// a picture that cannot be written is skipped, it never stops the run.
    pub(super) fn write(&mut self, stamp_ns: i64, view: &View, matches: &FrameMatches) {
        let Some(frame) = self
            .camera_stream
            .frames
            .iter()
            .find(|f| f.t_ns == stamp_ns)
        else {
            return;
        };
        let frame = frame_path(self.log, frame);
        let dir = self.dir.clone();
        // The picture needs the render's intensity alone, not its depth and labels.
        let [width, height] = view.size();
        let render = GrayImage {
            width,
            height,
            pixels: view.gray.clone(),
        };
        let matches = matches.clone();
        let spawned = std::thread::Builder::new()
            .name("diagnostics".into())
            .spawn(move || write_picture(&frame, &dir, stamp_ns, &render, &matches));
        // Where no thread can be had, the picture is skipped, as any that cannot be written is.
        if let Ok(writer) = spawned {
            self.writers.push(writer);
        }
    }
}

impl Drop for Diagnostics<'_> {
    fn drop(&mut self) {
        for writer in self.writers.drain(..) {
            // A writer that panicked wrote no picture; the run does not depend on it.
            let _ = writer.join();
        }
    }
}

/// The side-by-side picture of `frame` and `render` as `dir/<stamp>.png`, written
/// atomically; nothing where the frame cannot be read or the picture written.
fn write_picture(
    frame: &Path,
    dir: &Path,
    stamp_ns: i64,
    render: &GrayImage,
    matches: &FrameMatches,
) {
    let Ok(real) = read_gray(frame, 1) else {
        return;
    };
    let Some(picture) = vanspr_vision::diagnostics::side_by_side(&real, render, matches) else {
        return;
    };
    if std::fs::create_dir_all(dir).is_ok() {
        let path = dir.join(format!("{stamp_ns}.png"));
        let tmp = dir.join(format!("{stamp_ns}.png.partial"));
        if picture
            .save_with_format(&tmp, image::ImageFormat::Png)
            .is_ok()
        {
            let _ = std::fs::rename(&tmp, &path);
        }
    }
}
