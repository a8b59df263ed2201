//! The front end's known answers: the starved ratios held and given back, tracked matches
//! against the model's own renders, and the wide search's choice of render.

use nalgebra::{Vector2, Vector3};
use vanspr_camera::Camera;
use vanspr_geodesy::LocalTangentFrame;
use vanspr_render::{BodyPose, Renderer, ViewPose};
use vanspr_runlog::RigidTransform;
use vanspr_vision::tracking::{track, Pyramid};
use vanspr_vision::{FrameMatcher, MatchOptions};
use vanspr_world::World;

use super::capture_gate::hold_starved_ratios;
use super::setup::Viewer;
use super::wide_search::best_of_grid;

/// The sample range world with the thesis camera (ideal) and mount, a renderer, and the
/// world's local frame.
pub(crate) fn range_scene() -> (World, Camera, RigidTransform, Renderer, LocalTangentFrame) {
    let rig = vanspr_sim::CameraRig::thesis();
    let camera = rig.camera.ideal();
    let scene = vanspr_fixtures::rendered_world("worlds/range/range.toml", &camera);
    (
        scene.world,
        camera,
        rig.nominal_mount,
        scene.renderer,
        scene.local,
    )
}

/// Held, both matchers lose their starved ratios and keep the strict one; held again,
/// nothing more is taken; given back, both have them again, and giving back twice does
/// nothing.
#[test]
fn a_captured_prior_holds_the_starved_ratios_aside_until_given_back() {
    let options = MatchOptions::default();
    let mut matchers = [
        FrameMatcher::new(options.clone()).expect("SIFT"),
        FrameMatcher::new(options.clone()).expect("SIFT"),
    ];
    let mut held = None;
    hold_starved_ratios(matchers.iter_mut(), &mut held, true);
    assert!(matchers.iter().all(|m| m.options.starved_ratios.is_empty()));
    assert!(matchers.iter().all(|m| m.options.ratio == options.ratio));
    assert_eq!(held, Some(options.starved_ratios.clone()));
    hold_starved_ratios(matchers.iter_mut(), &mut held, true);
    assert_eq!(held, Some(options.starved_ratios.clone()));
    hold_starved_ratios(matchers.iter_mut(), &mut held, false);
    assert!(matchers
        .iter()
        .all(|m| m.options.starved_ratios == options.starved_ratios));
    assert_eq!(held, None);
    hold_starved_ratios(matchers.iter_mut(), &mut held, false);
    assert!(matchers
        .iter()
        .all(|m| m.options.starved_ratios == options.starved_ratios));
}

/// A keyframe's matches carried by Lucas-Kanade into the next frame land where that
/// frame's pose projects their world points. Both frames are the model's own renders, a
/// third of a second apart at 80 m/s with a degree of yaw between them, so the answer is
/// known exactly; the tracks must hold it to a pixel.
#[test]
fn tracked_matches_land_where_the_next_pose_sees_their_points() {
    let (world, camera, mount, mut renderer, local) = range_scene();
    let pose_at = |north_m: f64, yaw_deg: f64| {
        let ground = world.terrain_down_at(north_m, 0.0).expect("on the terrain");
        let body = BodyPose {
            position: local.geodetic_of(&Vector3::new(north_m, 0.0, ground - 450.0)),
            rpy_rad: Vector3::new(0.0, (-5f64).to_radians(), yaw_deg.to_radians()),
        };
        ViewPose::from_body(&local, &body, &mount.rot_s_to_b, &mount.translation_m)
    };
    let (first, second) = (pose_at(-900.0, 0.0), pose_at(-873.3, 1.0));
    let views = renderer.render(&[first, second]).expect("render");
    let mut matcher = FrameMatcher::new(MatchOptions::default()).expect("SIFT");
    let real = matcher
        .frame_features(&views[0].gray, &camera)
        .expect("features");
    let synthetic = matcher.render_features(&views[0]).expect("render features");
    let matched = matcher
        .match_features(&real, &camera, &synthetic, &views[0], &first)
        .expect("the keyframe matches its own render");
    let [w, h] = camera.size;
    let from = Pyramid::new(&views[0].gray, w, h).expect("pyramid");
    let to = Pyramid::new(&views[1].gray, w, h).expect("pyramid");
    let from_px: Vec<Vector2<f64>> = matched.inliers.iter().map(|c| c.real_px).collect();
    let steps = track(&from, &to, &from_px).expect("tracks");
    let mut errors: Vec<f64> = matched
        .inliers
        .iter()
        .zip(&steps)
        .filter_map(|(c, step)| {
            let seen = camera.project(&second.to_camera(&c.point_local_m))?;
            Some((step.as_ref()?.px - seen).norm())
        })
        .collect();
    errors.sort_by(f64::total_cmp);
    let (n, median, p90) = (
        errors.len(),
        errors[errors.len() / 2],
        errors[errors.len() * 9 / 10],
    );
    eprintln!(
        "{n} of {} matches tracked; error median {median:.2} px, p90 {p90:.2} px",
        matched.inliers.len()
    );
    assert!(
        n * 10 >= matched.inliers.len() * 8,
        "{n} of {}",
        matched.inliers.len()
    );
    assert!(
        median < 0.5 && p90 < 1.0,
        "median {median:.2} px, p90 {p90:.2} px"
    );
}

/// The frame is the model's own render at the true pose; the prior is 300 m east of it.
/// Of the wide search's eight renders (300 m steps) the one 300 m west of the prior sees
/// exactly what the frame does, so it must win.
#[test]
fn the_wide_search_picks_the_render_that_sees_what_the_frame_sees() {
    let (world, camera, mount, mut renderer, local) = range_scene();
    let body_at = |north_m: f64, east_m: f64| {
        let ground = world
            .terrain_down_at(north_m, east_m)
            .expect("on the terrain");
        BodyPose {
            position: local.geodetic_of(&Vector3::new(north_m, east_m, ground - 450.0)),
            rpy_rad: Vector3::new(0.0, (-5f64).to_radians(), 0.0),
        }
    };
    let pose_of = |body: &BodyPose| {
        ViewPose::from_body(&local, body, &mount.rot_s_to_b, &mount.translation_m)
    };
    let truth = body_at(-900.0, 0.0);
    let real_view = renderer
        .render(&[pose_of(&truth)])
        .expect("render")
        .remove(0);
    let mut matcher = FrameMatcher::new(MatchOptions::default()).expect("SIFT");
    let real = matcher
        .frame_features(&real_view.gray, &camera)
        .expect("features");
    // The prior keeps the truth's height: the grid moves only north and east.
    let mut prior = truth;
    prior.position =
        LocalTangentFrame::new(truth.position).geodetic_of(&Vector3::new(0.0, 300.0, 0.0));
    let prior_pose = pose_of(&prior);
    let mut viewer = Viewer {
        renderer,
        matcher,
        camera,
        mount,
        local,
    };
    let (_, _, matches, cell) =
        best_of_grid(&mut viewer, &real, &prior, &prior_pose, [300.0, 300.0])
            .expect("a render of the grid matches");
    eprintln!("best cell {cell:?}: {} inliers", matches.inliers.len());
    assert_eq!(cell, [0, -1]);
    assert!(matches.inliers.len() > 100, "{}", matches.inliers.len());
}
