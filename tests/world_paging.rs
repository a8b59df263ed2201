//! A world opened from its package reads its terrain as the views reach it and puts on the
//! device only the tiles they draw, and renders the same pixels as the same package read
//! whole.

use nalgebra::{Matrix3, Vector3};
use vanspr_camera::Camera;
use vanspr_render::{RenderOptions, Renderer, ViewPose};
use vanspr_world::World;

/// The thesis camera, ideal (its distortion is the frames', not the renderer's).
fn camera() -> Camera {
    vanspr_sim::CameraRig::thesis().camera.ideal()
}

/// Looking straight down from 300 m over local (`north_m`, `east_m`) of `world`; image up
/// north.
fn nadir(world: &World, north_m: f64, east_m: f64) -> ViewPose {
    let ground = world
        .terrain_down_at(north_m, east_m)
        .expect("on the terrain");
    ViewPose {
        eye_local_m: Vector3::new(north_m, east_m, ground - 300.0),
        rot_cam_to_local: Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0),
    }
}

#[test]
fn terrain_is_read_and_put_on_the_device_as_the_views_reach_it() {
    let dir = tempfile::tempdir().expect("dir");
    let package = dir.path().join("range.vw");
    let root = vanspr_fixtures::repo_root();
    let paged = vworld::build::build_package(&root.join("worlds/range/range.toml"), &package)
        .expect("the range world builds");
    let bytes = std::fs::read(&package).expect("read");
    let whole = World::from_bytes(&package, &bytes).expect("opens whole");
    let tiles = paged.metadata.terrain.len();
    assert_eq!(tiles, 21, "1 + 4 + 16 tiles in three levels");
    let poses = [nadir(&whole, 400.0, -300.0), nadir(&whole, -600.0, 500.0)];
    let renderer = |world: &World, terrain_budget_bytes: usize| {
        Renderer::new(
            world,
            &camera(),
            RenderOptions {
                terrain_budget_bytes,
                ..RenderOptions::default()
            },
        )
        .expect("a Vulkan adapter (lavapipe is installed by make setup)")
    };
    let mut of_whole = renderer(&whole, usize::MAX);
    // No terrain budget beyond the tiles of the views being drawn.
    let mut of_paged = renderer(&paged, 0);
    assert_eq!(
        of_paged.terrain_on_device().uploads,
        0,
        "nothing before a view"
    );
    assert_eq!(
        paged.imagery.paging_stats().reads,
        0,
        "no mesh read at open"
    );
    let mut drawn = Vec::new();
    for pose in poses {
        let a = of_whole.render(&[pose]).expect("whole").remove(0);
        let b = of_paged.render(&[pose]).expect("paged").remove(0);
        assert!(
            a.gray == b.gray && a.label == b.label,
            "{pose:?}: the same pixels"
        );
        drawn.push(of_paged.tiles_for(&pose).expect("readable"));
        let held = of_paged.terrain_on_device();
        let expected: usize = drawn
            .last()
            .into_iter()
            .flatten()
            .map(|&i| {
                let t = &paged.metadata.terrain[i];
                (t.vertices + t.triangles) * 12
            })
            .sum();
        assert_eq!(
            held.bytes, expected,
            "only the tiles this view draws: {drawn:?}"
        );
    }
    // Each view is 200 m across: it draws a few tiles of the finest level and reaches (for
    // their boxes) the root, its four children and the children of the ones it sees.
    let reads = paged.imagery.paging_stats().reads;
    let uploads = of_paged.terrain_on_device().uploads;
    assert!(reads < tiles, "{reads} of {tiles} meshes read");
    assert!(
        uploads >= 2 && uploads <= drawn.iter().map(Vec::len).sum::<usize>(),
        "{uploads} uploads for {drawn:?}"
    );
    assert!(drawn
        .iter()
        .flatten()
        .all(|&i| paged.metadata.terrain[i].level == 2));
}
