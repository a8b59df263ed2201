//! The side-by-side picture of a matched frame, like the thesis's figures 5.7 and 5.28: the
//! real frame on the left, the render on the right, inliers joined in green and rejected
//! matches in red.

use nalgebra::Vector2;

use crate::frame::FrameMatches;
use crate::image_io::GrayImage;

const INLIER: [u8; 3] = [40, 220, 60];
const OUTLIER: [u8; 3] = [230, 40, 40];

fn line(image: &mut image::RgbImage, a: Vector2<f64>, b: Vector2<f64>, colour: [u8; 3]) {
    let steps = (b - a).abs().max().ceil().max(1.0) as usize;
    for k in 0..=steps {
        let p = a + (b - a) * (k as f64 / steps as f64);
        let (x, y) = (p.x.round(), p.y.round());
        if x >= 0.0 && y >= 0.0 && (x as u32) < image.width() && (y as u32) < image.height() {
            image.put_pixel(x as u32, y as u32, image::Rgb(colour));
        }
    }
}

/// Real frame | render (its intensity), with the matches drawn. Both must be the same size.
pub fn side_by_side(
    real: &GrayImage,
    render: &GrayImage,
    matches: &FrameMatches,
) -> Option<image::RgbImage> {
    let [w, h] = [render.width, render.height];
    let whole = |image: &GrayImage| image.pixels.len() == (w * h) as usize;
    if [real.width, real.height] != [w, h] || !whole(real) || !whole(render) {
        return None;
    }
    let mut out = image::RgbImage::new(2 * w, h);
    for (i, (r, s)) in real.pixels.iter().zip(&render.pixels).enumerate() {
        let (x, y) = (i as u32 % w, i as u32 / w);
        out.put_pixel(x, y, image::Rgb([*r; 3]));
        out.put_pixel(x + w, y, image::Rgb([*s; 3]));
    }
    let shift = Vector2::new(w as f64, 0.0);
    for (real_px, synthetic_px) in &matches.outliers {
        line(&mut out, *real_px, synthetic_px + shift, OUTLIER);
    }
    for c in &matches.inliers {
        line(&mut out, c.real_px, c.synthetic_px + shift, INLIER);
    }
    Some(out)
}
