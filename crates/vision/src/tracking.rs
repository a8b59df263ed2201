//! Frame-to-frame tracking: pyramidal Lucas-Kanade (OpenCV's video module) carries a
//! keyframe's keypoints into the frames after it, so that those frames need neither SIFT
//! nor a match against a render. Each track is checked forward and backward, and its pixel
//! sigma grows with each step by what that check measured.

use nalgebra::Vector2;
use opencv::core::{self, Mat, Point2f, Size, TermCriteria, Vector};
use opencv::prelude::*;
use opencv::video;

use crate::VisionError;

/// Lucas-Kanade's window, pixels (OpenCV's default).
const WINDOW_PX: i32 = 21;
/// Pyramid levels above the image: 4 follows up to about 16 x 10 px of motion, 160 px, which
/// covers the fastest ground flow of the suites' frames at 3 Hz.
const LEVELS: i32 = 4;
/// A track whose backward track misses its start by more than this is dropped, pixels.
const FORWARD_BACKWARD_MAX_PX: f64 = 0.5;
/// The least sigma a step adds, pixels: the forward-backward error measures the step's
/// repeatability, not its bias under a changing perspective.
const STEP_SIGMA_FLOOR_PX: f64 = 0.2;

/// A frame's image pyramid, built once and used both as a step's target and as the next
/// step's source.
pub struct Pyramid {
    levels: Vector<Mat>,
    size: [u32; 2],
}

impl Pyramid {
    /// The pyramid of an 8-bit gray image, row-major.
    pub fn new(gray: &[u8], width: u32, height: u32) -> Result<Self, VisionError> {
        if gray.len() != width as usize * height as usize {
            return Err(VisionError::Input(format!(
                "a {width}x{height} image needs {} bytes; got {}",
                width as usize * height as usize,
                gray.len()
            )));
        }
        let image = Mat::new_rows_cols_with_data(height as i32, width as i32, gray)?.try_clone()?;
        let mut levels = Vector::<Mat>::new();
        video::build_optical_flow_pyramid(
            &image,
            &mut levels,
            Size::new(WINDOW_PX, WINDOW_PX),
            LEVELS,
            true,
            core::BORDER_REFLECT_101,
            core::BORDER_CONSTANT,
            false,
        )?;
        Ok(Self {
            levels,
            size: [width, height],
        })
    }
}

/// Where a point went, and the sigma that step adds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackStep {
    /// The point in the later frame, pixels.
    pub px: Vector2<f64>,
    /// The step's own sigma, pixels.
    pub sigma_px: f64,
}

fn lucas_kanade(
    from: &Pyramid,
    to: &Pyramid,
    points: &Vector<Point2f>,
) -> Result<(Vector<Point2f>, Vector<u8>), VisionError> {
    let mut moved = Vector::<Point2f>::new();
    let mut status = Vector::<u8>::new();
    let mut error = Vector::<f32>::new();
    video::calc_optical_flow_pyr_lk(
        &from.levels,
        &to.levels,
        points,
        &mut moved,
        &mut status,
        &mut error,
        Size::new(WINDOW_PX, WINDOW_PX),
        LEVELS,
        TermCriteria::new(core::TermCriteria_COUNT + core::TermCriteria_EPS, 30, 0.01)?,
        0,
        1e-4,
    )?;
    Ok((moved, status))
}

/// Track `points` of the frame `from` into the frame `to`: each point's step, or None where
/// it was lost, left the image, or failed the forward-backward check.
pub fn track(
    from: &Pyramid,
    to: &Pyramid,
    points: &[Vector2<f64>],
) -> Result<Vec<Option<TrackStep>>, VisionError> {
    if from.size != to.size {
        return Err(VisionError::Input(format!(
            "tracking between a {:?} and a {:?} frame",
            from.size, to.size
        )));
    }
    if points.is_empty() {
        return Ok(Vec::new());
    }
    let start: Vector<Point2f> = points
        .iter()
        .map(|p| Point2f::new(p.x as f32, p.y as f32))
        .collect();
    let (forward, forward_ok) = lucas_kanade(from, to, &start)?;
    let (back, back_ok) = lucas_kanade(to, from, &forward)?;
    let [w, h] = to.size.map(f64::from);
    Ok((0..points.len())
        .map(|i| {
            let (f, b) = (forward.get(i).ok()?, back.get(i).ok()?);
            if forward_ok.get(i).ok()? == 0 || back_ok.get(i).ok()? == 0 {
                return None;
            }
            let px = Vector2::new(f.x as f64, f.y as f64);
            let inside = px.x >= 0.0 && px.y >= 0.0 && px.x <= w - 1.0 && px.y <= h - 1.0;
            let missed = (Vector2::new(b.x as f64, b.y as f64) - points[i]).norm();
            (inside && missed <= FORWARD_BACKWARD_MAX_PX).then(|| TrackStep {
                px,
                sigma_px: (missed / std::f64::consts::SQRT_2).max(STEP_SIGMA_FLOOR_PX),
            })
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Value noise (a random lattice every 4 px, bilinear between), `shift` pixels right and
    /// down of the same texture unshifted: aperiodic, so a track cannot lock onto a repeat.
    fn texture(width: u32, height: u32, shift: [f64; 2]) -> Vec<u8> {
        let lattice = |i: i64, j: i64| {
            let mut h = (i.wrapping_mul(73_856_093) ^ j.wrapping_mul(19_349_663)) as u64;
            h = h.wrapping_mul(0x9E37_79B9_7F4A_7C15);
            ((h >> 40) % 200) as f64 + 28.0
        };
        let value = |x: f64, y: f64| {
            let (gx, gy) = (x / 4.0, y / 4.0);
            let (i, j) = (gx.floor() as i64, gy.floor() as i64);
            let (fx, fy) = (gx - gx.floor(), gy - gy.floor());
            let top = lattice(i, j) * (1.0 - fx) + lattice(i + 1, j) * fx;
            let bottom = lattice(i, j + 1) * (1.0 - fx) + lattice(i + 1, j + 1) * fx;
            (top * (1.0 - fy) + bottom * fy) as u8
        };
        (0..height)
            .flat_map(|y| (0..width).map(move |x| (x, y)))
            .map(|(x, y)| value(x as f64 - shift[0], y as f64 - shift[1]))
            .collect()
    }

    #[test]
    fn a_shifted_texture_is_tracked_to_its_shift() {
        let (w, h) = (320, 240);
        let shift = [23.4, -11.7];
        let from = Pyramid::new(&texture(w, h, [0.0, 0.0]), w, h).expect("pyramid");
        let to = Pyramid::new(&texture(w, h, shift), w, h).expect("pyramid");
        let points: Vec<Vector2<f64>> = (0..5)
            .flat_map(|i| {
                (0..4).map(move |j| Vector2::new(60.0 + 45.0 * i as f64, 50.0 + 45.0 * j as f64))
            })
            .collect();
        let steps = track(&from, &to, &points).expect("tracks");
        let tracked: Vec<_> = steps
            .iter()
            .zip(&points)
            .filter_map(|(s, p)| Some((s.as_ref()?, p)))
            .collect();
        assert!(tracked.len() >= 18, "{} of 20 tracked", tracked.len());
        for (step, p) in tracked {
            let error = step.px - p - Vector2::new(shift[0], shift[1]);
            assert!(error.norm() < 0.15, "{p:?}: {error:?}");
            assert!(step.sigma_px >= STEP_SIGMA_FLOOR_PX);
        }
    }

    #[test]
    fn a_point_carried_off_the_frame_is_lost() {
        let (w, h) = (320, 240);
        let from = Pyramid::new(&texture(w, h, [0.0, 0.0]), w, h).expect("pyramid");
        let to = Pyramid::new(&texture(w, h, [30.0, 0.0]), w, h).expect("pyramid");
        let steps = track(&from, &to, &[Vector2::new(305.0, 120.0)]).expect("tracks");
        assert_eq!(steps, vec![None]);
    }

    #[test]
    fn frames_of_different_sizes_are_refused() {
        let a = Pyramid::new(&vec![0; 64 * 48], 64, 48).expect("pyramid");
        let b = Pyramid::new(&vec![0; 48 * 64], 48, 64).expect("pyramid");
        assert!(track(&a, &b, &[Vector2::new(1.0, 1.0)]).is_err());
        assert!(Pyramid::new(&[0; 10], 64, 48).is_err());
    }
}
