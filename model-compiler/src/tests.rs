//! Known answers for the ingest and the mesher, and the error bound verified at every post by
//! an evaluator written apart from the mesher's own scan (exact integer inside tests).

use std::path::PathBuf;

use crate::ingest::{read_dted, read_hgt, GeoidGrid, Heightfield, VerticalDatum};
use crate::simplify::{simplify, verify_at_every_post as verify};

/// The project's copies of real data (`tiles/`, with provenance).
fn tiles(path: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../tiles")
        .join(path)
}

/// The sample manifest at `path` (from the repository's root), its sources named by absolute
/// paths into `tiles/`, so that it builds from any folder.
fn sample_manifest(path: &str) -> String {
    let file = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join(path);
    std::fs::read_to_string(file)
        .expect("manifest")
        .replace("../../tiles/", &format!("{}/", tiles("").display()))
}

fn synthetic(width: usize, height: usize, f: impl Fn(f64, f64) -> f64) -> Heightfield {
    let heights_m = (0..height)
        .flat_map(|r| (0..width).map(move |c| (r, c)))
        .map(|(r, c)| f(c as f64, r as f64) as f32)
        .collect();
    Heightfield {
        width,
        height,
        heights_m,
        north_lat_deg: 1.0,
        west_lon_deg: 0.0,
        lat_spacing_deg: 1e-3,
        lon_spacing_deg: 1e-3,
        datum: VerticalDatum::Wgs84Ellipsoid,
        voids_filled: 0,
        positions_deg: None,
        first_post: [0, 0],
        grid_posts: [width, height],
    }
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
    let field = synthetic(129, 97, |x, y| {
        40.0 * (x / 17.0).sin() * (y / 11.0).cos() + 0.01 * (x - 64.0).powi(2)
    });
    for bound in [8.0, 2.0, 0.5] {
        let tin = simplify(&field, bound);
        let (worst, covered) = verify(&field, &tin);
        assert!(covered, "a post outside every triangle at bound {bound}");
        assert!(worst <= bound + 1e-4, "bound {bound}: worst {worst}");
        assert!(
            (tin.max_error_m - worst).abs() < 1e-6,
            "reported {} vs verified {worst}",
            tin.max_error_m
        );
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
    let dted = read_dted(&tiles("dted1-n00e006/n00_e006_3arc_v2.dt1")).expect("dted");
    let hgt = read_hgt(&tiles("dted1-n00e006/N00E006.hgt")).expect("hgt");
    assert_eq!((dted.width, dted.height), (1201, 1201));
    assert_eq!(
        dted.heights_m, hgt.heights_m,
        "the same SRTM data in two formats"
    );
    assert_eq!(dted.voids_filled, 4072, "the tile's documented void count");
    assert!((dted.north_lat_deg - 1.0).abs() < 1e-12 && dted.west_lon_deg == 6.0);
    assert!((dted.lat_spacing_deg - 3.0 / 3600.0).abs() < 1e-15);
    let highest = dted.heights_m.iter().cloned().fold(f32::MIN, f32::max);
    assert_eq!(highest, 1979.0, "the tile's documented maximum");
}

#[test]
fn the_real_dted_crop_is_within_its_bound_at_every_post() {
    let tile = read_dted(&tiles("dted1-n00e006/n00_e006_3arc_v2.dt1")).expect("dted");
    let crop = tile.crop(176, 176, 1025, 1025).expect("crop");
    let tin = simplify(&crop, 4.0);
    let (worst, covered) = verify(&crop, &tin);
    assert!(covered && worst <= 4.0 + 1e-4, "worst {worst}");
}

/// hmm's own meshes of the same crop (pydelatin 0.4.0, its C++ triangulator, run on this
/// crop's heights by `tests/reference/hmm_mesh.py`; `make bench` runs it beside ours): the
/// triangle counts at 4, 1 and 0.5 m.
#[test]
fn the_real_dted_crop_meshes_to_hmm_triangle_count_within_its_bound() {
    let tile = read_dted(&tiles("dted1-n00e006/n00_e006_3arc_v2.dt1")).expect("dted");
    let crop = tile.crop(176, 176, 1025, 1025).expect("crop");
    for (bound, hmm_triangles) in [(4.0, 129_854), (1.0, 179_386), (0.5, 188_538)] {
        let tin = simplify(&crop, bound);
        let (worst, covered) = verify(&crop, &tin);
        assert!(
            covered && worst <= bound + 1e-6,
            "bound {bound}: worst {worst}"
        );
        assert!(
            tin.triangles.len() <= hmm_triangles,
            "bound {bound}: {} triangles, hmm {hmm_triangles}",
            tin.triangles.len()
        );
    }
}

/// The mesh is a Delaunay triangulation of its vertices: spade's Delaunay triangulation of the
/// same vertices has every edge the mesh has, but where four vertices lie on one circle (a
/// grid's posts often do), where either diagonal is Delaunay.
#[test]
fn the_mesh_is_delaunay_as_spade_triangulates_its_vertices() {
    use spade::{DelaunayTriangulation, Point2, Triangulation};
    let tile = read_dted(&tiles("dted1-n00e006/n00_e006_3arc_v2.dt1")).expect("dted");
    let crop = tile.crop(176, 176, 1025, 1025).expect("crop");
    let tin = simplify(&crop, 4.0);
    let ours: std::collections::BTreeSet<(u32, u32)> = tin
        .triangles
        .iter()
        .flat_map(|t| (0..3).map(move |k| (t[k].min(t[(k + 1) % 3]), t[k].max(t[(k + 1) % 3]))))
        .collect();
    let mut spade_mesh: DelaunayTriangulation<Point2<f64>> = DelaunayTriangulation::new();
    let mut ours_of = Vec::new();
    for (i, v) in tin.vertices.iter().enumerate() {
        let handle = spade_mesh.insert(Point2::new(v[0], v[1])).expect("finite");
        if handle.index() >= ours_of.len() {
            ours_of.resize(handle.index() + 1, usize::MAX);
        }
        ours_of[handle.index()] = i;
    }
    assert_eq!(
        spade_mesh.num_vertices(),
        tin.vertices.len(),
        "a vertex twice"
    );
    assert_eq!(spade_mesh.num_inner_faces(), tin.triangles.len());
    let cocircular = |a: [f64; 3], b: [f64; 3], c: [f64; 3], d: [f64; 3]| {
        let q = [a, b, c, d].map(|p| [p[0] as i128 - d[0] as i128, p[1] as i128 - d[1] as i128]);
        let lifted = q.map(|p| p[0] * p[0] + p[1] * p[1]);
        q[0][0] * (q[1][1] * lifted[2] - lifted[1] * q[2][1])
            - q[0][1] * (q[1][0] * lifted[2] - lifted[1] * q[2][0])
            + lifted[0] * (q[1][0] * q[2][1] - q[1][1] * q[2][0])
            == 0
    };
    let mut differing = 0;
    for edge in spade_mesh.undirected_edges() {
        let [a, b] = edge.vertices().map(|v| ours_of[v.fix().index()] as u32);
        if ours.contains(&(a.min(b), a.max(b))) {
            continue;
        }
        differing += 1;
        let directed = edge.as_directed();
        let across = [directed.opposite_vertex(), directed.rev().opposite_vertex()];
        let [Some(c), Some(d)] = across.map(|v| v.map(|v| ours_of[v.fix().index()])) else {
            panic!("a border edge of spade's that the mesh lacks");
        };
        let p = |i: usize| tin.vertices[i];
        assert!(
            cocircular(p(a as usize), p(b as usize), p(c), p(d)),
            "spade's edge {a}-{b} is missing from the mesh and not a cocircular flip"
        );
    }
    assert!(
        differing < ours.len() / 4,
        "{differing} of {} edges differ",
        ours.len()
    );
}

/// Any box of an image's texels, resampled alone (reading only the pixels it needs), is that
/// box of the whole image's texels, byte for byte: what lets a tile job resample its own tiles.
#[test]
fn a_box_of_texels_resampled_alone_is_that_box_of_the_whole() {
    let dsm = crate::ingest::read_geotiff_elevation(
        &tiles("napa-naip-lidar-1m/dsm_min.tif"),
        VerticalDatum::Wgs84Ellipsoid,
    )
    .expect("geotiff");
    let (lat, lon) = dsm.post_position_deg(dsm.height / 2, dsm.width / 2);
    let frame = vanspr_geodesy::LocalTangentFrame::new(vanspr_geodesy::Geodetic::from_degrees(
        lat, lon, 0.0,
    ));
    let source = crate::ingest::ImagerySource::open(
        &tiles("napa-naip-lidar-1m/naip.tif"),
        None,
        &frame,
        [-300.0, -300.0, 300.0, 300.0],
        0.7,
    )
    .expect("naip");
    let [width, height] = source.size;
    assert!(width > 200 && height > 200, "{width} x {height}");
    let whole = source.resample(&frame, 0..height, 0..width).expect("whole");
    assert!(whole.coverage.iter().filter(|c| **c == 255).count() > width * height / 2);
    // Boxes that start and end between the coordinates' lattice points, on the image's edges
    // and inside it.
    for (rows, columns) in [
        (37..201, 13..150),
        (0..9, 0..width),
        (height - 5..height, 3..4),
    ] {
        let part = source
            .resample(&frame, rows.clone(), columns.clone())
            .expect("part");
        assert_eq!((part.width, part.height), (columns.len(), rows.len()));
        for (k, r) in rows.clone().enumerate() {
            let from = r * width + columns.start;
            let to = k * columns.len();
            let n = columns.len();
            assert_eq!(part.gray[to..to + n], whole.gray[from..from + n], "row {r}");
            assert_eq!(
                part.coverage[to..to + n],
                whole.coverage[from..from + n],
                "row {r}"
            );
        }
    }
}

#[test]
fn damaged_files_are_refused_with_the_reason() {
    let dir = std::env::temp_dir().join(format!("vworld-ingest-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let original = std::fs::read(tiles("dted1-n00e006/n00_e006_3arc_v2.dt1")).expect("dted");
    let truncated = dir.join("truncated.dt1");
    std::fs::write(&truncated, &original[..original.len() - 100]).expect("write");
    assert!(read_dted(&truncated)
        .expect_err("truncated")
        .to_string()
        .contains("truncated"));
    let mut flipped = original.clone();
    flipped[3428 + 2414 * 600 + 100] ^= 0x10;
    let bad = dir.join("flipped.dt1");
    std::fs::write(&bad, &flipped).expect("write");
    assert!(read_dted(&bad)
        .expect_err("bit flip")
        .to_string()
        .contains("data record 600: checksum"));
    let not_dted = dir.join("not.dt1");
    std::fs::write(&not_dted, vec![0u8; 5000]).expect("write");
    assert!(read_dted(&not_dted)
        .expect_err("not dted")
        .to_string()
        .contains("not a DTED file"));
    assert!(read_dted(&dir.join("missing.dt1"))
        .expect_err("missing")
        .to_string()
        .contains("missing.dt1"));
    let voids = dir.join("N10E010.hgt");
    std::fs::write(&voids, [0x80u8, 0x00].repeat(1201 * 1201)).expect("write");
    assert!(read_hgt(&voids)
        .expect_err("all void")
        .to_string()
        .contains("every post is a void"));
    let short = dir.join("N11E010.hgt");
    std::fs::write(&short, vec![0u8; 1000]).expect("write");
    assert!(read_hgt(&short)
        .expect_err("size")
        .to_string()
        .contains("1201 or 3601"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn egm96_heights_become_ellipsoidal_through_the_geoid() {
    let geoid = GeoidGrid::egm96().expect("proj-data");
    let tile = read_dted(&tiles("dted1-n00e006/n00_e006_3arc_v2.dt1")).expect("dted");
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

// The Napa lidar DSM is NAD83 / UTM 10N (EPSG:26910) at 1 m. A post is its pixel's centre;
// PROJ's own command line (cs2cs, from proj-bin) places that centre independently.
#[test]
fn a_utm_geotiff_post_lands_where_proj_puts_it() {
    let path = tiles("napa-naip-lidar-1m/dsm_min.tif");
    let field = crate::ingest::read_geotiff_elevation(&path, VerticalDatum::Wgs84Ellipsoid)
        .expect("geotiff");
    assert_eq!((field.width, field.height), (184, 211));
    // Pixel (row 10, col 20): corner E 560312 + 20, N 4238669 - 10, centre half a metre in.
    let (e, n) = (560_312.0 + 20.5, 4_238_669.0 - 10.5);
    let out = std::process::Command::new("cs2cs")
        .args(["-f", "%.9f", "EPSG:26910", "EPSG:4326"])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .spawn()
        .and_then(|mut child| {
            use std::io::Write;
            child
                .stdin
                .take()
                .expect("stdin")
                .write_all(format!("{e} {n}\n").as_bytes())?;
            child.wait_with_output()
        })
        .expect("cs2cs (proj-bin) runs");
    let text = String::from_utf8_lossy(&out.stdout);
    let fields: Vec<f64> = text
        .split_whitespace()
        .take(2)
        .map(|v| v.parse().expect("number"))
        .collect();
    let (lat_proj, lon_proj) = (fields[0], fields[1]);
    let (lat, lon) = field.post_position_deg(10, 20);
    let frame = vanspr_geodesy::LocalTangentFrame::new(vanspr_geodesy::Geodetic::from_degrees(
        lat_proj, lon_proj, 0.0,
    ));
    let miss = frame
        .ned_of(&vanspr_geodesy::Geodetic::from_degrees(lat, lon, 0.0))
        .xy()
        .norm();
    assert!(
        miss < 0.1,
        "{miss} m from PROJ's position ({lat}, {lon}) vs ({lat_proj}, {lon_proj})"
    );
    assert!(
        (12.0..32.0).contains(&field.at(10, 20)),
        "the DSM's documented range 12.1-31.5 m"
    );
}

#[test]
fn an_unreadable_or_ungeoreferenced_raster_is_refused() {
    let dir = std::env::temp_dir().join(format!("vworld-raster-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let corrupt = dir.join("corrupt.tif");
    let mut bytes = std::fs::read(tiles("napa-naip-lidar-1m/dsm_min.tif")).expect("tif");
    bytes.truncate(600);
    std::fs::write(&corrupt, &bytes).expect("write");
    let err = crate::ingest::read_geotiff_elevation(&corrupt, VerticalDatum::Wgs84Ellipsoid)
        .expect_err("corrupt")
        .to_string();
    assert!(err.contains("corrupt.tif"), "{err}");
    let plain = dir.join("plain.png");
    let status = std::process::Command::new("gdal_translate")
        .args([
            "-q",
            "-of",
            "PNG",
            "-ot",
            "Byte",
            "-scale",
            "-co",
            "WORLDFILE=NO",
        ])
        .arg(tiles("napa-naip-lidar-1m/dsm_min.tif"))
        .arg(&plain)
        .status()
        .expect("gdal_translate (gdal-bin) runs");
    assert!(status.success());
    let _ = std::fs::remove_file(dir.join("plain.png.aux.xml"));
    let err = crate::ingest::read_geotiff_elevation(&plain, VerticalDatum::Wgs84Ellipsoid)
        .expect_err("no georeference")
        .to_string();
    assert!(
        err.contains("georeference") || err.contains("coordinate reference"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// Height of a TIN along the vertical line x = `x` at row `y` (grid coordinates), from the
/// triangle containing the point; None outside the mesh.
fn height_at(tin: &crate::simplify::Tin, x: f64, y: f64) -> Option<f64> {
    tin.triangles.iter().find_map(|t| {
        let v = t.map(|i| tin.vertices[i as usize]);
        let det =
            (v[1][0] - v[0][0]) * (v[2][1] - v[0][1]) - (v[2][0] - v[0][0]) * (v[1][1] - v[0][1]);
        if det.abs() < 1e-12 {
            return None;
        }
        let w1 = ((x - v[0][0]) * (v[2][1] - v[0][1]) - (v[2][0] - v[0][0]) * (y - v[0][1])) / det;
        let w2 = ((v[1][0] - v[0][0]) * (y - v[0][1]) - (x - v[0][0]) * (v[1][1] - v[0][1])) / det;
        let w0 = 1.0 - w1 - w2;
        (w0 >= -1e-9 && w1 >= -1e-9 && w2 >= -1e-9)
            .then(|| w0 * v[0][2] + w1 * v[1][2] + w2 * v[2][2])
    })
}

// Two tiles of the real crop meshed apart at different bounds: along their shared border the
// gap never exceeds the sum of the bounds, which the coarser tile's skirt (twice its bound)
// covers.
#[test]
fn neighbouring_tiles_at_different_levels_leave_no_crack_their_skirts_do_not_cover() {
    let tile = read_dted(&tiles("dted1-n00e006/n00_e006_3arc_v2.dt1")).expect("dted");
    let west = tile.crop(700, 560, 129, 129).expect("west");
    let east = tile.crop(700, 688, 129, 129).expect("east");
    let (coarse, fine) = (4.0, 1.0);
    let (west_tin, east_tin) = (simplify(&west, coarse), simplify(&east, fine));
    let mut worst_gap: f64 = 0.0;
    for step in 0..=128 * 8 {
        let y = step as f64 / 8.0;
        let (a, b) = (
            height_at(&west_tin, 128.0, y).expect("west border"),
            height_at(&east_tin, 0.0, y).expect("east border"),
        );
        worst_gap = worst_gap.max((a - b).abs());
    }
    assert!(
        worst_gap <= coarse + fine + 1e-6,
        "gap {worst_gap} m along the border"
    );
    let mut skirted = west_tin.clone();
    let added = crate::simplify::add_skirts(&mut skirted, 2.0 * coarse);
    let boundary_edges = added / 2;
    assert!(boundary_edges >= 4 && added == skirted.triangles.len() - west_tin.triangles.len());
    assert!(2.0 * coarse >= worst_gap, "the skirt is deep enough");
}

/// A window of columns `[first, first + width)` of a north-up raster as a GeoTIFF (written
/// through a GDAL VRT, which a manifest may not name itself): the same pixels, CRS and
/// nodata, its own geotransform (a tile of a mosaic).
fn column_window(source: &std::path::Path, first: usize, width: usize, out: &std::path::Path) {
    let ds = gdal::Dataset::open(source).expect("open the source");
    let gt = ds.geo_transform().expect("geotransform");
    let (_, height) = ds.raster_size();
    let wkt = ds.spatial_ref().and_then(|s| s.to_wkt()).expect("CRS");
    let escape = |t: &str| {
        t.replace('&', "&amp;")
            .replace('<', "&lt;")
            .replace('"', "&quot;")
    };
    let mut bands = String::new();
    for b in 1..=ds.raster_count() {
        let band = ds.rasterband(b).expect("band");
        let nodata = band
            .no_data_value()
            .map(|v| format!("<NoDataValue>{v}</NoDataValue>"))
            .unwrap_or_default();
        bands += &format!(
            r#"<VRTRasterBand dataType="UInt16" band="{b}">{nodata}<SimpleSource><SourceFilename relativeToVRT="0">{}</SourceFilename><SourceBand>{b}</SourceBand><SrcRect xOff="{first}" yOff="0" xSize="{width}" ySize="{height}"/><DstRect xOff="0" yOff="0" xSize="{width}" ySize="{height}"/></SimpleSource></VRTRasterBand>"#,
            escape(&source.display().to_string())
        );
    }
    let origin_x = gt[0] + first as f64 * gt[1];
    let vrt = out.with_extension("vrt");
    std::fs::write(
        &vrt,
        format!(
            r#"<VRTDataset rasterXSize="{width}" rasterYSize="{height}"><SRS>{}</SRS><GeoTransform>{origin_x}, {}, {}, {}, {}, {}</GeoTransform>{bands}</VRTDataset>"#,
            escape(&wkt),
            gt[1],
            gt[2],
            gt[3],
            gt[4],
            gt[5]
        ),
    )
    .expect("write the VRT");
    let window = gdal::Dataset::open(&vrt).expect("open the VRT");
    let gtiff = gdal::DriverManager::get_driver_by_name("GTiff").expect("GTiff");
    window
        .create_copy(&gtiff, out, &Default::default())
        .expect("write the GeoTIFF");
}

/// The Napa NAIP split into a west and an east tile (16 columns shared) mosaics back to the
/// single image's texels exactly, each tile credited with its part; the same image at 4 m
/// nests as a second, coarser layer; and manifest version 1 refuses more than one source.
#[test]
fn tiles_mosaic_to_the_whole_image_and_coarser_sources_nest_as_a_layer() {
    let dir = tempfile::tempdir().expect("dir");
    let naip = tiles("napa-naip-lidar-1m/naip.tif");
    column_window(&naip, 0, 100, &dir.path().join("west.tif"));
    column_window(&naip, 84, 100, &dir.path().join("east.tif"));
    let block = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../worlds/napa/block.toml");
    let single = crate::build::build_package(&block, &dir.path().join("single.vw"))
        .expect("the block builds");

    let text = std::fs::read_to_string(&block).expect("manifest");
    let dsm = tiles("napa-naip-lidar-1m/dsm_min.tif");
    let imagery = |path: &std::path::Path, gsd_m: f64| {
        format!(
            "[[imagery]]\npath = {:?}\ngsd_m = {gsd_m}\n",
            path.display().to_string()
        )
    };
    let original =
        "[[imagery]]\npath = \"../../tiles/napa-naip-lidar-1m/naip.tif\"\ngsd_m = 1.0\nce90_m = 5.0\n";
    assert!(text.contains(original));
    let mosaic_text = text
        .replace("vworld-manifest/1", "vworld-manifest/2")
        .replace(
            "../../tiles/napa-naip-lidar-1m/dsm_min.tif",
            &dsm.display().to_string(),
        )
        .replace(
            original,
            &[
                imagery(&naip, 4.0),
                imagery(&dir.path().join("west.tif"), 1.0),
                imagery(&dir.path().join("east.tif"), 1.0),
            ]
            .concat(),
        );
    let manifest = dir.path().join("mosaic.toml");
    std::fs::write(&manifest, &mosaic_text).expect("write");
    let mosaic = crate::build::build_package(&manifest, &dir.path().join("mosaic.vw"))
        .expect("the mosaic builds");

    let [fine, coarse] = mosaic.metadata.imagery_layers.as_slice() else {
        panic!("two layers: {:?}", mosaic.metadata.imagery_layers);
    };
    let whole = &single.metadata.imagery_layers[0];
    assert_eq!(
        (fine.north_m, fine.west_m, fine.size),
        (whole.north_m, whole.west_m, whole.size)
    );
    assert_eq!(
        fine.levels, whole.levels,
        "the same grid and coverage at every level"
    );
    let layer0 = |w: &vanspr_world::World| w.imagery.layer(0).expect("readable");
    assert_eq!(layer0(&mosaic), layer0(&single), "texel for texel");
    let covered: usize = layer0(&single)
        .iter()
        .map(|tile| tile[0].1.iter().filter(|c| **c == 255).count())
        .sum();
    let given: Vec<usize> = fine.sources.iter().map(|s| s.texels).collect();
    assert_eq!(given.iter().sum::<usize>(), covered);
    assert!(
        given.iter().all(|t| *t > covered / 4),
        "both tiles contribute: {given:?}"
    );
    assert_eq!(coarse.texel_m, 4.0, "the 4 m source is the coarser layer");
    assert_eq!(coarse.sources.len(), 1);

    let version_1 = mosaic_text.replace("vworld-manifest/2", "vworld-manifest/1");
    std::fs::write(&manifest, version_1).expect("write");
    let refused = crate::build::build_package(&manifest, &dir.path().join("v1.vw"))
        .expect_err("version 1 takes one source")
        .to_string();
    assert!(refused.contains("vworld-manifest/2"), "{refused}");
}

/// The Napa sources are NAD83 / UTM 10N: PROJ takes them to WGS-84 by "NAD83 to WGS 84 (1)",
/// which EPSG rates at 4 m, and the package records that for the elevation and the imagery;
/// the range world's imagery is WGS 84 / UTM 32N, a projection with no datum change (0 m).
#[test]
fn the_horizontal_datum_operation_and_its_accuracy_are_recorded() {
    let dir = tempfile::tempdir().expect("dir");
    let worlds = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../worlds");
    let napa =
        crate::build::build_package(&worlds.join("napa/block.toml"), &dir.path().join("n.vw"))
            .expect("the block builds");
    let elevation = napa.metadata.sources[0]
        .to_wgs84
        .clone()
        .expect("a GeoTIFF source");
    let imagery = napa.metadata.imagery_layers[0].sources[0]
        .to_wgs84
        .clone()
        .expect("recorded");
    for op in [&elevation, &imagery] {
        assert_eq!(op.crs, "NAD83 / UTM zone 10N");
        assert!(op.name.contains("NAD83 to WGS 84 (1)"), "{}", op.name);
        assert_eq!(op.accuracy_m, Some(4.0));
    }
    let range =
        crate::build::build_package(&worlds.join("range/range.toml"), &dir.path().join("r.vw"))
            .expect("the range builds");
    assert_eq!(
        range.metadata.sources[0].to_wgs84, None,
        "DTED is WGS-84 latitude/longitude"
    );
    for source in range
        .metadata
        .imagery_layers
        .iter()
        .flat_map(|l| &l.sources)
    {
        let op = source.to_wgs84.clone().expect("recorded");
        assert!(op.name.contains("UTM zone 32N"), "{}", op.name);
        assert_eq!(op.accuracy_m, Some(0.0));
    }
}

/// A measured OBJ mesh placed on the Napa block's terrain: its triangles reach the package as
/// read, turned by the heading, its base on the terrain, its file's checksum recorded; a mesh
/// object with dimensions, or dimensions with a mesh file, is refused by name.
#[test]
fn a_measured_obj_object_is_placed_on_the_terrain() {
    let dir = tempfile::tempdir().expect("dir");
    // A tetrahedron in glTF's frame (+Y up), its base on y = 0: 4 triangles facing out.
    std::fs::write(
        dir.path().join("tetra.obj"),
        "v 0 0 0\nv 4 0 0\nv 0 0 -2\nv 0 3 0\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n",
    )
    .expect("obj");
    let text = sample_manifest("worlds/napa/block.toml");
    let object = "\n[[object]]\nname = \"tetra\"\nshape = \"mesh\"\nmesh = \"tetra.obj\"\nlat_deg = 38.2931\nlon_deg = -122.3093\nheading_deg = 90.0\n";
    let manifest = dir.path().join("m.toml");
    std::fs::write(&manifest, format!("{text}{object}")).expect("write");
    let world = crate::build::build_package(&manifest, &dir.path().join("m.vw")).expect("builds");
    let (info, mesh) = world
        .metadata
        .objects
        .iter()
        .zip(&world.objects)
        .find(|(o, _)| o.spec.name == "tetra")
        .expect("the mesh object");
    assert_eq!((info.vertices, info.triangles), (4, 4));
    let crc = crc32fast::hash(&std::fs::read(dir.path().join("tetra.obj")).expect("read"));
    assert_eq!(info.mesh_crc32, Some(crc));
    let terrain_down = world
        .terrain_down_at(info.center_ned_m[0], info.center_ned_m[1])
        .expect("on the terrain");
    assert!(
        (info.center_ned_m[2] - terrain_down).abs() < 0.6,
        "the base sits on the terrain"
    );
    // glTF +X (4 m) is object left; heading 90 turns object forward to east, so left is north.
    let top = mesh
        .vertices
        .iter()
        .map(|v| v[2])
        .fold(f32::INFINITY, f32::min);
    assert!((top + 3.0).abs() < 1e-5, "3 m tall: {top}");
    let north = mesh
        .vertices
        .iter()
        .map(|v| v[0])
        .fold(f32::NEG_INFINITY, f32::max);
    assert!(
        (north - 4.0).abs() < 1e-5,
        "the 4 m edge points north: {north}"
    );

    for (bad, expected) in [
        (
            object.replace(
                "mesh = \"tetra.obj\"\n",
                "mesh = \"tetra.obj\"\nsize_m = [1.0, 1.0, 1.0]\n",
            ),
            "no dimensions",
        ),
        (
            object.replace(
                "shape = \"mesh\"",
                "shape = \"box\"\nsize_m = [1.0, 1.0, 1.0]",
            ),
            "only for shape",
        ),
        (object.replace("tetra.obj", "gone.obj"), "gone.obj"),
    ] {
        std::fs::write(&manifest, format!("{text}{bad}")).expect("write");
        let err = crate::build::build_package(&manifest, &dir.path().join("bad.vw"))
            .expect_err("refused")
            .to_string();
        assert!(err.contains(expected) && err.contains("tetra"), "{err}");
    }
}

/// A textured OBJ: its photo becomes a grayscale texture at texture_px on the longest side,
/// its texture coordinates reach the package with OBJ's v turned to glTF's (down from the
/// top), and the runtime reads both back; a texture on a box, which has no texture
/// coordinates, is refused by name.
#[test]
fn a_textured_obj_object_carries_its_texture_into_the_package() {
    let dir = tempfile::tempdir().expect("dir");
    std::fs::write(
        dir.path().join("tetra.obj"),
        "v 0 0 0\nv 4 0 0\nv 0 0 -2\nv 0 3 0\nvt 0 0\nvt 1 0\nvt 0 1\nvt 1 1\n\
         f 1/1 3/3 2/2\nf 1/1 2/2 4/4\nf 1/1 4/4 3/3\nf 2/2 3/3 4/4\n",
    )
    .expect("obj");
    image::RgbImage::from_fn(100, 50, |x, _| {
        if x < 50 {
            image::Rgb([0, 0, 0])
        } else {
            image::Rgb([255, 255, 255])
        }
    })
    .save(dir.path().join("photo.png"))
    .expect("photo");
    let text = sample_manifest("worlds/napa/block.toml");
    let object = "\n[[object]]\nname = \"tetra\"\nshape = \"mesh\"\nmesh = \"tetra.obj\"\ntexture = \"photo.png\"\ntexture_px = 50\nlat_deg = 38.2931\nlon_deg = -122.3093\n";
    let manifest = dir.path().join("m.toml");
    std::fs::write(&manifest, format!("{text}{object}")).expect("write");
    let world = crate::build::build_package(&manifest, &dir.path().join("m.vw")).expect("builds");
    let k = world
        .metadata
        .objects
        .iter()
        .position(|o| o.spec.name == "tetra")
        .expect("the object");
    let info = &world.metadata.objects[k];
    assert_eq!(info.texture_size, Some([50, 25]));
    let photo = crc32fast::hash(&std::fs::read(dir.path().join("photo.png")).expect("read"));
    assert_eq!(info.texture_crc32, Some(photo));
    let texture = world.object_textures[k].as_ref().expect("textured");
    assert_eq!((texture.width, texture.height), (50, 25));
    assert!(
        texture.gray[0] < 5 && texture.gray[49] > 250,
        "dark left, bright right"
    );
    assert_eq!(texture.uv.len(), 4);
    assert!(
        texture.uv.contains(&[0.0, 1.0]) && texture.uv.contains(&[1.0, 0.0]),
        "{:?}",
        texture.uv
    );
    assert!(
        world
            .object_textures
            .iter()
            .enumerate()
            .all(|(i, t)| i == k || t.is_none()),
        "the other objects keep their gray"
    );

    let boxed = "\n[[object]]\nname = \"tetra\"\nshape = \"box\"\nsize_m = [1.0, 1.0, 1.0]\ntexture = \"photo.png\"\nlat_deg = 38.2931\nlon_deg = -122.3093\n";
    std::fs::write(&manifest, format!("{text}{boxed}")).expect("write");
    let err = crate::build::build_package(&manifest, &dir.path().join("b.vw"))
        .expect_err("refused")
        .to_string();
    assert!(
        err.contains("tetra") && err.contains("texture coordinates"),
        "{err}"
    );
}

/// The Napa NAIP at 8 cm texels is 2300 x 2638: a layer of 2 x 2 tiles of 2048. Untiled it
/// has the coverage the 1 m build has (71 % of the block, GDAL's share of valid pixels) and
/// its luma mean; each tile's coarser levels are its own box averages.
#[test]
fn a_layer_wider_than_a_tile_is_cut_into_tiles_that_keep_its_texels() {
    let dir = tempfile::tempdir().expect("dir");
    let block = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../worlds/napa/block.toml");
    let text = sample_manifest("worlds/napa/block.toml");
    let fine = dir.path().join("fine.toml");
    std::fs::write(&fine, text.replace("gsd_m = 1.0", "gsd_m = 0.08")).expect("write");
    let coarse = crate::build::build_package(&block, &dir.path().join("c.vw")).expect("1 m");
    let world = crate::build::build_package(&fine, &dir.path().join("f.vw")).expect("8 cm");
    let layer = &world.metadata.imagery_layers[0];
    assert_eq!(
        (layer.tile_texels, layer.tiles),
        (2048, [2, 2]),
        "{:?}",
        layer.size
    );
    let [w, h] = layer.size;
    let world_layer = world.imagery.layer(0).expect("readable");
    let image = vanspr_world::imagery::untile(&world_layer, 2048, 2, w, h);
    let covered = image.coverage.iter().filter(|c| **c == 255).count() as f64 / (w * h) as f64;
    assert!(
        (covered - coarse.metadata.imagery_layers[0].levels[0].1).abs() < 0.01,
        "{covered}"
    );
    let mean = |img: &vanspr_world::imagery::Raster| {
        let v: Vec<f64> = img
            .gray
            .iter()
            .zip(&img.coverage)
            .filter(|(_, c)| **c == 255)
            .map(|(g, _)| *g as f64)
            .collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    let l = &coarse.metadata.imagery_layers[0];
    let coarse_image = vanspr_world::imagery::untile(
        &coarse.imagery.layer(0).expect("readable"),
        l.tile_texels,
        l.tiles[0],
        l.size[0],
        l.size[1],
    );
    assert!((mean(&image) - mean(&coarse_image)).abs() < 1.0);
    for tile in &world_layer {
        let finest = vanspr_world::imagery::Raster {
            width: 2048,
            height: 2048,
            gray: tile[0].0.clone(),
            coverage: tile[0].1.clone(),
        };
        let next = vanspr_world::imagery::downsample(&finest);
        assert_eq!(tile[1], (next.gray, next.coverage));
    }
}

/// Two builds of the range world around one stated origin with `[grid] anchor = "origin"`, from
/// DTED crops of 151 and 191 posts, hold the same imagery tiles, byte for byte, and the same
/// terrain tile wherever the smaller crop has one whole (every finest tile not cut by its edge):
/// their lattices are fixed to the origin, not to each crop's corner.
#[test]
fn worlds_of_two_extents_around_one_origin_share_their_tiles_on_its_lattice() {
    use std::collections::HashMap;
    let dir = tempfile::tempdir().expect("dir");
    let text = sample_manifest("worlds/range/range.toml").replacen(
            "name = \"range\"",
            "name = \"range\"\n\n[origin]\nlat_deg = 0.31\nlon_deg = 6.715\nh_m = 98.0\n\n[grid]\nanchor = \"origin\"\nterrain_tile_intervals = 16",
            1,
        );
    assert!(text.contains("crop = [753, 783, 151, 151]"));
    let sections = |name: &str, crop: &str| {
        let path = dir.path().join(name);
        std::fs::write(&path, text.replace("crop = [753, 783, 151, 151]", crop)).expect("write");
        let (sections, _) = crate::build::build(&path, &mut |_| {}).expect("build");
        let metadata: vanspr_world::metadata::Metadata =
            serde_json::from_slice(&sections[0].bytes).expect("metadata");
        let bytes: HashMap<String, Vec<u8>> =
            sections.into_iter().map(|s| (s.name, s.bytes)).collect();
        (metadata, bytes)
    };
    let (small, small_bytes) = sections("small.toml", "crop = [753, 783, 151, 151]");
    let (large, large_bytes) = sections("large.toml", "crop = [733, 763, 191, 191]");
    assert_eq!(small.imagery_layers.len(), 2);
    for (a, b) in small.imagery_layers.iter().zip(&large.imagery_layers) {
        assert_eq!(
            (a.north_m, a.west_m, a.size, a.tiles),
            (b.north_m, b.west_m, b.size, b.tiles)
        );
        assert!(a.on_origin_lattice(), "whole tiles from the origin: {a:?}");
    }
    let imagery: Vec<&String> = small_bytes
        .keys()
        .filter(|n| n.starts_with("imagery/"))
        .collect();
    assert!(imagery.len() > 40, "{} imagery sections", imagery.len());
    for name in imagery {
        assert!(small_bytes[name] == large_bytes[name], "{name} differs");
    }
    // The small crop's finest tiles: 16-post blocks from the origin's post (75 posts into
    // the crop), cut at 11 and 139 posts by its edges, so 8 x 8 whole ones.
    let finest = |m: &vanspr_world::metadata::Metadata| m.terrain.iter().map(|t| t.level).max();
    let level = finest(&small).expect("terrain");
    assert_eq!(finest(&large), Some(level));
    let mesh = |bytes: &HashMap<String, Vec<u8>>, index: usize| {
        (
            bytes[&format!("terrain/{index}/vertices")].clone(),
            bytes[&format!("terrain/{index}/triangles")].clone(),
        )
    };
    let large_meshes: Vec<_> = (0..large.terrain.len())
        .filter(|&i| large.terrain[i].level == level)
        .map(|i| (large.terrain[i].center_ned_m, mesh(&large_bytes, i)))
        .collect();
    let shared = (0..small.terrain.len())
        .filter(|&i| small.terrain[i].level == level)
        .filter(|&i| {
            let (center, own) = (small.terrain[i].center_ned_m, mesh(&small_bytes, i));
            large_meshes.iter().any(|(c, m)| *c == center && *m == own)
        })
        .count();
    assert_eq!(shared, 64, "finest tiles the two worlds share");
}

/// A window of the Napa lidar DSM (29 % of its posts are voids, some in blocks of tens of
/// posts) read alone is the whole raster's: the same heights to the bit (its voids filled as
/// the whole raster fills them), positions and void count; and `post_of` finds each post
/// back. Windows on the raster's edges, across its voids, of one row, and of a crop.
#[test]
fn a_raster_window_is_the_whole_rasters_posts() {
    use crate::ingest::{read_geotiff_elevation, RasterElevation};
    let path = tiles("napa-naip-lidar-1m/dsm_min.tif");
    let datum = VerticalDatum::Wgs84Ellipsoid;
    let whole = read_geotiff_elevation(&path, datum).expect("the DSM");
    assert_eq!([whole.width, whole.height], [184, 211]);
    assert!(whole.voids_filled > 10_000);
    let raster = RasterElevation::open(&path, datum).expect("opens");
    let same = |window: &Heightfield, of: &Heightfield, [r0, c0, rows, cols]: [usize; 4]| {
        let expected = of.window(r0, c0, rows, cols).expect("inside");
        assert_eq!(window.first_post, [r0, c0]);
        let bits = |f: &Heightfield| f.heights_m.iter().map(|h| h.to_bits()).collect::<Vec<_>>();
        assert_eq!(
            bits(window),
            bits(&expected),
            "heights of {:?}",
            [r0, c0, rows, cols]
        );
        assert_eq!(window.positions_deg, expected.positions_deg);
    };
    let mut rereads = 0;
    for w in [
        [0, 0, 20, 30],
        [50, 60, 40, 40],
        [100, 10, 111, 50],
        [0, 150, 211, 34],
        [30, 30, 1, 100],
        [120, 90, 16, 16],
    ] {
        let before = raster.posts_read();
        let window = raster.window(w).expect("a window");
        rereads += usize::from(raster.posts_read() - before > (w[2] + 32) * (w[3] + 32));
        same(&window, &whole, w);
        assert_eq!(window.voids_filled, raster.void_count(w).expect("voids"));
        for (k, [lat, lon]) in window
            .positions_deg
            .iter()
            .flatten()
            .enumerate()
            .step_by(37)
        {
            let [row, col] = raster.post_of(*lat, *lon).expect("on the grid");
            let (r, c) = (w[0] + k / w[3], w[1] + k % w[3]);
            assert!((row - r as f64).abs() < 1e-6 && (col - c as f64).abs() < 1e-6);
        }
    }
    assert!(
        rereads > 0,
        "some window needed a wider margin for its voids"
    );
    // A crop reads the raster's posts from its corner, its voids filled from beyond it.
    let mut cropped = RasterElevation::open(&path, datum).expect("opens");
    cropped.crop([40, 30, 150, 120]).expect("crop");
    assert_eq!(cropped.grid_posts(), [120, 150]);
    let window = cropped.window([10, 20, 60, 50]).expect("a window");
    let expected = whole.window(50, 50, 60, 50).expect("inside");
    assert_eq!(window.heights_m, expected.heights_m);
    assert_eq!(window.positions_deg, expected.positions_deg);
    assert!(
        cropped.window([100, 0, 51, 10]).is_err(),
        "outside the crop"
    );
}

/// The nearest post of a projected grid, found by walking towards it, is the one a search of
/// every post finds, for points over the Napa and Brighton DSMs (UTM grids), between their
/// posts and up to six spacings off their edges; and the walk finds it for nearly all.
#[test]
fn the_nearest_post_of_a_projected_grid_is_the_exhaustive_searchs() {
    use crate::ingest::{nearest_by_search, read_geotiff_elevation, walked_nearest};
    for file in [
        "napa-naip-lidar-1m/dsm_min.tif",
        "brighton-beach-20cm/brighton_dsm_20cm.tif",
    ] {
        let field =
            read_geotiff_elevation(&tiles(file), VerticalDatum::Wgs84Ellipsoid).expect("DSM");
        let positions = field.positions_deg.as_ref().expect("projected");
        let (nw, se) = (positions[0], positions[positions.len() - 1]);
        let (mut compared, mut walked) = (0, 0);
        for i in (-6..=(field.height as i64 + 6)).step_by(3) {
            for j in (-6..=(field.width as i64 + 6)).step_by(7) {
                let t = |k: i64, n: usize| (k as f64 + 0.37) / (n - 1) as f64;
                let at = [
                    nw[0] + t(i, field.height) * (se[0] - nw[0]),
                    nw[1] + t(j, field.width) * (se[1] - nw[1]),
                ];
                let searched = nearest_by_search(positions, at).expect("posts");
                if let Some(found) = walked_nearest(positions, field.width, at) {
                    assert_eq!(found, searched, "{file} at {at:?}");
                    walked += 1;
                }
                let expected = (searched.1 <= 1.5 * field.lat_spacing_deg)
                    .then(|| field.heights_m[searched.0] as f64);
                assert_eq!(field.height_at(at[0], at[1]), expected, "{file} at {at:?}");
                compared += 1;
            }
        }
        assert!(
            compared > 1000 && walked * 100 >= compared * 95,
            "{walked} of {compared} walked"
        );
    }
}
