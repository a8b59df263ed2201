//! A frame rectified to the ground: resampled onto a north-up grid of the local frame's
//! horizontal plane at the terrain's height, through a camera pose. A lost aircraft still
//! knows its attitude and height well; seen so, its frame looks like the orthoimagery, at the
//! orthoimagery's scale, whatever the camera's obliquity, and can be matched against a map
//! index of it.

use nalgebra::{Matrix3, Vector2, Vector3};
use vanspr_camera::Camera;

/// A frame resampled onto the ground plane.
#[derive(Clone, Debug, PartialEq)]
pub struct GroundView {
    /// Luma, row-major from the north-west.
    pub gray: Vec<u8>,
    /// 255 where the texel's ground point is in the frame (eroded off its edges).
    pub mask: Vec<u8>,
    /// Width and height, texels.
    pub size: [usize; 2],
    /// Local north of the top edge, metres.
    pub north_m: f64,
    /// Local east of the left edge, metres.
    pub west_m: f64,
    /// Texel size, metres.
    pub texel_m: f64,
    /// The plane's local down coordinate, metres.
    pub ground_down_m: f64,
    /// The frame pixel (distorted) each texel centre was sampled at, NaN outside the frame.
    frame_px: Vec<[f32; 2]>,
}

/// Rays longer than this many times the height above the plane are not rectified: beyond
/// them the frame's texels stretch along the view past any use.
pub const MAX_RANGE_PER_HEIGHT: f64 = 4.0;
/// A mask keeps texels this far from the frame's edge, texels.
const EDGE_TEXELS: usize = 8;

impl GroundView {
    /// The local north and east of texel (x, y)'s centre (OpenCV pixel convention).
    pub fn ground_ne_m(&self, px: &Vector2<f64>) -> [f64; 2] {
        [
            self.north_m - (px.y + 0.5) * self.texel_m,
            self.west_m + (px.x + 0.5) * self.texel_m,
        ]
    }

    /// The frame pixel that sees a (sub-texel) point of the view: the bilinear mean of the
    /// four surrounding texel centres' frame pixels; None outside, or where any of them is.
    pub fn frame_px_of(&self, px: &Vector2<f64>) -> Option<Vector2<f64>> {
        let [w, h] = self.size;
        let (x0, y0) = (px.x.floor(), px.y.floor());
        if x0 < 0.0 || y0 < 0.0 || x0 + 1.0 >= w as f64 || y0 + 1.0 >= h as f64 {
            return None;
        }
        let (fx, fy) = (px.x - x0, px.y - y0);
        let (x0, y0) = (x0 as usize, y0 as usize);
        let at = |x: usize, y: usize| {
            let [u, v] = self.frame_px[y * w + x];
            (u.is_finite() && v.is_finite()).then(|| Vector2::new(f64::from(u), f64::from(v)))
        };
        let (a, b, c, d) = (
            at(x0, y0)?,
            at(x0 + 1, y0)?,
            at(x0, y0 + 1)?,
            at(x0 + 1, y0 + 1)?,
        );
        Some((a * (1.0 - fx) + b * fx) * (1.0 - fy) + (c * (1.0 - fx) + d * fx) * fy)
    }
}

/// Where the ray of the distorted pixel `px` from the camera meets the plane at local down
/// `ground_down_m`: local north, east; None above the horizon or beyond `max_range_m`.
pub fn ground_point(
    camera: &Camera,
    eye_local_m: &Vector3<f64>,
    rot_cam_to_local: &Matrix3<f64>,
    ground_down_m: f64,
    px: &Vector2<f64>,
    max_range_m: f64,
) -> Option<[f64; 2]> {
    ray_meets_plane(
        eye_local_m,
        &(rot_cam_to_local * camera.ray(px)?),
        ground_down_m,
        max_range_m,
    )
}

/// Where the unit ray `ray_local` from `eye_local_m` meets the plane at local down
/// `ground_down_m`: local north, east; None above the horizon or beyond `max_range_m`.
pub fn ray_meets_plane(
    eye_local_m: &Vector3<f64>,
    ray_local: &Vector3<f64>,
    ground_down_m: f64,
    max_range_m: f64,
) -> Option<[f64; 2]> {
    let ray = ray_local;
    let drop = ground_down_m - eye_local_m.z;
    if ray.z <= 1e-6 || drop <= 0.0 {
        return None;
    }
    let range = drop / ray.z;
    (range <= max_range_m).then(|| {
        let p = eye_local_m + ray * range;
        [p.x, p.y]
    })
}

/// The frame `gray` (as `camera` sees it, distorted) from the pose (`eye_local_m`,
/// `rot_cam_to_local`) on the ground plane at `ground_down_m`, `texel_m` a texel, over the part
/// of the frame whose rays reach the plane within `MAX_RANGE_PER_HEIGHT` heights, at most
/// `max_side` texels a side (the part nearest the camera kept). None where no ray reaches it.
pub fn rectify(
    gray: &[u8],
    camera: &Camera,
    eye_local_m: &Vector3<f64>,
    rot_cam_to_local: &Matrix3<f64>,
    ground_down_m: f64,
    texel_m: f64,
    max_side: usize,
) -> Option<GroundView> {
    let [w, h] = camera.size.map(|s| s as usize);
    if gray.len() != w * h || texel_m.is_nan() || texel_m <= 0.0 {
        return None;
    }
    let height = ground_down_m - eye_local_m.z;
    let max_range = MAX_RANGE_PER_HEIGHT * height;
    // The footprint: the ground points of a grid of the frame's pixels.
    let step = 16;
    let mut footprint: Vec<[f64; 2]> = Vec::new();
    for v in (0..h).step_by(step).chain([h - 1]) {
        for u in (0..w).step_by(step).chain([w - 1]) {
            let px = Vector2::new(u as f64, v as f64);
            if let Some(p) = ground_point(
                camera,
                eye_local_m,
                rot_cam_to_local,
                ground_down_m,
                &px,
                max_range,
            ) {
                footprint.push(p);
            }
        }
    }
    if footprint.len() < 4 {
        return None;
    }
    let bound = |k: usize, f: fn(f64, f64) -> f64, start: f64| {
        footprint.iter().map(|p| p[k]).fold(start, f)
    };
    let (mut n0, mut n1) = (
        bound(0, f64::min, f64::INFINITY),
        bound(0, f64::max, f64::NEG_INFINITY),
    );
    let (mut e0, mut e1) = (
        bound(1, f64::min, f64::INFINITY),
        bound(1, f64::max, f64::NEG_INFINITY),
    );
    // Too large a footprint keeps the side nearest the eye.
    let side_m = max_side as f64 * texel_m;
    let clip = |lo: &mut f64, hi: &mut f64, eye: f64| {
        if *hi - *lo > side_m {
            let centre = eye.clamp(*lo + side_m / 2.0, *hi - side_m / 2.0);
            *lo = centre - side_m / 2.0;
            *hi = centre + side_m / 2.0;
        }
    };
    clip(&mut n0, &mut n1, eye_local_m.x);
    clip(&mut e0, &mut e1, eye_local_m.y);
    let (tw, th) = (
        (((e1 - e0) / texel_m).ceil() as usize).max(1),
        (((n1 - n0) / texel_m).ceil() as usize).max(1),
    );
    let rot_local_to_cam = rot_cam_to_local.transpose();
    let mut out = GroundView {
        gray: vec![0; tw * th],
        mask: vec![0; tw * th],
        size: [tw, th],
        north_m: n1,
        west_m: e0,
        texel_m,
        ground_down_m,
        frame_px: vec![[f32::NAN; 2]; tw * th],
    };
    let sample = |u: f64, v: f64| -> Option<f64> {
        if u < 0.0 || v < 0.0 || u > (w - 1) as f64 || v > (h - 1) as f64 {
            return None;
        }
        let (x0, y0) = (u.floor() as usize, v.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
        let (fx, fy) = (u - x0 as f64, v - y0 as f64);
        let g = |x: usize, y: usize| f64::from(gray[y * w + x]);
        Some(
            (g(x0, y0) * (1.0 - fx) + g(x1, y0) * fx) * (1.0 - fy)
                + (g(x0, y1) * (1.0 - fx) + g(x1, y1) * fx) * fy,
        )
    };
    let mut inside = vec![false; tw * th];
    for y in 0..th {
        for x in 0..tw {
            let [north, east] = out.ground_ne_m(&Vector2::new(x as f64, y as f64));
            let p = Vector3::new(north, east, ground_down_m);
            if (p - eye_local_m).norm() > max_range {
                continue;
            }
            let Some(px) = camera.project(&(rot_local_to_cam * (p - eye_local_m))) else {
                continue;
            };
            if let Some(value) = sample(px.x, px.y) {
                let i = y * tw + x;
                out.gray[i] = value.round() as u8;
                out.frame_px[i] = [px.x as f32, px.y as f32];
                inside[i] = true;
            }
        }
    }
    out.mask = square_eroded(&inside, tw, th, EDGE_TEXELS);
    Some(out)
}

/// A mask (row-major, `width` x `height`) eroded by a square: 255 where every texel within
/// `radius` along both axes is `inside` (and the square lies in the image), else 0. A
/// descriptor whose support straddles the edge of what was seen would describe the edge.
pub fn square_eroded(inside: &[bool], width: usize, height: usize, radius: usize) -> Vec<u8> {
    let e = radius;
    let mut rows = vec![false; width * height];
    for y in 0..height {
        for x in e..width.saturating_sub(e) {
            rows[y * width + x] = (x - e..=x + e).all(|xx| inside[y * width + xx]);
        }
    }
    let mut mask = vec![0; width * height];
    for y in e..height.saturating_sub(e) {
        for x in 0..width {
            if (y - e..=y + e).all(|yy| rows[yy * width + x]) {
                mask[y * width + x] = 255;
            }
        }
    }
    mask
}

#[cfg(test)]
mod tests {
    use super::*;

    fn nadir_camera() -> (Camera, Matrix3<f64>) {
        let camera = Camera {
            fu: 400.0,
            fv: 400.0,
            cu: 199.5,
            cv: 149.5,
            k: [-0.1, 0.02, 0.0],
            p: [0.0, 0.0],
            size: [400, 300],
        };
        // Camera z down, x east, y south: image up is north.
        let rot = Matrix3::from_columns(&[Vector3::y(), -Vector3::x(), Vector3::z()]);
        (camera, rot)
    }

    /// A ground texel's frame pixel projects back onto the texel's own ground point, through
    /// the distortion: the rectification is the camera's geometry, exactly. A straight-down
    /// camera 400 m above the plane with a 400 px focal length sees 1 m per pixel at its
    /// centre.
    #[test]
    fn every_rectified_texel_comes_from_the_pixel_that_sees_its_ground_point() {
        let (camera, rot) = nadir_camera();
        let gray: Vec<u8> = (0..400 * 300).map(|i| (i % 251) as u8).collect();
        let eye = Vector3::new(100.0, -50.0, -500.0);
        let view = rectify(&gray, &camera, &eye, &rot, -100.0, 1.0, 2048).expect("rectified");
        let [w, h] = view.size;
        // About the frame's own size at 1 m (barrel distortion widens the edges a little).
        assert!(
            (380..480).contains(&w) && (280..360).contains(&h),
            "{w} x {h}"
        );
        let mut checked = 0;
        for y in (0..h).step_by(7) {
            for x in (0..w).step_by(7) {
                let texel = Vector2::new(x as f64, y as f64);
                let Some(px) = view.frame_px_of(&texel) else {
                    continue;
                };
                let [n, e] = view.ground_ne_m(&texel);
                let seen =
                    ground_point(&camera, &eye, &rot, -100.0, &px, 1e9).expect("on the ground");
                assert!(
                    (seen[0] - n).abs() < 1e-3 && (seen[1] - e).abs() < 1e-3,
                    "{texel:?}: {seen:?} vs {n}, {e}"
                );
                checked += 1;
            }
        }
        assert!(checked > 2000, "{checked}");
        // Masked texels are all inside the frame.
        assert!(view
            .mask
            .iter()
            .enumerate()
            .filter(|(_, m)| **m == 255)
            .all(|(i, _)| {
                view.frame_px_of(&Vector2::new((i % w) as f64, (i / w) as f64))
                    .is_some()
            }));
    }

    /// Erosion keeps a texel only where everything within the radius is inside: a square of
    /// side 40 keeps a square of side 40 - 2 x 8 at its middle.
    #[test]
    fn erosion_keeps_the_middle_of_what_was_seen() {
        let (w, h) = (64, 64);
        let inside: Vec<bool> = (0..w * h)
            .map(|i| (12..52).contains(&(i % w)) && (10..50).contains(&(i / w)))
            .collect();
        let mask = square_eroded(&inside, w, h, 8);
        let kept: Vec<(usize, usize)> = (0..w * h)
            .filter(|i| mask[*i] == 255)
            .map(|i| (i % w, i / w))
            .collect();
        assert_eq!(kept.len(), 24 * 24);
        assert!(kept
            .iter()
            .all(|&(x, y)| (20..44).contains(&x) && (18..42).contains(&y)));
    }

    /// A camera looking up, or a plane above the eye, rectifies nothing.
    #[test]
    fn no_ground_no_view() {
        let (camera, rot) = nadir_camera();
        let gray = vec![0u8; 400 * 300];
        let eye = Vector3::new(0.0, 0.0, -500.0);
        assert!(rectify(&gray, &camera, &eye, &(-rot), -100.0, 1.0, 512).is_none());
        assert!(rectify(&gray, &camera, &eye, &rot, -600.0, 1.0, 512).is_none());
    }
}
