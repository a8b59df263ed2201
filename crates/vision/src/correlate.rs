//! Normalized cross-correlation of gray images with coverage masks: where a rectified frame
//! lies in an orthoimage by its structure (fields, roads, shorelines) rather than by its
//! keypoints. A coarse layer's SIFT features are few and alike (the edges of one field look
//! like those of the next) and the frame's strongest keypoints are its own fine detail, which
//! the coarse layer never had; the layout of a whole view's worth of fields is distinctive.
//! OpenCV's `matchTemplate` (zero-mean normalized, `TM_CCOEFF_NORMED`, with the template's
//! mask) does the correlation in the frequency domain.

use opencv::core::{self, Mat, Size};
use opencv::prelude::*;

use crate::VisionError;

/// A gray image and where it holds data (255) or none (0), row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct MaskedImage {
    /// Luma.
    pub gray: Vec<u8>,
    /// 255 where the luma is data.
    pub mask: Vec<u8>,
    /// Width and height, pixels.
    pub size: [usize; 2],
}

/// A correlation peak: the template's top-left corner in the image (sub-pixel) and its score.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Peak {
    /// Column and row of the template's top-left pixel, image pixels.
    pub xy: [f64; 2],
    /// Zero-mean normalized correlation, -1 to 1.
    pub score: f64,
}

impl MaskedImage {
    /// Checked: the luma and mask fill `size`.
    pub fn new(gray: Vec<u8>, mask: Vec<u8>, size: [usize; 2]) -> Result<Self, VisionError> {
        let n = size[0] * size[1];
        if gray.len() != n || mask.len() != n || n == 0 {
            return Err(VisionError::Input(format!(
                "a {}x{} masked image needs {n} luma and mask bytes; got {} and {}",
                size[0],
                size[1],
                gray.len(),
                mask.len()
            )));
        }
        Ok(Self { gray, mask, size })
    }

    fn mats(&self) -> Result<(Mat, Mat), VisionError> {
        let [w, h] = self.size.map(|v| v as i32);
        Ok((
            Mat::new_rows_cols_with_data(h, w, &self.gray)?.try_clone()?,
            Mat::new_rows_cols_with_data(h, w, &self.mask)?.try_clone()?,
        ))
    }

    /// Resampled by `factor` (below 1 shrinks) with area averaging, so that a shrunk image is
    /// the mean of what each new pixel covers rather than a sample of its detail; a new pixel
    /// holds data only where all it covers does. The new pixel (u, v) is centred on the old
    /// ((u + 0.5) / fx - 0.5, (v + 0.5) / fy - 0.5), with fx and fy the new size over the old.
    pub fn resized(&self, factor: f64) -> Result<Self, VisionError> {
        let size = self
            .size
            .map(|v| ((v as f64 * factor).round() as usize).max(1));
        let (gray, mask) = self.mats()?;
        let dsize = Size::new(size[0] as i32, size[1] as i32);
        let area_resized = |m: &Mat| -> Result<Mat, VisionError> {
            let mut out = Mat::default();
            opencv::imgproc::resize(m, &mut out, dsize, 0.0, 0.0, opencv::imgproc::INTER_AREA)?;
            Ok(out)
        };
        let small = area_resized(&gray)?;
        let mask = area_resized(&mask)?
            .data_bytes()?
            .iter()
            .map(|&m| if m == 255 { 255 } else { 0 })
            .collect();
        Self::new(small.data_bytes()?.to_vec(), mask, size)
    }

    /// The luma's standard deviation over the square of `radius` around (x, y), None where
    /// it leaves the image or its data.
    pub fn patch_sd(&self, x: usize, y: usize, radius: usize) -> Option<f64> {
        let [w, h] = self.size;
        if x < radius || y < radius || x + radius >= w || y + radius >= h {
            return None;
        }
        let (mut sum, mut sum2, mut n) = (0.0, 0.0, 0.0);
        for yy in y - radius..=y + radius {
            for xx in x - radius..=x + radius {
                let i = yy * w + xx;
                if self.mask[i] != 255 {
                    return None;
                }
                let v = f64::from(self.gray[i]);
                (sum, sum2, n) = (sum + v, sum2 + v * v, n + 1.0);
            }
        }
        Some((sum2 / n - (sum / n).powi(2)).max(0.0).sqrt())
    }

    /// The mask narrowed to texels whose square of `radius` around them (its data) varies
    /// by at least `min_sd` gray levels: a featureless stretch (ground beyond the imagery, a
    /// hazed far field) carries no structure, and in a template it only dilutes the score.
    pub fn textured(&self, radius: usize, min_sd: f64) -> Self {
        let [w, h] = self.size;
        // Integral images of data count, luma and its square.
        let mut sums = vec![[0f64; 3]; (w + 1) * (h + 1)];
        for y in 0..h {
            let mut row = [0f64; 3];
            for x in 0..w {
                let i = y * w + x;
                if self.mask[i] == 255 {
                    let v = f64::from(self.gray[i]);
                    row = [row[0] + 1.0, row[1] + v, row[2] + v * v];
                }
                let above = sums[y * (w + 1) + x + 1];
                sums[(y + 1) * (w + 1) + x + 1] =
                    [above[0] + row[0], above[1] + row[1], above[2] + row[2]];
            }
        }
        let mask = (0..w * h)
            .map(|i| {
                let (x, y) = (i % w, i / w);
                let (x0, y0) = (x.saturating_sub(radius), y.saturating_sub(radius));
                let (x1, y1) = ((x + radius + 1).min(w), (y + radius + 1).min(h));
                let at = |x: usize, y: usize| sums[y * (w + 1) + x];
                let [a, b, c, d] = [at(x1, y1), at(x0, y1), at(x1, y0), at(x0, y0)];
                let s: [f64; 3] = std::array::from_fn(|k| a[k] - b[k] - c[k] + d[k]);
                let sd = if s[0] > 1.0 {
                    (s[2] / s[0] - (s[1] / s[0]).powi(2)).max(0.0).sqrt()
                } else {
                    0.0
                };
                if self.mask[i] == 255 && sd >= min_sd {
                    255
                } else {
                    0
                }
            })
            .collect();
        Self {
            gray: self.gray.clone(),
            mask,
            size: self.size,
        }
    }

    /// The luma with each texel outside the data set to the data's mean, so that a
    /// correlation overhanging the data's edge meets no false edge there.
    pub fn filled(mut self) -> Self {
        let (sum, n) = self
            .gray
            .iter()
            .zip(&self.mask)
            .filter(|(_, &m)| m == 255)
            .fold((0u64, 0u64), |(s, n), (&g, _)| (s + u64::from(g), n + 1));
        if let Some(mean) = sum.checked_div(n) {
            let mean = mean as u8;
            for (g, &m) in self.gray.iter_mut().zip(&self.mask) {
                if m != 255 {
                    *g = mean;
                }
            }
        }
        self
    }

    /// Cut to the bounding box of its data, with the box's top-left pixel; None without data.
    pub fn cropped_to_data(&self) -> Option<(Self, [usize; 2])> {
        let [w, _] = self.size;
        let data = self.mask.iter().enumerate().filter(|(_, &m)| m == 255);
        let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
        for (i, _) in data {
            let (x, y) = (i % w, i / w);
            (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
        }
        (x0 <= x1 && y0 <= y1).then(|| (self.crop(x0, y0, x1 - x0 + 1, y1 - y0 + 1), [x0, y0]))
    }

    /// Bordered by `pad` pixels without data on every side, so that a template may overhang
    /// the data's edge (the luma there is the data's mean, as [`Self::filled`] gives).
    pub fn padded(&self, pad: usize) -> Self {
        let [w, h] = self.size;
        let (pw, ph) = (w + 2 * pad, h + 2 * pad);
        let mut out = Self {
            gray: vec![0; pw * ph],
            mask: vec![0; pw * ph],
            size: [pw, ph],
        };
        for y in 0..h {
            let (from, to) = (y * w, (y + pad) * pw + pad);
            out.gray[to..to + w].copy_from_slice(&self.gray[from..from + w]);
            out.mask[to..to + w].copy_from_slice(&self.mask[from..from + w]);
        }
        out.filled()
    }

    /// The `w` x `h` part whose top-left pixel is (`x0`, `y0`), which must lie inside.
    pub fn crop(&self, x0: usize, y0: usize, w: usize, h: usize) -> Self {
        let rows = (y0..y0 + h).flat_map(|y| y * self.size[0] + x0..y * self.size[0] + x0 + w);
        let (gray, mask) = rows.map(|i| (self.gray[i], self.mask[i])).unzip();
        Self {
            gray,
            mask,
            size: [w, h],
        }
    }
}

/// The parabola's vertex offset through three samples about the middle one, within half a
/// sample.
fn vertex_offset(before: f64, at: f64, after: f64) -> f64 {
    let curvature = before - 2.0 * at + after;
    if curvature < 0.0 {
        (0.5 * (before - after) / curvature).clamp(-0.5, 0.5)
    } else {
        0.0
    }
}

/// The template's zero-mean normalized correlation at every placement in the image. Its texels
/// without data take its data's mean, so they add nothing to the correlation's numerator:
/// one frequency-domain correlation where OpenCV's masked one takes several (and 4.6
/// binarizes an 8-bit mask in place). The image's variance is taken over the template's whole
/// box, which lowers every score of a sparse template alike.
fn correlation_map(image: &MaskedImage, template: &MaskedImage) -> Result<Mat, VisionError> {
    let [iw, ih] = image.size;
    let [tw, th] = template.size;
    if tw > iw || th > ih {
        return Err(VisionError::Input(format!(
            "a {tw}x{th} template does not fit a {iw}x{ih} image"
        )));
    }
    let (gray, _) = image.mats()?;
    let (templ, _) = template.clone().filled().mats()?;
    let mut score = Mat::default();
    opencv::imgproc::match_template(
        &gray,
        &templ,
        &mut score,
        opencv::imgproc::TM_CCOEFF_NORMED,
        &core::no_array(),
    )?;
    Ok(score)
}

/// The `max_peaks` highest correlation peaks of `template` in `image`, each at least
/// `suppress_px` (either axis) from every higher one, where at least `min_overlap` of the
/// template's data falls on the image's; highest first.
pub fn correlation_peaks(
    image: &MaskedImage,
    template: &MaskedImage,
    min_overlap: f64,
    max_peaks: usize,
    suppress_px: usize,
) -> Result<Vec<Peak>, VisionError> {
    let data: Vec<[usize; 2]> = (0..template.mask.len())
        .filter(|&i| template.mask[i] == 255)
        .map(|i| [i % template.size[0], i / template.size[0]])
        .collect();
    if data.is_empty() {
        return Ok(vec![]);
    }
    let score = correlation_map(image, template)?;
    let (w, h) = (score.cols() as usize, score.rows() as usize);
    let score = score.data_typed::<f32>()?;
    // Candidates: the local maxima (3 x 3), highest first.
    let local_maximum = |i: usize| {
        let (x, y) = (i % w, i / w);
        let v = score[i];
        v.is_finite()
            && (y.saturating_sub(1)..=(y + 1).min(h - 1)).all(|yy| {
                (x.saturating_sub(1)..=(x + 1).min(w - 1)).all(|xx| score[yy * w + xx] <= v)
            })
    };
    let mut order: Vec<usize> = (0..w * h).filter(|&i| local_maximum(i)).collect();
    order.sort_by(|&a, &b| score[b].total_cmp(&score[a]).then(a.cmp(&b)));
    let least = (min_overlap * data.len() as f64).ceil() as usize;
    let [iw, ih] = image.size;
    // The image's data counted over boxes (an integral image): a placement whose box holds
    // too little data cannot overlap enough, and is refused without the exact count.
    let mut counts = vec![0usize; (iw + 1) * (ih + 1)];
    for y in 0..ih {
        let mut row = 0;
        for x in 0..iw {
            row += usize::from(image.mask[y * iw + x] == 255);
            counts[(y + 1) * (iw + 1) + x + 1] = counts[y * (iw + 1) + x + 1] + row;
        }
    }
    let [tw, th] = template.size;
    let in_box = |x: usize, y: usize| {
        let at = |x: usize, y: usize| counts[y * (iw + 1) + x];
        at(x + tw, y + th) + at(x, y) - at(x, y + th) - at(x + tw, y)
    };
    let overlaps = |x: usize, y: usize| {
        in_box(x, y) >= least
            && data
                .iter()
                .filter(|[u, v]| image.mask[(y + v) * iw + x + u] == 255)
                .count()
                >= least
    };
    let mut peaks: Vec<Peak> = Vec::new();
    let mut kept: Vec<[usize; 2]> = Vec::new();
    for i in order {
        if peaks.len() == max_peaks {
            break;
        }
        let (x, y) = (i % w, i / w);
        if kept
            .iter()
            .any(|k| k[0].abs_diff(x) < suppress_px && k[1].abs_diff(y) < suppress_px)
            || !overlaps(x, y)
        {
            continue;
        }
        let at = |x: usize, y: usize| f64::from(score[y * w + x]);
        let dx = if x > 0 && x + 1 < w {
            vertex_offset(at(x - 1, y), at(x, y), at(x + 1, y))
        } else {
            0.0
        };
        let dy = if y > 0 && y + 1 < h {
            vertex_offset(at(x, y - 1), at(x, y), at(x, y + 1))
        } else {
            0.0
        };
        kept.push([x, y]);
        peaks.push(Peak {
            xy: [x as f64 + dx, y as f64 + dy],
            score: at(x, y),
        });
    }
    Ok(peaks)
}

/// Where the square patch of `radius` around the template's pixel `centre` lies in the image,
/// searched within `search_px` of `expected` (the image pixel it is predicted at): the
/// sub-pixel image position of the patch's centre and its correlation. None where the patch
/// leaves the template's data, the searched square leaves the image's, or the best placement
/// is on the search's edge (the patch may lie beyond it).
pub fn locate_patch(
    image: &MaskedImage,
    template: &MaskedImage,
    centre: [usize; 2],
    radius: usize,
    expected: [f64; 2],
    search_px: usize,
) -> Option<([f64; 2], f64)> {
    let [cx, cy] = centre;
    let [tw, th] = template.size;
    if cx < radius || cy < radius || cx + radius >= tw || cy + radius >= th {
        return None;
    }
    let side = 2 * radius + 1;
    let patch = template.crop(cx - radius, cy - radius, side, side);
    if patch.mask.iter().any(|&m| m != 255) {
        return None;
    }
    let reach = (search_px + radius) as f64;
    let (x0, y0) = (expected[0] - reach, expected[1] - reach);
    let (x0, y0) = (x0.round(), y0.round());
    let span = 2 * (search_px + radius) + 1;
    let [iw, ih] = image.size;
    if x0 < 0.0 || y0 < 0.0 || x0 as usize + span > iw || y0 as usize + span > ih {
        return None;
    }
    let around = image.crop(x0 as usize, y0 as usize, span, span);
    if around.mask.iter().any(|&m| m != 255) {
        return None;
    }
    let peaks = correlation_peaks(&around, &patch, 1.0, 1, 1).ok()?;
    let best = peaks.first()?;
    let last = (span - side) as f64;
    let on_edge = |v: f64| v <= 0.5 || v >= last - 0.5;
    if on_edge(best.xy[0]) || on_edge(best.xy[1]) {
        return None;
    }
    Some((
        [
            x0 + best.xy[0] + radius as f64,
            y0 + best.xy[1] + radius as f64,
        ],
        best.score,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A non-repeating test texture: hashed noise, each pixel the mean of a 2 x 2 block of it
    /// (so a correlation peak spans a few pixels, as on imagery), plus a gentle wave.
    fn pattern(w: usize, h: usize) -> Vec<u8> {
        let noise = |x: usize, y: usize| {
            let mut v = (x as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15)
                ^ (y as u64).wrapping_mul(0xc2b2_ae3d_27d4_eb4f);
            v ^= v >> 29;
            v = v.wrapping_mul(0xbf58_476d_1ce4_e5b9);
            v ^= v >> 32;
            (v % 160) as f64
        };
        (0..w * h)
            .map(|i| {
                let (x, y) = (i % w, i / w);
                let block =
                    (noise(x, y) + noise(x + 1, y) + noise(x, y + 1) + noise(x + 1, y + 1)) / 4.0;
                (50.0 + block + 20.0 * (0.05 * x as f64 + 0.03 * y as f64).sin()).clamp(0.0, 255.0)
                    as u8
            })
            .collect()
    }

    /// A template cut from the image at (37, 21), its corners masked off, is found there to
    /// a tenth of a pixel with a score near 1; a placement straddling the image's uncovered
    /// part is never a peak; and the second peak is at least the suppression away.
    #[test]
    fn a_cut_template_is_found_where_it_was_cut() {
        let (w, h) = (120, 90);
        let mut mask = vec![255u8; w * h];
        for y in 0..h {
            for x in 100..w {
                mask[y * w + x] = 0;
            }
        }
        let image = MaskedImage::new(pattern(w, h), mask, [w, h]).expect("sized");
        let (tw, th) = (30, 24);
        let mut template = image.crop(37, 21, tw, th);
        for y in 0..th {
            for x in 0..tw {
                if x + y < 6 {
                    template.mask[y * tw + x] = 0;
                }
            }
        }
        let peaks = correlation_peaks(&image, &template, 0.95, 2, 10).expect("peaks");
        assert_eq!(peaks.len(), 2);
        assert!(
            (peaks[0].xy[0] - 37.0).abs() < 0.1 && (peaks[0].xy[1] - 21.0).abs() < 0.1,
            "{peaks:?}"
        );
        // The image under the template's masked corners still counts in its variance.
        assert!(peaks[0].score > 0.98, "{:?}", peaks[0]);
        let gap = |a: &Peak, b: &Peak| (a.xy[0] - b.xy[0]).abs().max((a.xy[1] - b.xy[1]).abs());
        assert!(gap(&peaks[0], &peaks[1]) >= 9.5);
        assert!(peaks
            .iter()
            .all(|p| p.xy[0] + tw as f64 <= 100.0 + 0.05 * tw as f64));

        // A patch of the template, searched near where it is, is found at its true place.
        let (found, score) = locate_patch(
            &image,
            &template,
            [15, 12],
            5,
            [37.0 + 15.0 + 2.6, 21.0 + 12.0 - 1.8],
            6,
        )
        .expect("found");
        assert!(
            (found[0] - 52.0).abs() < 0.1 && (found[1] - 33.0).abs() < 0.1,
            "{found:?}"
        );
        assert!(score > 0.999);
        // Searched too far from it (9 pixels off, a search of 4), whatever is found there
        // correlates poorly.
        let elsewhere = locate_patch(&image, &template, [15, 12], 5, [52.0 + 9.0, 33.0], 4);
        assert!(
            elsewhere.is_none_or(|(_, score)| score < 0.5),
            "{elsewhere:?}"
        );
        // A patch over the template's masked corner is not used.
        assert!(locate_patch(&image, &template, [3, 3], 3, [40.0, 24.0], 4).is_none());
    }

    /// Shrinking by 2 averages each 2 x 2 block, and a block with any uncovered pixel is
    /// uncovered.
    #[test]
    fn shrinking_averages_and_keeps_data_only_where_all_was_data() {
        let image = MaskedImage::new(
            vec![10, 20, 100, 100, 30, 41, 100, 100],
            vec![255, 255, 255, 0, 255, 255, 255, 255],
            [4, 2],
        )
        .expect("sized");
        let small = image.resized(0.5).expect("resized");
        assert_eq!(small.size, [2, 1]);
        assert_eq!(small.gray[1], 100);
        assert!(
            (i32::from(small.gray[0]) - 25).abs() <= 1,
            "{:?}",
            small.gray
        );
        assert_eq!(small.mask, vec![255, 0]);
        assert!(MaskedImage::new(vec![0; 3], vec![0; 4], [2, 2]).is_err());
    }

    /// A flat half beside a textured half: only the textured half (and the flat texels
    /// within the radius of it) stays in the mask; filling puts the data's mean outside it.
    #[test]
    fn the_textured_mask_drops_featureless_ground() {
        let (w, h) = (20, 6);
        let gray: Vec<u8> = (0..w * h)
            .map(|i| {
                if i % w < 10 {
                    100
                } else {
                    100 + 30 * ((i % w + i / w) % 2) as u8
                }
            })
            .collect();
        let mut mask = vec![255u8; w * h];
        mask[0] = 0;
        let image = MaskedImage::new(gray, mask, [w, h]).expect("sized");
        let textured = image.textured(2, 3.0);
        for y in 0..h {
            for x in 0..w {
                let kept = textured.mask[y * w + x] == 255;
                assert_eq!(kept, x >= 8, "({x}, {y})");
            }
        }
        let (cut, origin) = textured.cropped_to_data().expect("data");
        assert_eq!((cut.size, origin), ([12, 6], [8, 0]));
        let padded = cut.padded(3);
        assert_eq!(padded.size, [18, 12]);
        assert_eq!(padded.mask.iter().filter(|&&m| m == 255).count(), 12 * 6);
        assert_eq!(padded.gray[3 * 18 + 3], cut.gray[0]);
        let mean = image.gray[1..].iter().map(|&g| u64::from(g)).sum::<u64>() / (w * h - 1) as u64;
        let filled = image.filled();
        assert_eq!(filled.gray[1], 100);
        assert_eq!(u64::from(filled.gray[0]), mean);
    }
}
