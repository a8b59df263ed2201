//! SIFT keypoints and descriptors (OpenCV), and descriptor matching with Lowe's ratio test.

use nalgebra::Vector2;
use opencv::core::{self, DMatch, KeyPoint, Mat, Vector};
use opencv::features2d::{BFMatcher, SIFT};
use opencv::prelude::*;

use crate::VisionError;

/// One keypoint: where, at which scale, and how localized.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Keypoint {
    /// Pixel (OpenCV convention) in the image it was found in.
    pub px: Vector2<f64>,
    /// SIFT octave: -1 for the up-sampled first octave, then 0, 1, ...
    pub octave: i32,
    /// Diameter of the support region, pixels.
    pub size_px: f64,
    /// Detector response.
    pub response: f64,
}

impl Keypoint {
    /// The localization sigma of this keypoint: `finest_sigma_px` at octave -1, doubling with
    /// each octave (a keypoint found at half resolution is located half as well).
    pub fn pixel_sigma_px(&self, finest_sigma_px: f64) -> f64 {
        finest_sigma_px * 2f64.powi(self.octave + 1)
    }
}

/// Keypoints and their 128-float descriptors, row k for keypoint k.
pub struct Features {
    /// The keypoints.
    pub keypoints: Vec<Keypoint>,
    descriptors: Mat,
}

impl Features {
    /// No features.
    pub fn empty() -> Self {
        Self {
            keypoints: Vec::new(),
            descriptors: Mat::default(),
        }
    }

    /// Keep only the keypoints for which `keep` is true.
    pub fn retain(&self, keep: impl Fn(&Keypoint) -> bool) -> Result<Self, VisionError> {
        let mut keypoints = Vec::new();
        let mut rows = Mat::default();
        for (k, kp) in self.keypoints.iter().enumerate() {
            if keep(kp) {
                keypoints.push(*kp);
                rows.push_back(&self.descriptors.row(k as i32)?)?;
            }
        }
        Ok(Self {
            keypoints,
            descriptors: rows,
        })
    }
}

/// The SIFT detector, made once and reused.
pub struct Sift {
    detector: core::Ptr<SIFT>,
}

/// OpenCV's octave packing: the low byte, signed.
fn unpack_octave(packed: i32) -> i32 {
    (packed & 255) as i8 as i32
}

impl Sift {
    /// A detector keeping at most `max_features` (0: all), OpenCV's other defaults.
    pub fn new(max_features: usize) -> Result<Self, VisionError> {
        Ok(Self {
            detector: SIFT::create(max_features as i32, 3, 0.04, 10.0, 1.6)?,
        })
    }

    /// Keypoints of an 8-bit gray image, row-major, where `mask` (same size) is non-zero.
    pub fn detect(
        &mut self,
        gray: &[u8],
        width: u32,
        height: u32,
        mask: Option<&[u8]>,
    ) -> Result<Features, VisionError> {
        let n = width as usize * height as usize;
        if gray.len() != n || mask.is_some_and(|m| m.len() != n) {
            return Err(VisionError::Input(format!(
                "a {width}x{height} image needs {n} bytes; got {} (mask {:?})",
                gray.len(),
                mask.map(<[u8]>::len)
            )));
        }
        let image = Mat::new_rows_cols_with_data(height as i32, width as i32, gray)?;
        let mask_mat = match mask {
            Some(m) => Some(Mat::new_rows_cols_with_data(
                height as i32,
                width as i32,
                m,
            )?),
            None => None,
        };
        let mut keypoints: Vector<KeyPoint> = Vector::new();
        let mut descriptors = Mat::default();
        match &mask_mat {
            Some(m) => self.detector.detect_and_compute(
                &image,
                m,
                &mut keypoints,
                &mut descriptors,
                false,
            )?,
            None => self.detector.detect_and_compute(
                &image,
                &core::no_array(),
                &mut keypoints,
                &mut descriptors,
                false,
            )?,
        }
        let keypoints = keypoints
            .iter()
            .map(|k| Keypoint {
                px: Vector2::new(k.pt().x as f64, k.pt().y as f64),
                octave: unpack_octave(k.octave()),
                size_px: k.size() as f64,
                response: k.response() as f64,
            })
            .collect();
        Ok(Features {
            keypoints,
            descriptors,
        })
    }
}

/// A putative correspondence: `query` in the first set, `train` in the second.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Match {
    /// Index into the query features.
    pub query: usize,
    /// Index into the train features.
    pub train: usize,
    /// Descriptor distance.
    pub distance: f64,
}

/// Nearest-neighbour matches that pass the ratio test (best distance below `ratio` times the
/// second best), each train feature used at most once (the closer query keeps it).
pub fn match_ratio(
    query: &Features,
    train: &Features,
    ratio: f64,
) -> Result<Vec<Match>, VisionError> {
    if query.keypoints.len() < 2 || train.keypoints.len() < 2 {
        return Ok(Vec::new());
    }
    let matcher = BFMatcher::create(core::NORM_L2, false)?;
    let mut knn: Vector<Vector<DMatch>> = Vector::new();
    matcher.knn_train_match(
        &query.descriptors,
        &train.descriptors,
        &mut knn,
        2,
        &core::no_array(),
        false,
    )?;
    let mut best_for_train: std::collections::BTreeMap<usize, Match> =
        std::collections::BTreeMap::new();
    for pair in knn.iter() {
        if pair.len() < 2 {
            continue;
        }
        let (a, b) = (pair.get(0)?, pair.get(1)?);
        if (a.distance as f64) < ratio * b.distance as f64 {
            let m = Match {
                query: a.query_idx as usize,
                train: a.train_idx as usize,
                distance: a.distance as f64,
            };
            best_for_train
                .entry(m.train)
                .and_modify(|old| {
                    if m.distance < old.distance {
                        *old = m
                    }
                })
                .or_insert(m);
        }
    }
    let mut matches: Vec<Match> = best_for_train.into_values().collect();
    matches.sort_by_key(|m| m.query);
    Ok(matches)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn octaves_unpack_as_opencv_packs_them() {
        // OpenCV: octave | (layer << 8), the octave as a signed byte.
        assert_eq!(unpack_octave(255 | (2 << 8)), -1);
        assert_eq!(unpack_octave(1 | (1 << 8)), 1);
        let kp = Keypoint {
            px: Vector2::zeros(),
            octave: 1,
            size_px: 4.0,
            response: 0.1,
        };
        assert_eq!(kp.pixel_sigma_px(0.5), 2.0);
    }
}
