//! Known answers for the ingest and the mesher, and the error bound verified at every post by
//! an evaluator written apart from the mesher's own scan (exact integer inside tests).

use std::path::PathBuf;

use crate::ingest::{read_dted, read_hgt, GeoidGrid, Heightfield, VerticalDatum};
use crate::simplify::{simplify, verify_at_every_post as verify};

fn shared(path: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data").join(path)
}

fn synthetic(width: usize, height: usize, f: impl Fn(f64, f64) -> f64) -> Heightfield {
    let heights_m = (0..height).flat_map(|r| (0..width).map(move |c| (r, c))).map(|(r, c)| f(c as f64, r as f64) as f32).collect();
    Heightfield { width, height, heights_m, north_lat_deg: 1.0, west_lon_deg: 0.0, lat_spacing_deg: 1e-3, lon_spacing_deg: 1e-3, datum: VerticalDatum::Wgs84Ellipsoid, voids_filled: 0 }
}

#[test]
fn a_plane_needs_two_triangles() {
    let field = synthetic(65, 33, |x, y| 100.0 + 0.5 * x - 0.25 * y);
    let tin = simplify(&field, 0.01);
    assert_eq!(tin.triangles.len(), 2);
    let (worst, covered) = verify(&field, &tin);
    assert!(worst < 1e-4 && covered);
}

#[test]
fn a_curved_surface_is_within_its_bound_at_every_post() {
    let field = synthetic(129, 97, |x, y| 40.0 * (x / 17.0).sin() * (y / 11.0).cos() + 0.01 * (x - 64.0).powi(2));
    for bound in [8.0, 2.0, 0.5] {
        let tin = simplify(&field, bound);
        let (worst, covered) = verify(&field, &tin);
        assert!(covered, "a post outside every triangle at bound {bound}");
        assert!(worst <= bound + 1e-4, "bound {bound}: worst {worst}");
        assert!((tin.max_error_m - worst).abs() < 1e-6, "reported {} vs verified {worst}", tin.max_error_m);
    }
    // Tighter bounds need more triangles.
    assert!(simplify(&field, 0.5).triangles.len() > simplify(&field, 2.0).triangles.len());
}

#[test]
fn the_mesh_is_the_same_on_every_run() {
    let field = synthetic(65, 65, |x, y| ((x * 0.3).sin() + (y * 0.2).cos()) * 10.0);
    assert_eq!(simplify(&field, 0.3), simplify(&field, 0.3));
}

#[test]
fn dted_and_hgt_readers_agree_on_the_real_tile() {
    let dted = read_dted(&shared("dted1-n00e006/n00_e006_3arc_v2.dt1")).expect("dted");
    let hgt = read_hgt(&shared("dted1-n00e006/N00E006.hgt")).expect("hgt");
    assert_eq!((dted.width, dted.height), (1201, 1201));
    assert_eq!(dted.heights_m, hgt.heights_m, "the same SRTM data in two formats");
    assert_eq!(dted.voids_filled, 4072, "the tile's documented void count");
    assert!((dted.north_lat_deg - 1.0).abs() < 1e-12 && dted.west_lon_deg == 6.0);
    assert!((dted.lat_spacing_deg - 3.0 / 3600.0).abs() < 1e-15);
    let highest = dted.heights_m.iter().cloned().fold(f32::MIN, f32::max);
    assert_eq!(highest, 1979.0, "the tile's documented maximum");
}

#[test]
fn the_real_dted_crop_is_within_its_bound_at_every_post() {
    let tile = read_dted(&shared("dted1-n00e006/n00_e006_3arc_v2.dt1")).expect("dted");
    let crop = tile.crop(176, 176, 1025, 1025).expect("crop");
    let tin = simplify(&crop, 4.0);
    let (worst, covered) = verify(&crop, &tin);
    assert!(covered && worst <= 4.0 + 1e-4, "worst {worst}");
}

#[test]
fn damaged_files_are_refused_with_the_reason() {
    let dir = std::env::temp_dir().join(format!("vworld-ingest-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let original = std::fs::read(shared("dted1-n00e006/n00_e006_3arc_v2.dt1")).expect("dted");
    let truncated = dir.join("truncated.dt1");
    std::fs::write(&truncated, &original[..original.len() - 100]).expect("write");
    assert!(read_dted(&truncated).expect_err("truncated").to_string().contains("truncated"));
    let mut flipped = original.clone();
    flipped[3428 + 2414 * 600 + 100] ^= 0x10;
    let bad = dir.join("flipped.dt1");
    std::fs::write(&bad, &flipped).expect("write");
    assert!(read_dted(&bad).expect_err("bit flip").to_string().contains("data record 600: checksum"));
    let not_dted = dir.join("not.dt1");
    std::fs::write(&not_dted, vec![0u8; 5000]).expect("write");
    assert!(read_dted(&not_dted).expect_err("not dted").to_string().contains("not a DTED file"));
    assert!(read_dted(&dir.join("missing.dt1")).expect_err("missing").to_string().contains("missing.dt1"));
    let voids = dir.join("N10E010.hgt");
    std::fs::write(&voids, [0x80u8, 0x00].repeat(1201 * 1201)).expect("write");
    assert!(read_hgt(&voids).expect_err("all void").to_string().contains("every post is a void"));
    let short = dir.join("N11E010.hgt");
    std::fs::write(&short, vec![0u8; 1000]).expect("write");
    assert!(read_hgt(&short).expect_err("size").to_string().contains("1201 or 3601"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn egm96_heights_become_ellipsoidal_through_the_geoid() {
    let geoid = GeoidGrid::egm96().expect("proj-data");
    let tile = read_dted(&shared("dted1-n00e006/n00_e006_3arc_v2.dt1")).expect("dted");
    let mut converted = tile.crop(600, 600, 3, 3).expect("crop");
    let original = converted.clone();
    converted.to_ellipsoidal(&geoid);
    assert_eq!(converted.datum, VerticalDatum::Wgs84Ellipsoid);
    let (lat, lon) = original.post_position_deg(1, 1);
    let n = geoid.undulation_m(lat, lon);
    // Off Sao Tome the geoid is about 17-18 m above the ellipsoid.
    assert!((15.0..20.0).contains(&n), "{n}");
    assert!((converted.at(1, 1) - original.at(1, 1) - n as f32).abs() < 1e-3);
    let again = converted.clone();
    converted.to_ellipsoidal(&geoid);
    assert_eq!(converted, again, "converting twice does nothing");
}
