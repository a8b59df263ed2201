//! Frames of a video file (MP4, MKV, AVI, ...), decoded in order by OpenCV's videoio through
//! FFmpeg, each made 8-bit gray, with the container's time stamp.

use std::path::Path;

use opencv::core::Mat;
use opencv::prelude::*;
use opencv::{imgproc, videoio};

use crate::VisionError;

/// One decoded frame.
pub struct VideoFrame {
    /// Its place in the video, from 0.
    pub index: usize,
    /// The container's time stamp of the frame, seconds from the video's start.
    pub container_time_s: f64,
    /// Its pixels, 8-bit gray.
    pub gray: image::GrayImage,
}

/// The frame rate the video at `path` states, Hz.
pub fn video_frame_rate_hz(path: &Path) -> Result<f64, VisionError> {
    let capture = open(path)?;
    let fps = capture.get(videoio::CAP_PROP_FPS)?;
    match fps.is_finite() && fps > 0.0 {
        true => Ok(fps),
        false => Err(VisionError::Input(format!(
            "{}: the video states no frame rate",
            path.display()
        ))),
    }
}

fn open(path: &Path) -> Result<videoio::VideoCapture, VisionError> {
    let name = path.display().to_string();
    vanspr_files::require_regular(path).map_err(|e| VisionError::Input(format!("{name}: {e}")))?;
    let text = path.to_str().ok_or_else(|| {
        VisionError::Input(format!("{name}: the path is not UTF-8, which OpenCV needs"))
    })?;
    let capture = videoio::VideoCapture::from_file(text, videoio::CAP_FFMPEG)?;
    if !capture.is_opened()? {
        return Err(VisionError::Input(format!(
            "{name}: FFmpeg cannot open it as a video (not a video, or a codec this build lacks)"
        )));
    }
    Ok(capture)
}

/// Call `visit` with every frame of the video at `path`, in order; the number of frames.
/// A file FFmpeg cannot open, or a frame that decodes to no pixels, is an error naming the
/// file; `visit`'s own error stops the reading and is returned as it is.
pub fn for_each_video_frame(
    path: &Path,
    visit: &mut dyn FnMut(VideoFrame) -> Result<(), String>,
) -> Result<usize, VisionError> {
    let capture = open(path)?;
    read_frames(capture, &path.display().to_string(), visit)
}

/// Call `visit` with every frame camera `index` gives (`/dev/video<index>` through V4L2 on
/// Linux) until it gives no more or `visit` fails; the number of frames. A camera that does
/// not open is an error naming it. The container time of a camera's frame is what its driver
/// states, often nothing: a live run stamps device frames by its own clock.
pub fn for_each_camera_frame(
    index: i32,
    visit: &mut dyn FnMut(VideoFrame) -> Result<(), String>,
) -> Result<usize, VisionError> {
    let name = format!("camera {index}");
    let capture = videoio::VideoCapture::new(index, videoio::CAP_ANY)?;
    if !capture.is_opened()? {
        return Err(VisionError::Input(format!(
            "{name}: OpenCV cannot open it (no such device, or it is busy)"
        )));
    }
    read_frames(capture, &name, visit)
}

fn read_frames(
    mut capture: videoio::VideoCapture,
    name: &str,
    visit: &mut dyn FnMut(VideoFrame) -> Result<(), String>,
) -> Result<usize, VisionError> {
    let mut frame = Mat::default();
    let mut gray = Mat::default();
    let mut index = 0usize;
    while capture.read(&mut frame)? {
        if frame.empty() {
            break;
        }
        if frame.depth() != opencv::core::CV_8U {
            return Err(VisionError::Input(format!(
                "{name}: frame {index} is not 8-bit"
            )));
        }
        let container_time_s = capture.get(videoio::CAP_PROP_POS_MSEC)? * 1e-3;
        let source = match frame.channels() {
            1 => &frame,
            3 => {
                imgproc::cvt_color_def(&frame, &mut gray, imgproc::COLOR_BGR2GRAY)?;
                &gray
            }
            4 => {
                imgproc::cvt_color_def(&frame, &mut gray, imgproc::COLOR_BGRA2GRAY)?;
                &gray
            }
            n => {
                return Err(VisionError::Input(format!(
                    "{name}: frame {index} has {n} channels"
                )))
            }
        };
        let (width, height) = (source.cols() as u32, source.rows() as u32);
        let continuous = source.try_clone()?;
        let bytes = continuous.data_bytes()?.to_vec();
        let gray_frame = image::GrayImage::from_raw(width, height, bytes).ok_or_else(|| {
            VisionError::Input(format!(
                "{name}: frame {index} is not {width}x{height} 8-bit gray"
            ))
        })?;
        visit(VideoFrame {
            index,
            container_time_s,
            gray: gray_frame,
        })
        .map_err(VisionError::Input)?;
        index += 1;
    }
    Ok(index)
}
