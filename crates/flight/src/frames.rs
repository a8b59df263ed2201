//! The frame source: the scheduled frames of a log's camera stream, read and described on a
//! worker thread ahead of the filter.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};

use vanspr_camera::Camera;
use vanspr_runlog::RunLog;
use vanspr_vision::image_io::{read_gray, GrayImage};
use vanspr_vision::tracking::Pyramid;
use vanspr_vision::{lacks_contrast, Features, FrameMatcher, MatchOptions, NoUpdate};

use vanspr_stages::StageClock;

/// A frame read by the worker: its features (where it was described), its image pyramid
/// (where the loop tracks), and, when asked for, its pixels (for describing it again at
/// another octave, or in the loop where it was not described).
pub struct ReadFrame {
    /// The frame's features; None where the plan tracks into this frame instead.
    pub features: Option<Features>,
    /// The frame's pyramid for Lucas-Kanade, where the plan tracks.
    pub pyramid: Option<Pyramid>,
    /// Whether it is a keyframe of a tracking plan (every `track_every`-th frame), which the
    /// loop matches against a fresh render; false for every frame without tracking.
    pub keyframe: bool,
    /// The frame's gray pixels, row-major (shared with the reader, which compares the next
    /// frame with them).
    pub pixels: Option<Arc<Vec<u8>>>,
}

type FrameFeatures = Result<ReadFrame, NoUpdate>;

/// Reads and describes the scheduled frames on a worker thread, ahead of the filter: a
/// frame's features do not depend on the filter, so this half of the vision step runs on the
/// second core while the main thread renders and updates. With `track_every`, only every
/// that many frames (the keyframes) is described, and every frame gets its pyramid, so that
/// the loop can track the last matched frame's points into the frames between.
pub struct FrameReader {
    receiver: Option<mpsc::Receiver<FrameFeatures>>,
    worker: Option<std::thread::JoinHandle<()>>,
    describe_all: Arc<AtomicBool>,
    stop: Arc<AtomicBool>,
    live_frames: Option<crate::frame_feed::FrameFeed>,
}

/// What the worker does with the frames.
#[derive(Clone, Debug)]
pub struct ReaderPlan {
    /// The matcher's options, for describing.
    pub options: MatchOptions,
    /// Keep each frame's pixels beside its features.
    pub keep_pixels: bool,
    /// Describe only every this many frames and build every frame's pyramid (None: describe
    /// every frame, no pyramids).
    pub track_every: Option<usize>,
    /// In a live run, the clock that delivers each frame: the worker reads none before it
    /// arrives.
    pub realtime: Option<crate::realtime::Realtime>,
    /// Frames arriving in the log's `cam0/data/` as the run flies: the worker reads each as
    /// it appears, in place of the scheduled ones.
    pub live_frames: Option<crate::frame_feed::FrameFeed>,
}

impl FrameReader {
    /// Start reading the frames at `indices` of the log's camera stream, in order, as `plan`
    /// says; stages timed on `clock`.
    pub fn spawn(
        log: &RunLog,
        indices: &[usize],
        camera: &Camera,
        plan: ReaderPlan,
        clock: StageClock,
    ) -> Self {
        let files: Vec<(i64, PathBuf)> = log.camera.as_ref().map_or_else(Vec::new, |c| {
            indices
                .iter()
                .map(|&i| (c.frames[i].t_ns, frame_path(log, &c.frames[i])))
                .collect()
        });
        let (sender, receiver) = mpsc::sync_channel::<FrameFeatures>(4);
        let camera = *camera;
        let describe_all = Arc::new(AtomicBool::new(false));
        let describe_all_here = Arc::clone(&describe_all);
        let stop = Arc::new(AtomicBool::new(false));
        let stop_here = Arc::clone(&stop);
        let live_frames = plan.live_frames.clone();
        let frames_dir = plan
            .live_frames
            .as_ref()
            .and_then(|f| f.0.folder().map(Path::to_path_buf))
            .unwrap_or_else(|| log.dir.join("cam0/data"));
        let mut next_frame: Box<dyn FnMut() -> Option<(i64, PathBuf)> + Send> =
            match plan.live_frames.clone() {
                Some(feed) => {
                    let mut k = 0;
                    Box::new(move || {
                        let (stamp_ns, name) = feed.0.wait_for(k)?;
                        k += 1;
                        Some((stamp_ns, frames_dir.join(name)))
                    })
                }
                None => {
                    let mut files = files.into_iter();
                    Box::new(move || files.next())
                }
            };
        let worker = std::thread::spawn(move || {
            let Ok(mut sift) = FrameMatcher::new(plan.options.clone()) else {
                return;
            };
            let mut previous: Option<(PathBuf, Arc<Vec<u8>>)> = None;
            let mut sequence = 0;
            while let Some((stamp_ns, path)) = next_frame() {
                if let Some(realtime) = &plan.realtime {
                    if !realtime.wait_until_unless(realtime.delivery_ns(stamp_ns), &stop_here) {
                        return;
                    }
                }
                let features = match clock.time("read frame", || read_gray(&path, 1)) {
                    Ok(image) => {
                        let earlier = previous
                            .as_ref()
                            .map(|(p, px)| (p.as_path(), px.as_slice()));
                        match frame_unusable(&path, &image, camera.size, earlier) {
                            Some(why) => Err(NoUpdate::Frame(why)),
                            None => {
                                let pixels = Arc::new(image.pixels);
                                let asked_ahead = describe_all_here.load(Ordering::Relaxed);
                                let read = read_one(
                                    &mut sift,
                                    &plan,
                                    &camera,
                                    sequence,
                                    asked_ahead,
                                    &pixels,
                                    &clock,
                                );
                                previous = Some((path.clone(), pixels));
                                read
                            }
                        }
                    }
                    Err(e) => Err(NoUpdate::Frame(e.to_string())),
                };
                if sender.send(features).is_err() {
                    return;
                }
                sequence += 1;
            }
        });
        Self {
            receiver: Some(receiver),
            worker: Some(worker),
            describe_all,
            stop,
            live_frames,
        }
    }

    /// Describe every frame from now on (or only the keyframes again), where the plan tracks:
    /// the loop asks for it while it has nothing to track from, so that the frames it must
    /// describe are described here, ahead, rather than on its own thread. A frame's features
    /// are the same whichever thread describes it, so the output does not depend on when the
    /// reader sees the request.
    pub fn describe_every_frame(&self, on: bool) {
        self.describe_all.store(on, Ordering::Relaxed);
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
        self.stop.store(true, Ordering::Relaxed);
        // A worker waiting for a live frame that will not come is woken.
        if let Some(feed) = &self.live_frames {
            feed.0.end();
        }
        if let Some(worker) = self.worker.take() {
            let _ = worker.join();
        }
    }
}

/// One usable frame, the `sequence`-th scheduled: described where the plan describes it (or
/// the loop `asked_ahead`), with its pyramid where the plan tracks.
fn read_one(
    sift: &mut FrameMatcher,
    plan: &ReaderPlan,
    camera: &Camera,
    sequence: usize,
    asked_ahead: bool,
    pixels: &Arc<Vec<u8>>,
    clock: &StageClock,
) -> FrameFeatures {
    // Checked on every frame, described or not, so that a blank frame gives the same "no
    // update" whichever thread would have described it.
    if let Some(why) = lacks_contrast(pixels) {
        return Err(NoUpdate::Frame(why));
    }
    let [width, height] = camera.size;
    let pyramid = match plan.track_every {
        Some(_) => Some(
            clock
                .time("frame pyramid", || Pyramid::new(pixels, width, height))
                .map_err(|e| NoUpdate::Vision(e.to_string()))?,
        ),
        None => None,
    };
    let keyframe = plan
        .track_every
        .is_some_and(|every| sequence.is_multiple_of(every));
    let described_for_the_plan = plan.track_every.is_none() || keyframe;
    let describe = described_for_the_plan || asked_ahead;
    let features = match describe {
        true => match clock.time("describe frame", || sift.frame_features(pixels, camera)) {
            Ok(features) => Some(features),
            // A frame described only because the loop asked ahead is left to the loop, which
            // meets the same failure where it describes the frame itself: where the reader's
            // request fell in time must not decide what the frame gives.
            Err(_) if !described_for_the_plan => None,
            Err(no_update) => return Err(no_update),
        },
        false => None,
    };
    Ok(ReadFrame {
        features,
        pyramid,
        keyframe,
        pixels: plan.keep_pixels.then(|| Arc::clone(pixels)),
    })
}

/// Why a decoded frame cannot be matched, if it cannot: a size other than `cam0/sensor.yaml`
/// states (transposed, or another camera's), or the very pixels of the frame before, which a
/// stalled camera or a recorder's repeat gives (a real sensor's noise never repeats a frame
/// exactly, and a frozen frame matched as new moves the estimate by the distance flown since).
pub fn frame_unusable(
    path: &Path,
    image: &GrayImage,
    size: [u32; 2],
    previous: Option<(&Path, &[u8])>,
) -> Option<String> {
    let [width, height] = size;
    if [image.width, image.height] != size {
        let transposed = if [image.height, image.width] == size {
            " (transposed: is `resolution` width then height?)"
        } else {
            ""
        };
        return Some(format!(
            "{} is {}x{}; cam0/sensor.yaml says {width}x{height}{transposed}",
            path.display(),
            image.width,
            image.height
        ));
    }
    let (earlier, pixels) = previous?;
    (image.pixels == pixels).then(|| {
        format!(
            "{}: frozen, the same pixels as {}: the camera repeated a frame",
            path.display(),
            earlier.display()
        )
    })
}

/// Every frame of the log's camera opened and checked as the flight will (decoding, size,
/// frozen repeats), for `vanspr check-log`: one line per frame that will give no update.
pub fn inspect_frames(log: &RunLog) -> Vec<String> {
    let Some(camera) = log.camera.as_ref() else {
        return vec![];
    };
    if camera.landmarks.is_some() && !camera.frames.iter().any(|f| frame_path(log, f).is_file()) {
        return vec![];
    }
    let mut problems = Vec::new();
    let mut previous: Option<(PathBuf, Vec<u8>)> = None;
    for frame in &camera.frames {
        let path = frame_path(log, frame);
        if !path.is_file() {
            continue;
        }
        match read_gray(&path, 1) {
            Ok(image) => {
                let earlier = previous
                    .as_ref()
                    .map(|(p, px): &(PathBuf, Vec<u8>)| (p.as_path(), px.as_slice()));
                match frame_unusable(&path, &image, camera.sensor.resolution, earlier) {
                    Some(why) => problems.push(why),
                    None => previous = Some((path, image.pixels)),
                }
            }
            Err(e) => problems.push(e.to_string()),
        }
    }
    problems
}

/// Where `frame` is read from: `cam0/data/` of its log (the run log checks each name is a
/// plain file name there).
pub(crate) fn frame_path(log: &RunLog, frame: &vanspr_runlog::FrameRef) -> PathBuf {
    log.dir.join("cam0/data").join(&frame.filename)
}
