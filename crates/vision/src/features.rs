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

    /// The descriptors as bytes, 128 per keypoint: OpenCV's SIFT values lie in 0 to 255 and
    /// are rounded (a map index stores them so, a quarter of the floats' size).
    pub fn descriptor_bytes(&self) -> Result<Vec<u8>, VisionError> {
        let mut bytes = Vec::with_capacity(self.keypoints.len() * 128);
        for k in 0..self.keypoints.len() {
            let row = self.descriptors.at_row::<f32>(k as i32)?;
            bytes.extend(row.iter().map(|v| v.round().clamp(0.0, 255.0) as u8));
        }
        Ok(bytes)
    }

    /// Features from keypoints and their byte descriptors (128 each, as
    /// [`Features::descriptor_bytes`] gives them), as floats: OpenCV's L2 matching is fastest
    /// on floats (on bytes, 1.8x slower here).
    pub fn from_descriptor_bytes(
        keypoints: Vec<Keypoint>,
        bytes: &[u8],
    ) -> Result<Self, VisionError> {
        if bytes.len() != keypoints.len() * 128 {
            return Err(VisionError::Input(format!(
                "{} descriptor bytes for {} keypoints",
                bytes.len(),
                keypoints.len()
            )));
        }
        if keypoints.is_empty() {
            return Ok(Self::empty());
        }
        let floats: Vec<f32> = bytes.iter().map(|b| f32::from(*b)).collect();
        let descriptors =
            Mat::new_rows_cols_with_data(keypoints.len() as i32, 128, &floats)?.try_clone()?;
        Ok(Self {
            keypoints,
            descriptors,
        })
    }

    /// These features and those of the same image `scale` times coarser (a 2^k box-averaged
    /// copy), mapped into this image's pixels (a coarse pixel centre x lies at (x + 0.5) scale
    /// - 0.5) with their octaves counted from this image's, as one set.
    pub fn with_coarser(mut self, coarser: Features, scale: u32) -> Result<Self, VisionError> {
        if coarser.keypoints.is_empty() {
            return Ok(self);
        }
        if self.keypoints.is_empty() {
            self.descriptors = Mat::default();
        }
        let s = f64::from(scale);
        let shift = scale.max(1).ilog2() as i32;
        self.keypoints
            .extend(coarser.keypoints.iter().map(|k| Keypoint {
                px: (k.px + Vector2::repeat(0.5)) * s - Vector2::repeat(0.5),
                octave: k.octave + shift,
                size_px: k.size_px * s,
                response: k.response,
            }));
        let mut stacked = Mat::default();
        if self.descriptors.empty() {
            stacked = coarser.descriptors;
        } else {
            core::vconcat2(&self.descriptors, &coarser.descriptors, &mut stacked)?;
        }
        self.descriptors = stacked;
        Ok(self)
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
    finest_octave: i32,
}

/// OpenCV's octave packing: the low byte, signed.
fn unpack_octave(packed: i32) -> i32 {
    (packed & 255) as i8 as i32
}

impl Sift {
    /// OpenCV's keypoints and descriptors of `image` where `mask` is non-zero.
    fn detect_and_compute(
        &mut self,
        image: &impl core::ToInputArray,
        mask: Option<&impl core::ToInputArray>,
    ) -> Result<(Vector<KeyPoint>, Mat), VisionError> {
        let mut keypoints: Vector<KeyPoint> = Vector::new();
        let mut descriptors = Mat::default();
        match mask {
            Some(m) => self.detector.detect_and_compute(
                image,
                m,
                &mut keypoints,
                &mut descriptors,
                false,
            )?,
            None => self.detector.detect_and_compute(
                image,
                &core::no_array(),
                &mut keypoints,
                &mut descriptors,
                false,
            )?,
        }
        Ok((keypoints, descriptors))
    }

    /// A detector keeping at most `max_features` (0: all), OpenCV's other defaults, whose
    /// pyramid starts at octave `finest_octave`: -1 is OpenCV's own (the image up-sampled
    /// twofold, Lowe's choice), 0 starts at the image's resolution. OpenCV always up-samples,
    /// so octave 0 is had by halving the image (a box filter, the 0.5-pixel blur SIFT assumes
    /// of its input) and mapping the keypoints back: a quarter of the pyramid's work.
    pub fn new(max_features: usize, finest_octave: i32) -> Result<Self, VisionError> {
        if !(-1..=0).contains(&finest_octave) {
            return Err(VisionError::Input(format!(
                "SIFT's finest octave must be -1 or 0, not {finest_octave}"
            )));
        }
        Ok(Self {
            detector: SIFT::create(max_features as i32, 3, 0.04, 10.0, 1.6)?,
            finest_octave,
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
        let halve = self.finest_octave == 0;
        // The image is copied only when it is halved; at octave -1 OpenCV reads it in place.
        let (keypoints, descriptors) = if halve {
            let size = core::Size::new(width as i32 / 2, height as i32 / 2);
            fn half(
                m: &impl core::ToInputArray,
                size: core::Size,
                interpolation: i32,
            ) -> Result<Mat, VisionError> {
                let mut out = Mat::default();
                opencv::imgproc::resize(m, &mut out, size, 0.0, 0.0, interpolation)?;
                Ok(out)
            }
            let mask = match &mask_mat {
                Some(m) => Some(half(m, size, opencv::imgproc::INTER_NEAREST)?),
                None => None,
            };
            let image = half(&image, size, opencv::imgproc::INTER_AREA)?;
            self.detect_and_compute(&image, mask.as_ref())?
        } else {
            self.detect_and_compute(&image, mask_mat.as_ref())?
        };
        // OpenCV doubles the image with a pixel-area-aligned resize, whose pixel j is centred
        // on input pixel j/2 - 1/4, and reports half the doubled coordinates: every keypoint
        // comes out a quarter pixel right of and below where it is (OpenCV 4.8 added
        // `enable_precise_upscale` for this; Debian's 4.6 lacks it). Half-image pixel i is
        // centred on image pixel 2i + 1/2, so a halved image's keypoints map back by 2 (x - 1/4)
        // + 1/2 = 2 x.
        let (scale, offset, octave_shift) = if halve {
            (2.0, 0.0, 1)
        } else {
            (1.0, -0.25, 0)
        };
        let keypoints = keypoints
            .iter()
            .map(|k| Keypoint {
                px: Vector2::new(k.pt().x as f64, k.pt().y as f64) * scale
                    + Vector2::repeat(offset),
                octave: unpack_octave(k.octave()) + octave_shift,
                size_px: k.size() as f64 * scale,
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
    Ok(NearestTwo::find(query, train)?.passing(ratio))
}

/// Each query feature's `k` nearest train features (brute force, L2), nearest first: for
/// voting, where the right match is often not the nearest among many similar candidates.
pub fn nearest_k(
    query: &Features,
    train: &Features,
    k: usize,
) -> Result<Vec<Vec<Match>>, VisionError> {
    if query.keypoints.is_empty() || train.keypoints.len() < k.max(1) {
        return Ok(Vec::new());
    }
    let matcher = BFMatcher::create(core::NORM_L2, false)?;
    let mut knn: Vector<Vector<DMatch>> = Vector::new();
    matcher.knn_train_match(
        &query.descriptors,
        &train.descriptors,
        &mut knn,
        k as i32,
        &core::no_array(),
        false,
    )?;
    Ok(knn
        .iter()
        .map(|near| {
            near.iter()
                .map(|m| Match {
                    query: m.query_idx as usize,
                    train: m.train_idx as usize,
                    distance: m.distance as f64,
                })
                .collect()
        })
        .collect())
}

/// Each query feature's nearest train feature and the distance to the second nearest
/// (brute force, L2), found once so that looser ratios can be tried without searching again.
pub struct NearestTwo(Vec<(Match, f64)>);

impl NearestTwo {
    /// Search `train` for every feature of `query`.
    pub fn find(query: &Features, train: &Features) -> Result<Self, VisionError> {
        if query.keypoints.len() < 2 || train.keypoints.len() < 2 {
            return Ok(Self(Vec::new()));
        }
        Ok(Self(
            nearest_k(query, train, 2)?
                .into_iter()
                .filter_map(|pair| match pair.as_slice() {
                    [best, second, ..] => Some((*best, second.distance)),
                    _ => None,
                })
                .collect(),
        ))
    }

    /// The matches that pass Lowe's `ratio`, each train feature used at most once (the
    /// closer query keeps it), in query order.
    pub fn passing(&self, ratio: f64) -> Vec<Match> {
        let mut best_for_train: std::collections::BTreeMap<usize, Match> =
            std::collections::BTreeMap::new();
        for (m, second) in &self.0 {
            if m.distance < ratio * second {
                best_for_train
                    .entry(m.train)
                    .and_modify(|old| {
                        if m.distance < old.distance {
                            *old = *m
                        }
                    })
                    .or_insert(*m);
            }
        }
        let mut matches: Vec<Match> = best_for_train.into_values().collect();
        matches.sort_by_key(|m| m.query);
        matches
    }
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

    /// Dark Gaussian blobs at known sub-pixel centres on a plain ground: SIFT finds each at
    /// its centre, by symmetry, whichever octave its pyramid starts at. Uncorrected, OpenCV's
    /// up-sampling put them 0.25 px right and below; the halved image's mapping, 0.5 px.
    #[test]
    fn the_native_octave_finds_blobs_at_their_centres() {
        let (w, h) = (320u32, 240u32);
        let centres: Vec<(f64, f64)> = (0..20)
            .map(|k| {
                (
                    30.0 + (k % 5) as f64 * 62.0 + 0.37 * (k % 3) as f64,
                    30.0 + (k / 5) as f64 * 55.0 + 0.29 * (k % 4) as f64,
                )
            })
            .collect();
        let gray: Vec<u8> = (0..w * h)
            .map(|i| {
                let (u, v) = ((i % w) as f64, (i / w) as f64);
                let dark: f64 = centres
                    .iter()
                    .map(|(cu, cv)| (-((u - cu).powi(2) + (v - cv).powi(2)) / (2.0 * 16.0)).exp())
                    .sum();
                (200.0 - 150.0 * dark.min(1.0)).round() as u8
            })
            .collect();
        for finest_octave in [0, -1] {
            let mut sift = Sift::new(0, finest_octave).expect("SIFT");
            let found = sift.detect(&gray, w, h, None).expect("detect");
            let errors: Vec<Vector2<f64>> = centres
                .iter()
                .filter_map(|(cu, cv)| {
                    let centre = Vector2::new(*cu, *cv);
                    found
                        .keypoints
                        .iter()
                        .map(|k| k.px - centre)
                        .min_by(|a, b| a.norm().total_cmp(&b.norm()))
                        .filter(|d| d.norm() < 2.0)
                })
                .collect();
            assert_eq!(
                errors.len(),
                centres.len(),
                "octave {finest_octave}: blobs missed"
            );
            let bias = errors.iter().sum::<Vector2<f64>>() / errors.len() as f64;
            let worst = errors.iter().map(|e| e.norm()).fold(0.0, f64::max);
            assert!(
                bias.norm() < 0.1 && worst < 0.3,
                "octave {finest_octave}: bias {bias:?}, worst {worst}"
            );
            if finest_octave == 0 {
                assert!(found.keypoints.iter().all(|k| k.octave >= 0));
            }
        }
        assert!(Sift::new(0, 1).is_err());
    }
}
