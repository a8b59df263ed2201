//! A rendered view: gray intensity, camera-frame depth and what each pixel sees.

use nalgebra::Vector3;
use vanspr_camera::Camera;

use crate::pose::ViewPose;

/// Label of a pixel where nothing was drawn.
pub const LABEL_NOTHING: u32 = 0;
/// Label of terrain under real imagery.
pub const LABEL_IMAGERY: u32 = 1;
/// Label of terrain outside the imagery's coverage.
pub const LABEL_NO_IMAGERY: u32 = 2;
/// Object k is labelled `LABEL_FIRST_OBJECT + k`.
pub const LABEL_FIRST_OBJECT: u32 = 3;

/// What a pixel sees.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PixelClass {
    /// Terrain with real imagery on it.
    Imagery,
    /// Terrain the imagery does not cover.
    NoImagery,
    /// Object k of the package.
    Object(u32),
    /// Nothing drawn, and the ray points above the local horizontal: sky.
    Sky,
    /// Nothing drawn below the horizon: beyond the world's edge.
    OffWorld,
}

impl PixelClass {
    /// The class as one byte for a mask image: sky 0, off-world 64, no imagery 128, object
    /// 192, imagery 255.
    pub fn mask_byte(self) -> u8 {
        match self {
            PixelClass::Sky => 0,
            PixelClass::OffWorld => 64,
            PixelClass::NoImagery => 128,
            PixelClass::Object(_) => 192,
            PixelClass::Imagery => 255,
        }
    }
}

/// One rendered view, row-major from the top-left pixel.
#[derive(Clone, Debug, PartialEq)]
pub struct View {
    /// The pose it was rendered from.
    pub pose: ViewPose,
    /// The ideal camera it was rendered through.
    pub camera: Camera,
    /// Intensity, 0-255.
    pub gray: Vec<u8>,
    /// Camera-frame z of the surface seen, metres; NaN where nothing is.
    pub depth_m: Vec<f32>,
    /// What was drawn: the `LABEL_*` constants.
    pub label: Vec<u32>,
}

impl View {
    pub(crate) fn new(
        pose: ViewPose,
        camera: Camera,
        gray: Vec<u8>,
        depth_m: Vec<f32>,
        label: Vec<u32>,
    ) -> Self {
        Self {
            pose,
            camera,
            gray,
            depth_m,
            label,
        }
    }

    /// Width and height, pixels.
    pub fn size(&self) -> [u32; 2] {
        self.camera.size
    }

    /// Whether any pixel sees imagery or an object: a render without either has nothing to
    /// match (a pose outside the world, or looking at the sky or past the imagery).
    pub fn sees_textured_world(&self) -> bool {
        self.label
            .iter()
            .any(|l| *l == LABEL_IMAGERY || *l >= LABEL_FIRST_OBJECT)
    }

    /// What pixel (column u, row v) sees.
    pub fn class(&self, u: u32, v: u32) -> PixelClass {
        let i = (v * self.camera.size[0] + u) as usize;
        match self.label[i] {
            LABEL_IMAGERY => PixelClass::Imagery,
            LABEL_NO_IMAGERY => PixelClass::NoImagery,
            LABEL_NOTHING => {
                let ray_cam = Vector3::new(
                    (u as f64 - self.camera.cu) / self.camera.fu,
                    (v as f64 - self.camera.cv) / self.camera.fv,
                    1.0,
                );
                if (self.pose.rot_cam_to_local * ray_cam).z < 0.0 {
                    PixelClass::Sky
                } else {
                    PixelClass::OffWorld
                }
            }
            object => PixelClass::Object(object - LABEL_FIRST_OBJECT),
        }
    }

    /// Every pixel's class as a mask byte ([`PixelClass::mask_byte`]).
    pub fn mask(&self) -> Vec<u8> {
        let [w, h] = self.camera.size;
        (0..h)
            .flat_map(|v| (0..w).map(move |u| (u, v)))
            .map(|(u, v)| self.class(u, v).mask_byte())
            .collect()
    }

    /// The local-frame point seen at pixel (u, v), from its depth; None where nothing is.
    pub fn back_project(&self, u: f64, v: f64) -> Option<Vector3<f64>> {
        let [w, h] = self.camera.size;
        let (c, r) = (u.round(), v.round());
        if c < 0.0 || r < 0.0 || c >= w as f64 || r >= h as f64 {
            return None;
        }
        let z = self.depth_m[(r as u32 * w + c as u32) as usize] as f64;
        if !z.is_finite() {
            return None;
        }
        let p_cam = Vector3::new(
            (u - self.camera.cu) / self.camera.fu * z,
            (v - self.camera.cv) / self.camera.fv * z,
            z,
        );
        Some(self.pose.eye_local_m + self.pose.rot_cam_to_local * p_cam)
    }
}
