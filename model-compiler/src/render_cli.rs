//! `vworld render`: one view of a package from a body pose, through the runtime's renderer,
//! written as PNG (gray, mask) and EXR (depth).

use std::path::Path;

use anyhow::{bail, Context, Result};
use nalgebra::Vector3;
use vanspr_geodesy::{Geodetic, LocalTangentFrame};
use vanspr_render::{BodyPose, RenderOptions, Renderer, View, ViewPose};
use vanspr_runlog::CameraSensor;

/// Parse `LAT,LON,H,ROLL,PITCH,YAW` (degrees, metres, degrees).
pub fn parse_pose(text: &str) -> Result<BodyPose> {
    let values: Vec<f64> = text
        .split(',')
        .map(|v| v.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--pose {text:?}: six comma-separated numbers expected"))?;
    let [lat, lon, h, roll, pitch, yaw] = values[..] else {
        bail!(
            "--pose {text:?}: six numbers expected (LAT,LON,H,ROLL,PITCH,YAW), got {}",
            values.len()
        )
    };
    if !(-90.0..=90.0).contains(&lat)
        || !(-180.0..=360.0).contains(&lon)
        || values.iter().any(|v| !v.is_finite())
    {
        bail!("--pose {text:?}: latitude must be within +-90 and every value finite");
    }
    Ok(BodyPose {
        position: Geodetic::from_degrees(lat, lon, h),
        rpy_rad: Vector3::new(roll, pitch, yaw).map(f64::to_radians),
    })
}

/// Render and write the outputs.
pub fn render(
    package: &Path,
    camera_yaml: &Path,
    pose: &str,
    out: &Path,
    depth: Option<&Path>,
    mask: Option<&Path>,
) -> Result<()> {
    for written in [Some(out), depth, mask].into_iter().flatten() {
        vanspr_files::refuse_replacing_inputs(written, &[package, camera_yaml])?;
    }
    let body = parse_pose(pose)?;
    let world = vanspr_world::World::open(package)?;
    let sensor = CameraSensor::read(camera_yaml)?;
    let camera = sensor.camera();
    let o = world.metadata.origin;
    let frame = LocalTangentFrame::new(Geodetic::from_degrees(o[0], o[1], o[2]));
    let view_pose = ViewPose::from_body(
        &frame,
        &body,
        &sensor.t_bs.rot_s_to_b,
        &sensor.t_bs.translation_m,
    );
    let mut renderer = Renderer::new(&world, &camera, RenderOptions::default())?;
    let view = renderer.render(&[view_pose])?.remove(0);
    let [w, h] = view.size();
    write_png(out, w, h, view.gray.clone())?;
    if let Some(path) = mask {
        write_png(path, w, h, view.mask())?;
    }
    if let Some(path) = depth {
        write_depth_exr(path, &view)?;
    }
    let seen = view.depth_m.iter().filter(|d| d.is_finite()).count();
    println!(
        "{}x{} view on {} written to {} ({:.0} % of pixels see the world)",
        w,
        h,
        renderer.adapter(),
        out.display(),
        100.0 * seen as f64 / (w * h) as f64
    );
    Ok(())
}

fn temporary(path: &Path) -> std::path::PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".partial");
    path.with_file_name(name)
}

fn write_png(path: &Path, w: u32, h: u32, pixels: Vec<u8>) -> Result<()> {
    let image = image::GrayImage::from_raw(w, h, pixels).context("pixel count")?;
    let tmp = temporary(path);
    image
        .save_with_format(&tmp, image::ImageFormat::Png)
        .with_context(|| format!("cannot write {}", path.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot write {}", path.display()))
}

fn write_depth_exr(path: &Path, view: &View) -> Result<()> {
    use exr::prelude::*;
    let [w, h] = view.size();
    let channels = SpecificChannels::build()
        .with_channel("Z")
        .with_pixel_fn(|p: Vec2<usize>| (view.depth_m[p.y() * w as usize + p.x()],));
    let image = Image::from_channels((w as usize, h as usize), channels);
    let tmp = temporary(path);
    image
        .write()
        .to_file(&tmp)
        .with_context(|| format!("cannot write {}", path.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot write {}", path.display()))
}
