//! Geometry of the renderer against known answers: a textured marker on a flat plane, seen
//! through the camera model, and the plane's depth by ray casting. The plane lies 20 km from
//! the package origin for some views, where f32 world coordinates would lose centimetres.

use nalgebra::{Matrix3, Rotation3, Vector2, Vector3};
use vanspr_camera::Camera;
use vanspr_render::{PixelClass, RenderOptions, Renderer, View, ViewPose};
use vanspr_world::imagery::{layer_levels, tile_layer, LayerTiles, Raster};
use vanspr_world::metadata::{ImageryLayer, ImagerySource, LayerSource, LodInfo, Metadata};
use vanspr_world::{TerrainMesh, World};

const GSD_M: f64 = 0.5;
const TEXELS: usize = 512;
const BLOB_SIGMA_M: f64 = 2.0;
const BACKGROUND: f64 = 40.0;
const BLOB_PEAK: f64 = 200.0;

/// A flat square of terrain at local down = `down_m`, `half_m` on a side around `center_ne`,
/// with imagery: a Gaussian blob centred on `marker_ne` over a uniform background.
fn marker_world(center_ne: [f64; 2], half_m: f64, down_m: f64, marker_ne: [f64; 2]) -> World {
    let h = half_m as f32;
    let mesh = TerrainMesh {
        vertices: vec![[-h, -h, 0.0], [-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0]],
        triangles: vec![[0, 1, 2], [0, 2, 3]],
    };
    let tile = LodInfo {
        level: 0,
        tile: [0, 0],
        max_error_m: 0.0,
        skirt_depth_m: 0.0,
        skirt_triangles: 0,
        measured_error_m: 0.0,
        vertices: 4,
        triangles: 2,
        center_ned_m: [center_ne[0], center_ne[1], down_m],
        extent_ne_m: [
            center_ne[0] - half_m,
            center_ne[1] - half_m,
            center_ne[0] + half_m,
            center_ne[1] + half_m,
        ],
    };
    let north_m = marker_ne[0] + TEXELS as f64 * GSD_M / 2.0;
    let west_m = marker_ne[1] - TEXELS as f64 * GSD_M / 2.0;
    let gray: Vec<u8> = (0..TEXELS * TEXELS)
        .map(|i| {
            let (r, c) = (i / TEXELS, i % TEXELS);
            let n = north_m - (r as f64 + 0.5) * GSD_M - marker_ne[0];
            let e = west_m + (c as f64 + 0.5) * GSD_M - marker_ne[1];
            blob(n, e).round() as u8
        })
        .collect();
    let (imagery, tiles) = layer(
        north_m,
        west_m,
        GSD_M,
        Raster {
            width: TEXELS,
            height: TEXELS,
            gray,
            coverage: vec![255; TEXELS * TEXELS],
        },
    );
    let metadata = Metadata {
        format_version: vanspr_world::package::FORMAT_VERSION,
        name: "marker".into(),
        origin: [35.0, -120.0, 100.0],
        terrain: vec![tile],
        sources: vec![],
        geoid: None,
        imagery: None,
        imagery_layers: vec![imagery],
        objects: vec![],
        map_index: vec![],
        manifest: String::new(),
    };
    World {
        metadata,
        tiles: vanspr_world::TerrainTiles::resident(vec![mesh]),
        imagery: vanspr_world::Imagery::resident(vec![tiles]),
        objects: vec![],
        object_textures: vec![],
        map_index: vec![],
    }
}

/// An imagery layer of `image` (texels of `gsd_m`), its top-left corner at (`north_m`,
/// `west_m`), tiled as vworld tiles it.
fn layer(north_m: f64, west_m: f64, gsd_m: f64, image: Raster) -> (ImageryLayer, LayerTiles) {
    let (tile_texels, grid, tiles) = tile_layer(&image).expect("tiles");
    let levels = layer_levels(&tiles, image.width, image.height, gsd_m);
    let info = ImageryLayer {
        north_m,
        west_m,
        texel_m: gsd_m,
        size: [image.width, image.height],
        tile_texels,
        tiles: grid,
        levels,
        sources: vec![LayerSource {
            source: ImagerySource {
                path: "synthetic".into(),
                gsd_m,
                crs: None,
                ce90_m: None,
                acquired: None,
                sun_elevation_deg: None,
            },
            crc32: 0,
            texels: image.width * image.height,
            to_wgs84: None,
        }],
    };
    (info, tiles)
}

fn blob(dn_m: f64, de_m: f64) -> f64 {
    BACKGROUND
        + BLOB_PEAK * (-(dn_m * dn_m + de_m * de_m) / (2.0 * BLOB_SIGMA_M * BLOB_SIGMA_M)).exp()
}

fn camera() -> Camera {
    // The thesis camera's intrinsics (800 x 533, 38 x 26 degrees), ideal.
    Camera {
        fu: 1161.68,
        fv: 1161.68,
        cu: 399.5,
        cv: 266.0,
        k: [0.0; 3],
        p: [0.0; 2],
        size: [800, 533],
    }
}

/// A camera at `eye`, looking along `forward` (local NED), with image-right horizontal.
fn looking(eye: Vector3<f64>, forward: Vector3<f64>) -> ViewPose {
    ViewPose::looking_along(eye, forward)
}

/// Intensity-weighted centroid of the blob (background removed) within `radius_px` of `around`.
fn centroid(view: &View, around: Vector2<f64>, radius_px: f64) -> Vector2<f64> {
    let [w, _] = view.size();
    let (mut sum, mut su, mut sv) = (0.0, 0.0, 0.0);
    for (i, g) in view.gray.iter().enumerate() {
        let (u, v) = ((i as u32 % w) as f64, (i as u32 / w) as f64);
        if (Vector2::new(u, v) - around).norm() > radius_px {
            continue;
        }
        let weight = (*g as f64 - BACKGROUND - 2.0).max(0.0);
        sum += weight;
        su += weight * u;
        sv += weight * v;
    }
    Vector2::new(su / sum, sv / sum)
}

/// The same centroid from an independent ray cast of every pixel centre onto the plane.
fn ray_cast_centroid(
    pose: &ViewPose,
    cam: &Camera,
    down_m: f64,
    marker_ne: [f64; 2],
    around: Vector2<f64>,
    radius_px: f64,
) -> Vector2<f64> {
    let (mut sum, mut su, mut sv) = (0.0, 0.0, 0.0);
    for v in 0..cam.size[1] {
        for u in 0..cam.size[0] {
            let (uf, vf) = (u as f64, v as f64);
            if (Vector2::new(uf, vf) - around).norm() > radius_px {
                continue;
            }
            let ray = pose.rot_cam_to_local
                * Vector3::new((uf - cam.cu) / cam.fu, (vf - cam.cv) / cam.fv, 1.0);
            let t = (down_m - pose.eye_local_m.z) / ray.z;
            let p = pose.eye_local_m + ray * t;
            let weight = (blob(p.x - marker_ne[0], p.y - marker_ne[1]) - BACKGROUND - 2.0).max(0.0);
            sum += weight;
            su += weight * uf;
            sv += weight * vf;
        }
    }
    Vector2::new(su / sum, sv / sum)
}

fn renderer(world: &World) -> Renderer {
    Renderer::new(world, &camera(), RenderOptions::default())
        .expect("a Vulkan adapter (lavapipe is installed by make setup)")
}

#[test]
fn a_marker_renders_where_the_camera_model_puts_it_near_and_far_from_the_origin() {
    let down_m = 12.0;
    for center in [[0.0, 0.0], [20_000.0, -15_000.0]] {
        let marker = [center[0] + 31.0, center[1] - 17.0];
        let world = marker_world(center, 400.0, down_m, marker);
        let mut r = renderer(&world);
        let target = Vector3::new(marker[0], marker[1], down_m);
        // Nadir with the marker off-centre (up and right in the image), and two oblique views.
        let poses = [
            ViewPose {
                eye_local_m: target + Vector3::new(-40.0, -60.0, -300.0),
                rot_cam_to_local: Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0),
            },
            looking(
                target + Vector3::new(-600.0, -100.0, -250.0),
                Vector3::new(600.0, 130.0, 250.0),
            ),
            looking(
                target + Vector3::new(350.0, 400.0, -200.0),
                Vector3::new(-330.0, -420.0, 200.0),
            ),
        ];
        let views = r.render(&poses).expect("render");
        for (pose, view) in poses.iter().zip(&views) {
            let expected = camera()
                .project_ideal(&pose.to_camera(&target))
                .expect("in front");
            assert!(camera().contains(&expected), "{expected}");
            let got = centroid(view, expected, 60.0);
            let cast = ray_cast_centroid(pose, &camera(), down_m, marker, expected, 60.0);
            println!("centre {center:?}: camera model ({:.3}, {:.3}), render ({:.3}, {:.3}), ray cast ({:.3}, {:.3})", expected.x, expected.y, got.x, got.y, cast.x, cast.y);
            assert!(
                (got - cast).norm() < 0.05,
                "render {got} vs ray cast {cast}"
            );
            assert!(
                (got - expected).norm() < 0.05,
                "render {got} vs camera model {expected}"
            );
        }
        if center[0] == 0.0 {
            // Nadir, eye south-west of the marker: it appears right of and above the centre.
            let uv = camera()
                .project_ideal(&poses[0].to_camera(&target))
                .expect("in front");
            assert!(uv.x > 399.5 + 100.0 && uv.y < 266.0 - 50.0, "{uv}");
        }
    }
}

#[test]
fn depth_is_the_camera_z_of_the_surface_and_nan_off_the_world() {
    let down_m = -50.0;
    let world = marker_world([5000.0, 5000.0], 300.0, down_m, [5000.0, 5000.0]);
    let mut r = renderer(&world);
    // Oblique, looking past the square's far edge: ground, then nothing, then sky.
    let pose = looking(
        Vector3::new(4600.0, 5000.0, down_m - 150.0),
        Vector3::new(1.0, 0.1, 0.12),
    );
    let view = r.render(&[pose]).expect("render").remove(0);
    let cam = camera();
    let (mut seen, mut off_world, mut sky) = (0, 0, 0);
    for v in 0..cam.size[1] {
        for u in 0..cam.size[0] {
            let ray_cam = Vector3::new(
                (u as f64 - cam.cu) / cam.fu,
                (v as f64 - cam.cv) / cam.fv,
                1.0,
            );
            let ray = pose.rot_cam_to_local * ray_cam;
            let t = (down_m - pose.eye_local_m.z) / ray.z;
            let p = pose.eye_local_m + ray * t;
            let inside = t > 0.0 && (p.x - 5000.0).abs() < 300.0 && (p.y - 5000.0).abs() < 300.0;
            let depth = view.depth_m[(v * cam.size[0] + u) as usize] as f64;
            let class = view.class(u, v);
            // Pixels within a pixel of the square's edge can go either way.
            let margin = ((p.x - 5000.0).abs().max((p.y - 5000.0).abs()) - 300.0).abs()
                < 2.0 * t / cam.fu + 0.05;
            if margin {
                continue;
            }
            if inside {
                seen += 1;
                assert!(
                    (depth - t).abs() < 1e-5 * t,
                    "pixel ({u}, {v}): depth {depth} vs {t}"
                );
                assert_ne!(class, PixelClass::Sky);
            } else {
                assert!(
                    depth.is_nan(),
                    "pixel ({u}, {v}) sees nothing but has depth {depth}"
                );
                if ray.z < 0.0 {
                    sky += 1;
                    assert_eq!(class, PixelClass::Sky);
                } else {
                    off_world += 1;
                    assert_eq!(class, PixelClass::OffWorld);
                }
            }
        }
    }
    assert!(
        seen > 50_000 && off_world > 1_000 && sky > 1_000,
        "{seen} {off_world} {sky}"
    );
    // Imagery covers 256 m around the centre of the 600 m square: the rest is NoImagery.
    let back = view
        .back_project(399.5, 400.0)
        .expect("ground below the centre");
    assert!((back.z - down_m).abs() < 1e-3, "{back}");
}

#[test]
fn a_body_pose_and_a_mount_give_the_same_view_as_the_camera_pose() {
    use vanspr_geodesy::{Geodetic, LocalTangentFrame};
    use vanspr_render::BodyPose;
    let world = marker_world([0.0, 0.0], 400.0, 0.0, [0.0, 0.0]);
    let frame = LocalTangentFrame::new(Geodetic::from_degrees(
        world.metadata.origin[0],
        world.metadata.origin[1],
        world.metadata.origin[2],
    ));
    // Camera 12.5 degrees nose-down on a body flying north, level, 250 m up, 500 m south.
    let depression = 12.5f64.to_radians();
    let rot_cam_to_body = Rotation3::from_axis_angle(&Vector3::y_axis(), -depression).matrix()
        * Matrix3::new(0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0);
    let body = BodyPose {
        position: frame.geodetic_of(&Vector3::new(-500.0, 0.0, -250.0)),
        rpy_rad: Vector3::new(0.0, -0.4, 0.0),
    };
    let pose = ViewPose::from_body(&frame, &body, &rot_cam_to_body, &Vector3::zeros());
    let down = pose.rot_cam_to_local * Vector3::z();
    let depression_total = down.z.atan2(down.x);
    assert!(
        (depression_total - (0.4 + depression)).abs() < 1e-4,
        "{}",
        depression_total.to_degrees()
    );
    let view = renderer(&world).render(&[pose]).expect("render").remove(0);
    let expected = camera()
        .project_ideal(&pose.to_camera(&Vector3::zeros()))
        .expect("in front");
    let got = centroid(&view, expected, 60.0);
    assert!((got - expected).norm() < 0.05, "{got} vs {expected}");
}

/// Nested layers: a coarse base (gray 60, 4 m texels over 800 m) with a fine inset (gray 200,
/// 0.25 m texels over 525 x 100 m, so two tiles of 2048 texels, the second from 249.5 m east;
/// its western half without coverage). Seen from straight above, the inset shows where it
/// is covered, on both sides of its tile border, the base around it and through the inset's
/// hole, and the terrain beyond the base has no imagery.
#[test]
fn a_fine_inset_shows_over_its_coarse_base_and_the_base_through_its_holes() {
    let mut world = marker_world([0.0, 0.0], 600.0, 0.0, [0.0, 0.0]);
    let uniform = |width: usize, height: usize, gray: u8| Raster {
        width,
        height,
        gray: vec![gray; width * height],
        coverage: vec![255; width * height],
    };
    let (base, base_tiles) = layer(400.0, -400.0, 4.0, uniform(200, 200, 60));
    let mut inset_image = uniform(2100, 400, 200);
    for (i, c) in inset_image.coverage.iter_mut().enumerate() {
        if i % 2100 < 1050 {
            *c = 0;
        }
    }
    let (inset, inset_tiles) = layer(50.0, -262.5, 0.25, inset_image);
    assert_eq!(inset.tiles, [2, 1]);
    world.metadata.imagery_layers = vec![inset, base];
    world.imagery = vanspr_world::Imagery::resident(vec![inset_tiles, base_tiles]);
    let mut r = renderer(&world);
    // Nadir from 1,500 m: image right is east, image down is south; 1.29 m a pixel.
    let pose = ViewPose {
        eye_local_m: Vector3::new(0.0, 0.0, -1500.0),
        rot_cam_to_local: Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0),
    };
    let view = r.render(&[pose]).expect("render").remove(0);
    let cam = camera();
    let at = |north_m: f64, east_m: f64| {
        let px = cam
            .project_ideal(&pose.to_camera(&Vector3::new(north_m, east_m, 0.0)))
            .expect("in front");
        let (u, v) = (px.x.round() as u32, px.y.round() as u32);
        (view.gray[(v * cam.size[0] + u) as usize], view.class(u, v))
    };
    assert_eq!(
        at(0.0, 25.0),
        (200, PixelClass::Imagery),
        "the covered inset"
    );
    assert_eq!(
        at(0.0, -25.0),
        (60, PixelClass::Imagery),
        "the base through the hole"
    );
    assert_eq!(
        at(150.0, 0.0),
        (60, PixelClass::Imagery),
        "the base around the inset"
    );
    assert_eq!(
        at(0.0, 480.0).1,
        PixelClass::NoImagery,
        "terrain beyond the base"
    );
}

/// A textured board (10 x 10 m, 1 m above flat ground) seen from straight above: its texture
/// is dark in the north-west quarter, bright in the north-east and mid-gray in the south
/// half, and the render shows each where the texture coordinates put it (u east, v south),
/// lit as objects are (0.55 + 0.45 x 0.707 toward the default sun).
#[test]
fn a_textured_object_shows_its_texture_where_its_coordinates_put_it() {
    use vanspr_world::metadata::{ObjectInfo, ObjectSpec};
    let mut world = marker_world([0.0, 0.0], 200.0, 0.0, [0.0, 0.0]);
    let texture: Vec<u8> = (0..64 * 64)
        .map(|i| match (i % 64 < 32, i / 64 < 32) {
            (true, true) => 20,
            (false, true) => 230,
            (_, false) => 120,
        })
        .collect();
    world.objects.push(TerrainMesh {
        vertices: vec![
            [5.0, -5.0, 0.0],
            [5.0, 5.0, 0.0],
            [-5.0, 5.0, 0.0],
            [-5.0, -5.0, 0.0],
        ],
        triangles: vec![[0, 1, 2], [0, 2, 3]],
    });
    world
        .object_textures
        .push(Some(vanspr_world::ObjectTexture {
            uv: vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]],
            width: 64,
            height: 64,
            gray: texture,
        }));
    world.metadata.objects.push(ObjectInfo {
        spec: ObjectSpec {
            name: "board".into(),
            shape: "mesh".into(),
            mesh: Some("board.obj".into()),
            size_m: None,
            diameter_m: None,
            height_m: None,
            lat_deg: 0.0,
            lon_deg: 0.0,
            heading_deg: 0.0,
            base_h_m: None,
            above_terrain_m: None,
            gray: None,
            texture: Some("board.jpg".into()),
            texture_px: None,
            photo_camera: None,
        },
        base_h_m: 0.0,
        center_ned_m: [0.0, 0.0, -1.0],
        vertices: 4,
        triangles: 2,
        mesh_crc32: None,
        texture_size: Some([64, 64]),
        texture_crc32: None,
    });
    let mut r = renderer(&world);
    let pose = ViewPose {
        eye_local_m: Vector3::new(0.0, 0.0, -60.0),
        rot_cam_to_local: Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0),
    };
    let view = r.render(&[pose]).expect("render").remove(0);
    let cam = camera();
    let at = |north_m: f64, east_m: f64| {
        let px = cam
            .project_ideal(&pose.to_camera(&Vector3::new(north_m, east_m, -1.0)))
            .expect("in front");
        let (u, v) = (px.x.round() as u32, px.y.round() as u32);
        (
            view.gray[(v * cam.size[0] + u) as usize] as f64,
            view.class(u, v),
        )
    };
    let shade = 0.55 + 0.45 * std::f64::consts::FRAC_1_SQRT_2;
    for ((north, east), texel) in [
        ((2.5, -2.5), 20.0),
        ((2.5, 2.5), 230.0),
        ((-2.5, 0.0), 120.0),
    ] {
        let (gray, class) = at(north, east);
        assert_eq!(class, PixelClass::Object(0));
        assert!(
            (gray - texel * shade).abs() < 3.0,
            "N {north} E {east}: {gray} vs {}",
            texel * shade
        );
    }
    assert_eq!(
        at(0.0, 12.0).1,
        PixelClass::Imagery,
        "the ground beside the board"
    );
}

/// A layer of `columns` x 4 tiles of 64 texels (0.5 m), each tile's pyramid as vworld makes it,
/// over a pattern with detail at every scale that runs across the tile borders.
fn patterned_layer(north_m: f64, west_m: f64, columns: usize) -> (ImageryLayer, LayerTiles) {
    patterned_layer_from(north_m, west_m, columns, 0)
}

/// [`patterned_layer`] over the pattern from its texel column `first_column` on.
fn patterned_layer_from(
    north_m: f64,
    west_m: f64,
    columns: usize,
    first_column: usize,
) -> (ImageryLayer, LayerTiles) {
    let (side, rows) = (64usize, 4usize);
    let (width, height) = (columns * side, rows * side);
    let gray = |x: usize, y: usize| -> u8 {
        let (xf, yf) = ((x + first_column) as f64, y as f64);
        (128.0
            + 60.0 * (xf * 0.37).sin() * (yf * 0.23).cos()
            + 50.0 * ((xf + 2.0 * yf) * 0.05).sin())
        .round() as u8
    };
    let image = Raster {
        width,
        height,
        gray: (0..width * height)
            .map(|i| gray(i % width, i / width))
            .collect(),
        coverage: vec![255; width * height],
    };
    let mut tiles = Vec::new();
    for row in 0..rows {
        for column in 0..columns {
            let level = Raster {
                width: side,
                height: side,
                gray: (0..side * side)
                    .map(|i| image.gray[(row * side + i / side) * width + column * side + i % side])
                    .collect(),
                coverage: vec![255; side * side],
            };
            tiles.push(vanspr_world::imagery::tile_pyramid(level));
        }
    }
    let levels = layer_levels(&tiles, width, height, GSD_M);
    let (mut info, _) = layer(north_m, west_m, GSD_M, image);
    info.tile_texels = side;
    info.tiles = [columns, rows];
    info.levels = levels;
    (info, tiles)
}

/// A layer larger than its share of the device memory is held as a window of tiles around the
/// views over a coarser whole: near the views it renders as the layer held whole does, across
/// tile borders with no seam, and the window follows the views. With 8 x 4 tiles in a window of
/// 2 x 2 (powers of two) the texture coordinates are exact and the pixels the same; with 6 x 4
/// they round in the window's frame, within a gray level.
#[test]
fn a_windowed_layer_renders_as_the_whole_layer_does_across_tile_borders() {
    for (columns, most_differing) in [(8, 0), (6, 1)] {
        windowed_renders_as_whole(columns, most_differing);
    }
}

fn windowed_renders_as_whole(columns: usize, most_differing: i32) {
    let mut world = marker_world([0.0, 0.0], 200.0, 0.0, [0.0, 0.0]);
    let (info, tiles) = patterned_layer(64.0, -96.0, columns);
    world.metadata.imagery_layers = vec![info];
    world.imagery = vanspr_world::Imagery::resident(vec![tiles]);
    let mut whole = renderer(&world);
    let mut windowed = Renderer::new(
        &world,
        &camera(),
        RenderOptions {
            imagery_budget_bytes: 150_000,
            ..RenderOptions::default()
        },
    )
    .expect("renderer");
    assert_eq!(whole.imagery_on_device().windowed_layers, 0);
    let held = windowed.imagery_on_device();
    assert_eq!(held.windowed_layers, 1);
    assert!(held.bytes <= 150_000, "{held:?}");
    // Nadir from 20 m over tile corners (tiles are 32 m), north then south-east of the origin,
    // and a view tilted 20 degrees; image right east.
    let nadir = Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
    let tilt = Rotation3::from_axis_angle(&Vector3::y_axis(), 20f64.to_radians());
    let poses = [
        ViewPose {
            eye_local_m: Vector3::new(0.0, -32.0, -20.0),
            rot_cam_to_local: nadir,
        },
        ViewPose {
            eye_local_m: Vector3::new(-32.0, 32.0, -20.0),
            rot_cam_to_local: nadir,
        },
        ViewPose {
            eye_local_m: Vector3::new(0.0, 0.0, -18.0),
            rot_cam_to_local: tilt.matrix() * nadir,
        },
    ];
    let mut uploads = Vec::new();
    for pose in poses {
        let a = whole.render(&[pose]).expect("whole").remove(0);
        let b = windowed.render(&[pose]).expect("windowed").remove(0);
        uploads.push(windowed.imagery_on_device().window_uploads);
        let imagery = (0..a.gray.len()).filter(|&i| a.label[i] == 1).count();
        assert!(imagery > a.gray.len() / 2, "the views see the imagery");
        let differing: Vec<i32> = (0..a.gray.len())
            .filter(|&i| a.label[i] == 1)
            .map(|i| (i32::from(a.gray[i]) - i32::from(b.gray[i])).abs())
            .filter(|d| *d > 0)
            .collect();
        assert!(
            differing.iter().all(|d| *d <= most_differing),
            "{columns} columns, {pose:?}: {} pixels differ, one by {} gray levels",
            differing.len(),
            differing.iter().max().unwrap_or(&0)
        );
        assert!(
            differing.len() * 1000 < imagery,
            "{pose:?}: {} of {imagery} pixels differ",
            differing.len()
        );
        assert_eq!(a.label, b.label);
    }
    assert!(
        uploads[0] == 4 && uploads[1] > uploads[0],
        "the window moved: {uploads:?}"
    );
}

/// A layer whose tiles lie on the origin's lattice (`[grid] anchor = "origin"`) renders the same
/// pixels over the same ground from a world of 2 x 4 tiles held whole and from one of 8 x 4
/// tiles around it, held whole or as a window: its texture coordinates are exact in f32
/// whatever the texture's place and size (in each texture's own frame they round differently:
/// about one pixel in a thousand a gray level apart, measured, enough to change a flight).
#[test]
fn a_layer_on_the_origin_lattice_renders_the_same_pixels_from_a_small_world_and_a_large_one() {
    let world_of = |(info, tiles): (ImageryLayer, LayerTiles)| {
        let mut world = marker_world([0.0, 0.0], 200.0, 0.0, [0.0, 0.0]);
        world.metadata.imagery_layers = vec![info];
        world.imagery = vanspr_world::Imagery::resident(vec![tiles]);
        world
    };
    // Tiles of 32 m: the small world's (2 x 4 from 32 m west) are columns 3 and 4 of the large
    // one's (8 x 4 from 128 m west), texel column 192 of its pattern on.
    let small = world_of(patterned_layer_from(64.0, -32.0, 2, 192));
    let large = world_of(patterned_layer_from(64.0, -128.0, 8, 0));
    let nadir = Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
    let tilt = Rotation3::from_axis_angle(&Vector3::y_axis(), 20f64.to_radians());
    let poses = [
        ViewPose {
            eye_local_m: Vector3::new(0.3, 0.7, -20.0),
            rot_cam_to_local: nadir,
        },
        ViewPose {
            eye_local_m: Vector3::new(-31.0, 9.1, -14.0),
            rot_cam_to_local: tilt.matrix() * nadir,
        },
    ];
    let windowed = |world: &World| {
        Renderer::new(
            world,
            &camera(),
            RenderOptions {
                imagery_budget_bytes: 150_000,
                ..RenderOptions::default()
            },
        )
        .expect("renderer")
    };
    let (mut a, mut b, mut c) = (renderer(&small), renderer(&large), windowed(&large));
    assert_eq!(c.imagery_on_device().windowed_layers, 1);
    for pose in poses {
        let views = [&mut a, &mut b, &mut c].map(|r| r.render(&[pose]).expect("render").remove(0));
        let imagery = (0..views[0].gray.len())
            .filter(|&i| views[0].label[i] == 1)
            .count();
        assert_eq!(
            imagery,
            views[0].gray.len(),
            "{pose:?}: the small world's imagery fills the view"
        );
        for (name, view) in [("whole", &views[1]), ("windowed", &views[2])] {
            let differing = (0..view.gray.len())
                .filter(|&i| view.gray[i] != views[0].gray[i])
                .count();
            assert_eq!(
                differing, 0,
                "{pose:?}: {differing} pixels of the large world {name} differ"
            );
        }
    }
}
