//! Camera frames rendered from a truth world that differs from the model world the filter is
//! given (the frozen difficulty defaults).
//!
//! The truth world is the model package changed as the real world differs from a map: its
//! terrain lowered or raised by a correlated bias of 2-5 m, with the relief below 30 m that the
//! model's grid averages away (`crate::relief`), its orthoimage displaced against
//! the terrain (sigma 2 m per axis), and about a tenth of its objects moved, removed or
//! added. A truth frame is rendered through its own path: the true camera pose comes from
//! the ECEF trajectory and the true (misaligned) mount, not from the filter's NED body pose;
//! the terrain is shaded toward the flight's sun; the view is supersampled 2 x 2, with a
//! margin, and resampled through the real lens's distortion (table 4.4) by a precomputed
//! undistortion map; then gain, gamma, vignetting, optical blur, auto-exposure and noise.
//! Objects cast shadows on the terrain (`crate::shadows`). What it shares with the runtime
//! is the rasterizer, whose geometry is tested against an independent ray cast
//! (crates/render/tests/geometry.rs).

use std::path::Path;

use nalgebra::Vector2;
use rand_chacha::rand_core::Rng;
use rand_chacha::ChaCha8Rng;
use vanspr_camera::Camera;
use vanspr_geodesy::{Geodetic, LocalTangentFrame};
use vanspr_render::{RenderOptions, Renderer, ViewPose};
use vanspr_runlog::FrameRef;
use vanspr_world::World;

use crate::appearance::{change_appearance, AppearanceChange};
use crate::latency::LatencyModel;
use crate::profile::FlightProfile;
use crate::relief::{ReliefField, SubGridRelief};
use crate::rig::CameraRig;
use crate::SimError;
use crate::{standard_normal, uniform};

/// How the truth world differs from the model (frozen defaults: [`WorldErrors::frozen`]).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct WorldErrors {
    /// The magnitude of the terrain's bias is drawn uniformly from this range, metres, with
    /// a random sign.
    pub dem_bias_range_m: [f64; 2],
    /// Amplitude of the bias's variation across the world, metres.
    pub dem_bias_variation_m: f64,
    /// Wavelength of that variation, metres.
    pub dem_bias_wavelength_m: f64,
    /// Orthoimage displacement, sigma per axis, metres.
    pub ortho_shift_sigma_m: f64,
    /// Fraction of objects moved, removed or added.
    pub object_change_fraction: f64,
    /// The truth's relief below the model's 30 m grid.
    pub relief: SubGridRelief,
    /// How the ground's appearance differs from the orthoimage.
    pub appearance: AppearanceChange,
}

impl WorldErrors {
    /// The frozen defaults.
    pub fn frozen() -> Self {
        Self {
            dem_bias_range_m: [2.0, 5.0],
            dem_bias_variation_m: 1.5,
            dem_bias_wavelength_m: 1500.0,
            ortho_shift_sigma_m: 2.0,
            object_change_fraction: 0.1,
            // The model's elevation is the truth averaged to 30 m: the truth carries
            // the relief that a 30 m grid averages away.
            relief: SubGridRelief::measured(),
            // Measured against the real gap (tests/truth_frames.rs): with gain, gamma, shift
            // and noise alone a truth frame matched its render with 0.27-0.36 inliers per
            // frame keypoint, the real Brighton photos their world with 0.01-0.075.
            appearance: AppearanceChange {
                changed_area_fraction: 0.35,
                changed_radius_m: [10.0, 40.0],
                gamma_log_amplitude: 0.5,
                gamma_wavelength_m: 400.0,
                texel_noise_sd: 16.0,
            },
        }
    }
}

/// What the camera and its electronics do to a frame.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct ImageDefects {
    /// Gain range (uniform, per flight).
    pub gain_range: [f64; 2],
    /// Gamma range (uniform, per flight).
    pub gamma_range: [f64; 2],
    /// Relative fall-off at the image corners.
    pub vignetting: f64,
    /// Optical blur, Gaussian sigma, pixels.
    pub blur_sigma_px: f64,
    /// Sensor noise, standard deviation, grey levels.
    pub noise_sd: f64,
    /// Auto-exposure target mean, grey levels.
    pub exposure_target: f64,
    /// Sky brightness, grey levels.
    pub sky: f64,
}

impl ImageDefects {
    /// The frozen defaults.
    pub fn frozen() -> Self {
        Self {
            gain_range: [0.8, 1.2],
            gamma_range: [0.8, 1.25],
            vignetting: 0.25,
            blur_sigma_px: 0.6,
            noise_sd: 2.5,
            exposure_target: 110.0,
            sky: 215.0,
        }
    }
}

/// Everything that shapes the simulated frames.
#[derive(Clone, Debug)]
pub struct FrameSimSpec {
    /// The camera.
    pub rig: CameraRig,
    /// Stamp latency.
    pub latency: LatencyModel,
    /// Truth-world differences.
    pub world: WorldErrors,
    /// Camera defects.
    pub image: ImageDefects,
    /// Sun elevation range (uniform per flight), degrees; azimuth is uniform.
    pub sun_elevation_deg: [f64; 2],
    /// Objects cast shadows on the terrain (`crate::shadows`).
    pub cast_shadows: bool,
}

impl FrameSimSpec {
    /// The frozen defaults, thesis camera at 3 fps.
    pub fn frozen() -> Self {
        Self {
            rig: CameraRig::thesis(),
            latency: LatencyModel::thesis(),
            world: WorldErrors::frozen(),
            image: ImageDefects::frozen(),
            sun_elevation_deg: [25.0, 65.0],
            cast_shadows: true,
        }
    }

    /// A stable text of the difficulty settings and of the simulation's revision, for hashing
    /// into bench results and suite caches.
    pub fn describe(&self) -> String {
        format!(
            "revision {SIMULATION_REVISION}|{:?}|{:?}|{:?}|{:?}|{:?}|{:?}|{:?}|shadows {}",
            self.world,
            self.image,
            self.sun_elevation_deg,
            self.latency,
            self.rig.camera,
            self.rig.misalignment_rad,
            self.rig.nominal_mount,
            self.cast_shadows
        )
    }
}

/// How this flight's truth world and camera were drawn.
#[derive(Clone, Debug, PartialEq)]
pub struct TruthDraw {
    /// Terrain bias at the world's origin (truth = model + bias, up positive), metres.
    pub dem_bias_m: f64,
    /// Orthoimage displacement (truth = model + shift), north and east, metres.
    pub ortho_shift_ne_m: [f64; 2],
    /// Objects moved, removed and added.
    pub objects_changed: [usize; 3],
    /// Gain and gamma.
    pub gain_gamma: [f64; 2],
    /// Toward the sun, NED.
    pub sun_toward_ned: [f64; 3],
}

fn between(rng: &mut ChaCha8Rng, range: [f64; 2]) -> f64 {
    range[0] + (range[1] - range[0]) * uniform(rng)
}

/// Raised whenever the same settings would simulate different frames (a new draw, a fixed
/// bug), so that no cache or comparison mistakes the old frames for the new. 2: the relief
/// below the model's grid; 3: light Dryden turbulence by default.
const SIMULATION_REVISION: u32 = 3;

/// The ChaCha stream the truth's relief draws on (the flight's draws are on stream 0).
const RELIEF_STREAM: u64 = 7;

/// Move, remove or add beside (15-30 m away, the same shape) a fraction of the truth's
/// objects, a third each, every object riding on the biased terrain; how many were moved,
/// removed and added.
fn change_objects(
    truth: &mut World,
    fraction: f64,
    bias_down: &dyn Fn(f64, f64) -> f64,
    rng: &mut ChaCha8Rng,
) -> [usize; 3] {
    let mut changed = [0usize; 3];
    let mut kept_info = Vec::new();
    let mut kept_mesh = Vec::new();
    let mut kept_texture = Vec::new();
    let textures = std::mem::take(&mut truth.object_textures);
    for ((mut info, mesh), texture) in truth
        .metadata
        .objects
        .drain(..)
        .zip(truth.objects.drain(..))
        .zip(textures.into_iter().chain(std::iter::repeat(None)))
    {
        info.center_ned_m[2] += bias_down(info.center_ned_m[0], info.center_ned_m[1]);
        let draw = uniform(rng);
        let f = fraction;
        if draw < f / 3.0 {
            changed[1] += 1;
            continue;
        }
        if draw < 2.0 * f / 3.0 {
            let (r, a) = (
                3.0 + 7.0 * uniform(rng),
                uniform(rng) * std::f64::consts::TAU,
            );
            info.center_ned_m[0] += r * a.cos();
            info.center_ned_m[1] += r * a.sin();
            changed[0] += 1;
        }
        if draw > 1.0 - f / 3.0 {
            let mut twin = info.clone();
            let (r, a) = (
                15.0 + 15.0 * uniform(rng),
                uniform(rng) * std::f64::consts::TAU,
            );
            twin.center_ned_m[0] += r * a.cos();
            twin.center_ned_m[1] += r * a.sin();
            twin.spec.name = format!("{}-added", info.spec.name);
            kept_info.push(twin);
            kept_mesh.push(mesh.clone());
            kept_texture.push(texture.clone());
            changed[2] += 1;
        }
        kept_info.push(info);
        kept_mesh.push(mesh);
        kept_texture.push(texture);
    }
    truth.metadata.objects = kept_info;
    truth.objects = kept_mesh;
    truth.object_textures = kept_texture;
    changed
}

/// The truth world: the model changed by `errors`.
pub fn truth_world(
    model: &World,
    errors: &WorldErrors,
    rng: &mut ChaCha8Rng,
) -> Result<(World, TruthDraw), vanspr_world::PackageError> {
    let mut truth = model.clone();
    let sign = if uniform(rng) < 0.5 { -1.0 } else { 1.0 };
    let bias0 = sign * between(rng, errors.dem_bias_range_m);
    let (phase_n, phase_e) = (
        uniform(rng) * std::f64::consts::TAU,
        uniform(rng) * std::f64::consts::TAU,
    );
    let k = std::f64::consts::TAU / errors.dem_bias_wavelength_m;
    let variation = errors.dem_bias_variation_m;
    // Up is -down: a positive bias raises the truth terrain above the model's.
    let bias_down = |n: f64, e: f64| {
        -(bias0 + variation * 0.5 * ((k * n + phase_n).sin() + (k * e + phase_e).sin()))
    };
    let meshes = truth.tiles.make_resident()?;
    for (info, mesh) in truth.metadata.terrain.iter().zip(meshes.iter_mut()) {
        for v in &mut std::sync::Arc::make_mut(mesh).vertices {
            v[2] += bias_down(
                info.center_ned_m[0] + v[0] as f64,
                info.center_ned_m[1] + v[1] as f64,
            ) as f32;
        }
    }
    let shift = [
        standard_normal(rng) * errors.ortho_shift_sigma_m,
        standard_normal(rng) * errors.ortho_shift_sigma_m,
    ];
    // One registration shift for every layer: the package has one map-offset state, and a
    // base and its insets are registered to each other where they meet.
    for layer in &mut truth.metadata.imagery_layers {
        layer.north_m += shift[0];
        layer.west_m += shift[1];
    }
    change_appearance(&mut truth, &errors.appearance, rng)?;
    // Objects ride on the biased terrain; a tenth of them change.
    let changed = change_objects(&mut truth, errors.object_change_fraction, &bias_down, rng);
    if errors.relief.rms_m > 0.0 {
        // On its own stream of the flight's generator, so that every other draw of a flight
        // is what it was before the relief existed: the relief's effect can be measured alone.
        let mut relief_rng = rng.clone();
        relief_rng.set_stream(RELIEF_STREAM);
        add_sub_grid_relief(&mut truth, &errors.relief, relief_rng.next_u64())?;
    }
    let draw = TruthDraw {
        dem_bias_m: bias0,
        ortho_shift_ne_m: shift,
        objects_changed: changed,
        gain_gamma: [0.0, 0.0],
        sun_toward_ned: [0.0; 3],
    };
    Ok((truth, draw))
}

/// Add the relief below the model's grid to the truth's terrain, over the imagery (and 200 m
/// beyond), with the objects' sites graded flat.
fn add_sub_grid_relief(
    truth: &mut World,
    relief: &SubGridRelief,
    seed: u64,
) -> Result<(), vanspr_world::PackageError> {
    const BEYOND_IMAGERY_M: f64 = 200.0;
    // Split the finest model tiles into grids of about 600 m: small enough to cull.
    const TRUTH_TILE_M: f64 = 600.0;
    let mut extent = [
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    ];
    for layer in &truth.metadata.imagery_layers {
        let (w, h) = (
            layer.size[0] as f64 * layer.texel_m,
            layer.size[1] as f64 * layer.texel_m,
        );
        extent[0] = extent[0].min(layer.north_m - h - BEYOND_IMAGERY_M);
        extent[1] = extent[1].min(layer.west_m - BEYOND_IMAGERY_M);
        extent[2] = extent[2].max(layer.north_m + BEYOND_IMAGERY_M);
        extent[3] = extent[3].max(layer.west_m + w + BEYOND_IMAGERY_M);
    }
    if !(extent[0] < extent[2] && extent[1] < extent[3]) {
        return Ok(());
    }
    let field = ReliefField::generate(relief, extent, seed);
    // Each object's site: its centre and the radius of its footprint.
    let sites: Vec<(f64, f64, f64)> = truth
        .metadata
        .objects
        .iter()
        .zip(&truth.objects)
        .map(|(info, mesh)| {
            let radius = mesh
                .vertices
                .iter()
                .map(|v| (v[0] as f64).hypot(v[1] as f64))
                .fold(0.0, f64::max);
            (info.center_ned_m[0], info.center_ned_m[1], radius)
        })
        .collect();
    let ramp = relief.pad_ramp_m;
    let weight = |n: f64, e: f64| {
        sites.iter().fold(1.0f64, |w, (sn, se, r)| {
            let x = (((n - sn).hypot(e - se) - r) / ramp).clamp(0.0, 1.0);
            w.min(x * x * (3.0 - 2.0 * x))
        })
    };
    let relief = crate::truth_terrain::Relief {
        field: &field,
        weight: &weight,
    };
    let finest_tile_m = truth
        .metadata
        .terrain
        .iter()
        .max_by_key(|t| t.level)
        .map(|t| (t.extent_ne_m[2] - t.extent_ne_m[0]).max(t.extent_ne_m[3] - t.extent_ne_m[1]))
        .unwrap_or(TRUTH_TILE_M);
    let split = ((finest_tile_m / TRUTH_TILE_M).round() as usize).max(1);
    crate::truth_terrain::add_relief_levels(truth, &relief, extent, split)?;
    Ok(())
}

/// The supersampled ideal canvas that covers the whole distorted image, and for every
/// supersampled distorted pixel the canvas coordinate to sample.
struct LensMap {
    canvas: Camera,
    lookup: Vec<[f32; 2]>,
}

const SUPERSAMPLE: u32 = 2;

impl LensMap {
    fn new(lens: &Camera) -> Self {
        let [w, h] = lens.size;
        let (mut min, mut max) = (
            Vector2::repeat(f64::INFINITY),
            Vector2::repeat(f64::NEG_INFINITY),
        );
        let border = (0..w)
            .flat_map(|u| [(u, 0), (u, h - 1)])
            .chain((0..h).flat_map(|v| [(0, v), (w - 1, v)]));
        for (u, v) in border {
            if let Some(p) = lens.undistort(&Vector2::new(u as f64, v as f64)) {
                min = min.inf(&p);
                max = max.sup(&p);
            }
        }
        let margin_u = (-min.x).max(max.x - (w as f64 - 1.0)).max(0.0).ceil() + 2.0;
        let margin_v = (-min.y).max(max.y - (h as f64 - 1.0)).max(0.0).ceil() + 2.0;
        let s = SUPERSAMPLE as f64;
        let ideal = Camera {
            cu: lens.cu + margin_u,
            cv: lens.cv + margin_v,
            size: [w + 2 * margin_u as u32, h + 2 * margin_v as u32],
            ..lens.ideal()
        };
        let canvas = ideal.rescaled(s);
        let (sw, sh) = (w * SUPERSAMPLE, h * SUPERSAMPLE);
        let lookup = (0..sh)
            .flat_map(|v| (0..sw).map(move |u| (u, v)))
            .map(|(u, v)| {
                let px = Vector2::new((u as f64 + 0.5) / s - 0.5, (v as f64 + 0.5) / s - 0.5);
                match lens.undistort(&px) {
                    Some(p) => [
                        ((p.x + margin_u + 0.5) * s - 0.5) as f32,
                        ((p.y + margin_v + 0.5) * s - 0.5) as f32,
                    ],
                    None => [f32::NAN, f32::NAN],
                }
            })
            .collect();
        Self { canvas, lookup }
    }
}

/// The simulated frames of a flight.
#[derive(Clone, Debug)]
pub struct FrameRun {
    /// The frame index.
    pub frames: Vec<FrameRef>,
    /// True capture time of each frame, seconds after the start.
    pub capture_s: Vec<f64>,
    /// The flight's mean latency, seconds.
    pub flight_latency_s: f64,
    /// How the truth world and the camera were drawn.
    pub draw: TruthDraw,
    /// Per frame, the fraction of pixels that saw real imagery in the truth world.
    pub imagery_fraction: Vec<f64>,
}

/// The flight's own draws, in the order of its random stream: the truth world, the flight's
/// mean latency, the camera's gain and gamma, and the sun.
fn draw_flight(
    model: &World,
    spec: &FrameSimSpec,
    rng: &mut ChaCha8Rng,
) -> Result<(World, TruthDraw, f64), SimError> {
    let (truth, mut draw) = truth_world(model, &spec.world, rng)?;
    let flight_latency_s = spec.latency.draw_flight_mean(rng);
    let (gain, gamma) = (
        between(rng, spec.image.gain_range),
        between(rng, spec.image.gamma_range),
    );
    let (elevation, azimuth) = (
        between(rng, spec.sun_elevation_deg).to_radians(),
        uniform(rng) * std::f64::consts::TAU,
    );
    draw.gain_gamma = [gain, gamma];
    draw.sun_toward_ned = [
        elevation.cos() * azimuth.cos(),
        elevation.cos() * azimuth.sin(),
        -elevation.sin(),
    ];
    Ok((truth, draw, flight_latency_s))
}

/// Render, alter and write the frames of a flight into `data_dir` (`cam0/data`), calling
/// `progress(done, total)` after each.
pub fn simulate_frames(
    profile: &FlightProfile,
    t0_ns: i64,
    model: &World,
    spec: &FrameSimSpec,
    rng: &mut ChaCha8Rng,
    data_dir: &Path,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<FrameRun, SimError> {
    let (truth, draw, flight_latency_s) = draw_flight(model, spec, rng)?;
    let ([gain, gamma], sun) = (draw.gain_gamma, draw.sun_toward_ned);

    let lens = spec.rig.camera;
    let map = LensMap::new(&lens);
    let options = RenderOptions {
        sun_toward_ned: sun,
        shade_terrain: true,
        ..RenderOptions::default()
    };
    let mut renderer = Renderer::new(&truth, &map.canvas, options).map_err(SimError::Render)?;
    let shadows = spec
        .cast_shadows
        .then(|| crate::shadows::CastShadows::new(&truth, sun));
    let o = model.metadata.origin;
    let frame = LocalTangentFrame::new(Geodetic::from_degrees(o[0], o[1], o[2]));
    std::fs::create_dir_all(data_dir).map_err(|source| SimError::Io {
        path: data_dir.to_path_buf(),
        what: "create the frames' folder",
        source,
    })?;

    let total = (profile.duration_s * spec.rig.rate_hz).floor() as usize;
    let mut run = FrameRun {
        frames: vec![],
        capture_s: vec![],
        flight_latency_s,
        draw,
        imagery_fraction: vec![],
    };
    let mut exposure = 1.0;
    let mut last_stamp_ns = t0_ns;
    for k in 1.. {
        let capture_s = k as f64 / spec.rig.rate_hz;
        if capture_s > profile.duration_s {
            break;
        }
        let latency = spec.latency.draw_frame(flight_latency_s, rng);
        let stamp_ns = crate::latency::logged_stamp_ns(t0_ns, capture_s, latency, last_stamp_ns);
        if (stamp_ns - t0_ns) as f64 * 1e-9 > profile.duration_s {
            break;
        }
        last_stamp_ns = stamp_ns;
        let pose = true_camera_pose(profile, &spec.rig, &frame, capture_s);
        let view = renderer
            .render(&[pose])
            .map_err(SimError::Render)?
            .remove(0);

        let [w, h] = lens.size;
        let shade = shadow_shade(&view, shadows.as_ref(), map.canvas.size);
        let (mut linear, imagery) = through_the_lens(&view, &shade, &map, [w, h], spec.image.sky);
        let image = &spec.image;
        sensor_response(&mut linear, [w, h], gain, gamma, image.vignetting);
        let blurred = gaussian_blur(&linear, w as usize, h as usize, image.blur_sigma_px);
        let pixels = expose(&blurred, &mut exposure, k == 1, image, rng);
        let filename = format!("{stamp_ns}.png");
        write_png(&data_dir.join(&filename), w, h, pixels)?;
        run.frames.push(FrameRef {
            t_ns: stamp_ns,
            filename,
        });
        run.capture_s.push(capture_s);
        run.imagery_fraction
            .push(imagery as f64 / (w * h * SUPERSAMPLE * SUPERSAMPLE) as f64);
        progress(run.frames.len(), total);
    }
    Ok(run)
}

/// Per canvas pixel, the light it keeps: terrain pixels in an object's shadow keep only their
/// ambient light.
fn shadow_shade(
    view: &vanspr_render::View,
    shadows: Option<&crate::shadows::CastShadows>,
    [cw, ch]: [u32; 2],
) -> Vec<f32> {
    match shadows {
        Some(cast) => (0..ch)
            .flat_map(|r| (0..cw).map(move |c| (r, c)))
            .map(|(r, c)| {
                let i = (r * cw + c) as usize;
                let in_shadow = view.label[i] == vanspr_render::view::LABEL_IMAGERY
                    && view
                        .back_project(c as f64, r as f64)
                        .is_some_and(|p| cast.shadowed(&p));
                if in_shadow {
                    cast.ambient_fraction() as f32
                } else {
                    1.0
                }
            })
            .collect(),
        None => vec![1.0; (cw * ch) as usize],
    }
}

/// The canvas render seen through the lens: each sensor pixel the mean of its supersampled
/// distorted lookups (bilinear in the canvas; sky and imagery-less ground as flat grays), in
/// linear light; and how many lookups saw imagery.
fn through_the_lens(
    view: &vanspr_render::View,
    shade: &[f32],
    map: &LensMap,
    [w, h]: [u32; 2],
    sky: f64,
) -> (Vec<f64>, usize) {
    let [cw, ch] = map.canvas.size;
    let sample = |x: f32, y: f32| -> (f64, bool) {
        if !(x.is_finite() && y.is_finite()) {
            return (sky / 255.0, false);
        }
        let (x, y) = (
            x.clamp(0.0, cw as f32 - 1.001),
            y.clamp(0.0, ch as f32 - 1.001),
        );
        let (c0, r0) = (x.floor() as u32, y.floor() as u32);
        let (fx, fy) = ((x - c0 as f32) as f64, (y - r0 as f32) as f64);
        let at = |r: u32, c: u32| {
            let i = (r * cw + c) as usize;
            match view.label[i] {
                vanspr_render::view::LABEL_NOTHING => sky / 255.0,
                vanspr_render::view::LABEL_NO_IMAGERY => 90.0 / 255.0,
                _ => view.gray[i] as f64 / 255.0 * shade[i] as f64,
            }
        };
        let value = (at(r0, c0) * (1.0 - fx) + at(r0, c0 + 1) * fx) * (1.0 - fy)
            + (at(r0 + 1, c0) * (1.0 - fx) + at(r0 + 1, c0 + 1) * fx) * fy;
        (
            value,
            view.label[(r0 * cw + c0) as usize] == vanspr_render::view::LABEL_IMAGERY,
        )
    };
    // Supersampled distortion, then a box down to the sensor's pixels.
    let (sw, s) = (w * SUPERSAMPLE, SUPERSAMPLE);
    let mut linear = vec![0.0f64; (w * h) as usize];
    let mut imagery = 0usize;
    for v in 0..h {
        for u in 0..w {
            let mut sum = 0.0;
            for dv in 0..s {
                for du in 0..s {
                    let [x, y] = map.lookup[((v * s + dv) * sw + u * s + du) as usize];
                    let (value, is_imagery) = sample(x, y);
                    sum += value;
                    imagery += is_imagery as usize;
                }
            }
            linear[(v * w + u) as usize] = sum / (s * s) as f64;
        }
    }
    (linear, imagery)
}

/// The sensor's 8-bit pixels of a blurred linear image: auto-exposure, a slow loop toward the
/// target mean (as a camera's would be; the first frame starts on target), then noise.
fn expose(
    blurred: &[f64],
    exposure: &mut f64,
    first: bool,
    image: &ImageDefects,
    rng: &mut ChaCha8Rng,
) -> Vec<u8> {
    let mean = blurred.iter().sum::<f64>() / blurred.len() as f64 * 255.0;
    let wanted = if mean > 1.0 {
        image.exposure_target / mean
    } else {
        1.0
    };
    *exposure = if first {
        wanted
    } else {
        *exposure + 0.3 * (wanted - *exposure)
    };
    blurred
        .iter()
        .map(|x| {
            (x * 255.0 * *exposure + standard_normal(rng) * image.noise_sd)
                .round()
                .clamp(0.0, 255.0) as u8
        })
        .collect()
}

/// The sensor's response in place: gain, gamma and vignetting.
fn sensor_response(linear: &mut [f64], [w, h]: [u32; 2], gain: f64, gamma: f64, vignetting: f64) {
    let (half_w, half_h) = (w as f64 / 2.0, h as f64 / 2.0);
    for v in 0..h {
        for u in 0..w {
            let r2 = ((u as f64 + 0.5 - half_w) / half_w).powi(2) * 0.5
                + ((v as f64 + 0.5 - half_h) / half_h).powi(2) * 0.5;
            let x = &mut linear[(v * w + u) as usize];
            *x = (gain * *x).max(0.0).powf(gamma) * (1.0 - vignetting * r2);
        }
    }
}

fn gaussian_blur(image: &[f64], w: usize, h: usize, sigma: f64) -> Vec<f64> {
    if sigma <= 0.0 {
        return image.to_vec();
    }
    let radius = (3.0 * sigma).ceil() as isize;
    let kernel: Vec<f64> = (-radius..=radius)
        .map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp())
        .collect();
    let total: f64 = kernel.iter().sum();
    let kernel: Vec<f64> = kernel.iter().map(|k| k / total).collect();
    let pass = |src: &[f64], horizontal: bool| -> Vec<f64> {
        let mut out = vec![0.0; src.len()];
        for r in 0..h {
            for c in 0..w {
                let mut acc = 0.0;
                for (k, weight) in kernel.iter().enumerate() {
                    let d = k as isize - radius;
                    let (rr, cc) = if horizontal {
                        (r as isize, (c as isize + d).clamp(0, w as isize - 1))
                    } else {
                        ((r as isize + d).clamp(0, h as isize - 1), c as isize)
                    };
                    acc += weight * src[rr as usize * w + cc as usize];
                }
                out[r * w + c] = acc;
            }
        }
        out
    };
    pass(&pass(image, true), false)
}

fn write_png(path: &Path, w: u32, h: u32, pixels: Vec<u8>) -> Result<(), SimError> {
    let image = image::GrayImage::from_raw(w, h, pixels).ok_or_else(|| {
        SimError::Invalid(format!(
            "{}: {w}x{h} does not fit its pixels",
            path.display()
        ))
    })?;
    let tmp = path.with_extension("png.partial");
    image
        .save_with_format(&tmp, image::ImageFormat::Png)
        .map_err(|source| SimError::Frame {
            path: path.to_path_buf(),
            source,
        })?;
    std::fs::rename(&tmp, path).map_err(|source| SimError::Io {
        path: path.to_path_buf(),
        what: "move the frame into place",
        source,
    })
}

/// The true camera pose of a capture, in a world's local frame: for tests and diagnostics.
pub fn true_camera_pose(
    profile: &FlightProfile,
    rig: &CameraRig,
    frame: &LocalTangentFrame,
    capture_s: f64,
) -> ViewPose {
    let kin = profile.kinematics(capture_s);
    let rot_b_to_e = kin.q_b_to_e.to_rotation_matrix();
    let cam_e = kin.p_b_in_e + rot_b_to_e * rig.nominal_mount.translation_m;
    ViewPose {
        eye_local_m: frame.ned_of(&Geodetic::from_ecef(&cam_e)),
        rot_cam_to_local: frame.rot_ecef_to_ned() * rot_b_to_e.matrix() * rig.true_rot_c_to_b(),
    }
}
