//! A photo of an object into its package texture: lens distortion removed through the photo
//! camera's plumb-bob model (the runtime's camera model, `vanspr_camera`), then luma, then
//! downsampled to the stated longest side with a filter whose support scales with the step
//! (the image crate's triangle filter), so detail finer than a texel averages away instead of
//! aliasing.

use std::path::Path;

use crate::BuildError;

use image::imageops::FilterType;
use image::{GrayImage, Luma};
use nalgebra::Vector2;
use vanspr_camera::Camera;
use vanspr_world::metadata::PhotoCamera;

/// The longest side of a texture when the manifest states none (the thesis's 800 x 600).
pub const DEFAULT_TEXTURE_PX: u32 = 800;

/// The photo at `path` as a texture: undistorted through `camera` when given (onto the ideal
/// pinhole of the same intrinsics, so the texture coordinates of the undistorted photo
/// apply), Rec. 601 luma, at most `max_px` on its longest side; with the CRC-32 of the file's
/// bytes, read once for both. Errors name the file.
pub fn photo_texture(
    path: &Path,
    camera: Option<&PhotoCamera>,
    max_px: u32,
) -> Result<(GrayImage, u32), BuildError> {
    let named = |m: String| BuildError::source(path, m);
    if max_px == 0 {
        return Err(named("texture_px must be at least 1".into()));
    }
    let bytes = vanspr_files::read_regular(path).map_err(|e| named(e.to_string()))?;
    let crc = crc32fast::hash(&bytes);
    let photo = image::load_from_memory(&bytes)
        .map_err(|e| named(format!("not a readable image: {e}")))?
        .to_rgb8();
    let (w, h) = photo.dimensions();
    let luma = GrayImage::from_fn(w, h, |x, y| {
        let [r, g, b] = photo.get_pixel(x, y).0.map(f64::from);
        Luma([(0.299 * r + 0.587 * g + 0.114 * b)
            .round()
            .clamp(0.0, 255.0) as u8])
    });
    let undistorted = match camera {
        Some(c) => {
            let values = [c.fx, c.fy, c.cx, c.cy, c.k1, c.k2, c.p1, c.p2, c.k3];
            if values.iter().any(|v| !v.is_finite()) || c.fx <= 0.0 || c.fy <= 0.0 {
                return Err(named(format!(
                    "photo_camera must be finite with positive focal lengths: {c:?}"
                )));
            }
            undistort(&luma, &camera_of(c, w, h))
        }
        None => luma,
    };
    let scale = (max_px as f64 / w.max(h) as f64).min(1.0);
    let (tw, th) = (
        ((w as f64 * scale).round() as u32).max(1),
        ((h as f64 * scale).round() as u32).max(1),
    );
    let texture = if (tw, th) == (w, h) {
        undistorted
    } else {
        image::imageops::resize(&undistorted, tw, th, FilterType::Triangle)
    };
    Ok((texture, crc))
}

fn camera_of(c: &PhotoCamera, w: u32, h: u32) -> Camera {
    Camera {
        fu: c.fx,
        fv: c.fy,
        cu: c.cx,
        cv: c.cy,
        k: [c.k1, c.k2, c.k3],
        p: [c.p1, c.p2],
        size: [w, h],
    }
}

/// Each pixel of the ideal image looks up where the lens put it, bilinearly; pixels that
/// fall outside the photo take the nearest edge.
fn undistort(photo: &GrayImage, camera: &Camera) -> GrayImage {
    let (w, h) = photo.dimensions();
    let at = |x: i64, y: i64| {
        photo
            .get_pixel(
                x.clamp(0, w as i64 - 1) as u32,
                y.clamp(0, h as i64 - 1) as u32,
            )
            .0[0] as f64
    };
    GrayImage::from_fn(w, h, |u, v| {
        let xn = Vector2::new(
            (u as f64 - camera.cu) / camera.fu,
            (v as f64 - camera.cv) / camera.fv,
        );
        let xd = camera.distort_normalized(&xn);
        let (sx, sy) = (camera.fu * xd.x + camera.cu, camera.fv * xd.y + camera.cv);
        let (x0, y0) = (sx.floor(), sy.floor());
        let (fx, fy) = (sx - x0, sy - y0);
        let (x0, y0) = (x0 as i64, y0 as i64);
        let value = (at(x0, y0) * (1.0 - fx) + at(x0 + 1, y0) * fx) * (1.0 - fy)
            + (at(x0, y0 + 1) * (1.0 - fx) + at(x0 + 1, y0 + 1) * fx) * fy;
        Luma([value.round().clamp(0.0, 255.0) as u8])
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The thesis's lens (table 4.4) on a 600 x 400 photo of a grid of dark dots: distorted
    /// by the forward model, then undistorted, every dot's centroid comes back to its ideal
    /// pixel within a tenth of a pixel, though the lens moved the corner dots by tens.
    #[test]
    fn undistortion_puts_the_lens_displaced_dots_back() {
        let lens = PhotoCamera {
            fx: 700.0,
            fy: 700.0,
            cx: 299.5,
            cy: 199.5,
            k1: -0.173620,
            k2: 0.206130,
            p1: 0.001160,
            p2: 0.000014,
            k3: 0.0,
        };
        let camera = camera_of(&lens, 600, 400);
        let dots: Vec<(f64, f64)> = (0..5)
            .flat_map(|i| (0..4).map(move |j| (60.0 + 120.0 * i as f64, 50.0 + 100.0 * j as f64)))
            .collect();
        let ideal = |u: f64, v: f64| {
            dots.iter()
                .map(|(du, dv)| {
                    let d2 = (u - du).powi(2) + (v - dv).powi(2);
                    200.0 * (-d2 / (2.0 * 4.0f64.powi(2))).exp()
                })
                .sum::<f64>()
        };
        // The photo: each distorted pixel shows the ideal scene at its undistorted position.
        let distorted = GrayImage::from_fn(600, 400, |x, y| {
            let ideal_px = camera
                .undistort(&Vector2::new(x as f64, y as f64))
                .expect("undistorts");
            Luma([(240.0 - ideal(ideal_px.x, ideal_px.y)).clamp(0.0, 255.0) as u8])
        });
        let dir = tempfile::tempdir().expect("dir");
        let path = dir.path().join("photo.png");
        distorted.save(&path).expect("save");
        let texture = photo_texture(&path, Some(&lens), 600).expect("texture").0;
        let raw = photo_texture(&path, None, 600).expect("texture").0;
        let centroid = |img: &GrayImage, (du, dv): (f64, f64)| {
            let (mut s, mut su, mut sv) = (0.0, 0.0, 0.0);
            for y in (dv as i64 - 15).max(0)..(dv as i64 + 16).min(400) {
                for x in (du as i64 - 15).max(0)..(du as i64 + 16).min(600) {
                    let weight =
                        (240.0 - img.get_pixel(x as u32, y as u32).0[0] as f64 - 20.0).max(0.0);
                    s += weight;
                    su += weight * x as f64;
                    sv += weight * y as f64;
                }
            }
            (su / s, sv / s)
        };
        let corner = centroid(&raw, dots[0]);
        assert!(
            (corner.0 - dots[0].0).hypot(corner.1 - dots[0].1) > 5.0,
            "the lens moved the corner dot: {corner:?}"
        );
        for dot in &dots {
            let (u, v) = centroid(&texture, *dot);
            assert!(
                (u - dot.0).hypot(v - dot.1) < 0.1,
                "{dot:?} came back to ({u}, {v})"
            );
        }
    }

    #[test]
    fn the_texture_is_downsampled_to_its_longest_side_and_bad_input_is_named() {
        let dir = tempfile::tempdir().expect("dir");
        let path = dir.path().join("wide.png");
        image::RgbImage::from_pixel(1000, 500, image::Rgb([255, 0, 0]))
            .save(&path)
            .expect("save");
        let texture = photo_texture(&path, None, 800).expect("texture").0;
        assert_eq!(texture.dimensions(), (800, 400));
        assert!(
            texture.pixels().all(|p| p.0[0] == 76),
            "luma of pure red is 0.299 x 255"
        );
        assert_eq!(
            photo_texture(&path, None, 2000).expect("t").0.dimensions(),
            (1000, 500)
        );
        let text = dir.path().join("notes.png");
        std::fs::write(&text, "not an image").expect("write");
        let err = photo_texture(&text, None, 800)
            .expect_err("refused")
            .to_string();
        assert!(
            err.contains("notes.png") && err.contains("not a readable image"),
            "{err}"
        );
    }
}
