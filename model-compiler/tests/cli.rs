//! `vworld build` and `vworld info` through their files, and every bad input they refuse.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use vanspr_geodesy::{Geodetic, LocalTangentFrame};

fn vworld(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_vworld"))
        .args(args)
        .output()
        .expect("run vworld")
}

fn repo(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(path)
}

/// The sample manifest at `path` (from the repository's root), its sources named by absolute
/// paths into `tiles/`, so that it builds from any folder.
fn sample_manifest(path: &str) -> String {
    std::fs::read_to_string(repo(path))
        .expect("manifest")
        .replace("../../tiles", &repo("tiles").display().to_string())
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A small terrain manifest over a crop of the real tile, written to `dir`.
fn manifest(dir: &Path, extra: &str, crop: &str) -> PathBuf {
    let tile = repo("tiles/dted1-n00e006/n00_e006_3arc_v2.dt1");
    let text = format!(
        "format = \"vworld-manifest/1\"\nname = \"t\"\n{extra}\n[[elevation]]\npath = {:?}\nkind = \"dted\"\nvertical_datum = \"egm96\"\ncrop = {crop}\n[terrain]\nlod_max_error_m = [8.0, 2.0]\n",
        tile.display().to_string()
    );
    let path = dir.join("world.toml");
    std::fs::write(&path, text).expect("manifest");
    path
}

fn build(dir: &Path, extra: &str) -> PathBuf {
    let out = dir.join("t.vw");
    let b = vworld(&[
        "build",
        manifest(dir, extra, "[780, 640, 101, 101]")
            .to_str()
            .expect("utf-8"),
        "-o",
        out.to_str().expect("utf-8"),
        "--quiet",
    ]);
    assert!(b.status.success(), "{}", stderr(&b));
    out
}

#[test]
fn a_built_package_reads_back_with_its_levels_and_georeference() {
    let dir = tempfile::tempdir().expect("dir");
    let out = build(dir.path(), "");
    let info = vworld(&["info", out.to_str().expect("utf-8")]);
    assert!(info.status.success(), "{}", stderr(&info));
    let text = String::from_utf8_lossy(&info.stdout);
    assert!(
        text.contains("checksums ok")
            && text.contains("extent      N -")
            && text.contains("terrain 1   bound 2.00 m")
            && text.contains("skirts 4.0 m deep"),
        "{text}"
    );
    let world = vanspr_world::World::open(&out).expect("open");
    let json = vworld(&["info", "--json", out.to_str().expect("utf-8")]);
    assert!(json.status.success(), "{}", stderr(&json));
    let json: serde_json::Value = serde_json::from_slice(&json.stdout).expect("info --json");
    let origin = &json["origin"];
    assert_eq!(
        [&origin["lat_deg"], &origin["lon_deg"], &origin["h_m"]].map(|v| v.as_f64()),
        world.metadata.origin.map(Some),
        "{origin}"
    );
    // The crop's north-west post (tile row 780, column 640) is a vertex of every level: it
    // must land at its own latitude and longitude within 0.1 m.
    let m = &world.metadata;
    let frame = LocalTangentFrame::new(Geodetic::from_degrees(
        m.origin[0],
        m.origin[1],
        m.origin[2],
    ));
    let post = Geodetic::from_degrees(1.0 - 780.0 / 1200.0, 6.0 + 640.0 / 1200.0, 0.0);
    for level in 0..2 {
        let tiles = world.level(level).expect("readable");
        let nearest = tiles
            .iter()
            .flat_map(|(info, mesh)| mesh.vertices.iter().map(move |v| (info.center_ned_m, *v)))
            .map(|(c, v)| {
                frame.geodetic_of(&nalgebra::Vector3::new(
                    c[0] + v[0] as f64,
                    c[1] + v[1] as f64,
                    c[2] + v[2] as f64,
                ))
            })
            .map(|g| {
                LocalTangentFrame::new(Geodetic { h_m: g.h_m, ..post })
                    .ned_of(&g)
                    .xy()
                    .norm()
            })
            .fold(f64::INFINITY, f64::min);
        assert!(
            nearest < 0.1,
            "level {level}: the corner post is {nearest} m from its place"
        );
    }
}

#[test]
fn damaged_and_newer_packages_are_refused_by_name() {
    let dir = tempfile::tempdir().expect("dir");
    let out = build(dir.path(), "");
    let good = std::fs::read(&out).expect("read");
    let cases: [(&str, Vec<u8>, &str); 4] = [
        (
            "truncated.vw",
            good[..good.len() - 1000].to_vec(),
            "truncated",
        ),
        (
            "flipped.vw",
            {
                let mut b = good.clone();
                b[good.len() / 2] ^= 1;
                b
            },
            "checksum mismatch",
        ),
        (
            "newer.vw",
            {
                // A package from a newer vworld: its header, checksum included, is whole.
                let mut b = good.clone();
                b[8] = 9;
                let crc = crc32fast::hash(&b[..60]);
                b[60..64].copy_from_slice(&crc.to_le_bytes());
                b
            },
            "format version 9 is newer",
        ),
        (
            "version-bit-flipped.vw",
            {
                let mut b = good.clone();
                b[9] ^= 1;
                b
            },
            "the header is damaged (its version field reads 259",
        ),
    ];
    for (name, bytes, expected) in cases {
        let path = dir.path().join(name);
        std::fs::write(&path, bytes).expect("write");
        let o = vworld(&["info", path.to_str().expect("utf-8")]);
        assert_eq!(o.status.code(), Some(2), "{name}");
        assert!(
            stderr(&o).contains(expected) && stderr(&o).contains(name),
            "{name}: {}",
            stderr(&o)
        );
    }
}

#[test]
fn the_same_manifest_builds_the_same_bytes() {
    let (a, b) = (
        tempfile::tempdir().expect("dir"),
        tempfile::tempdir().expect("dir"),
    );
    let (pa, pb) = (build(a.path(), ""), build(b.path(), ""));
    assert_eq!(std::fs::read(pa).expect("a"), std::fs::read(pb).expect("b"));
}

#[test]
fn bad_manifests_are_refused_with_the_reason() {
    let dir = tempfile::tempdir().expect("dir");
    let run = |text: String| {
        let path = dir.path().join("bad.toml");
        std::fs::write(&path, text).expect("write");
        let o = vworld(&[
            "build",
            path.to_str().expect("utf-8"),
            "-o",
            dir.path().join("x.vw").to_str().expect("utf-8"),
        ]);
        assert_eq!(o.status.code(), Some(2));
        stderr(&o)
    };
    let good = std::fs::read_to_string(manifest(dir.path(), "", "[780, 640, 101, 101]"))
        .expect("manifest");
    assert!(run(good.replace("egm96", "wgs84-ellipsoid")).contains("heights are EGM96"));
    assert!(run(good.replace("[8.0, 2.0]", "[2.0, 8.0]")).contains("decreasing"));
    assert!(run(good.replace("n00_e006_3arc_v2.dt1", "missing.dt1")).contains("missing.dt1"));
    assert!(
        run(good.replace("[780, 640, 101, 101]", "[1200, 0, 101, 101]")).contains("does not fit")
    );
    assert!(run(good.replace("kind = \"dted\"", "kind = \"tiff\"")).contains("not known"));
    assert!(
        run(good.replace("vworld-manifest/1", "vworld-manifest/7")).contains("this vworld reads")
    );
    assert!(run(good.replace("name = \"t\"", "name = \"t\"\ncolour = 3")).contains("colour"));
    // TOML's nan and inf would build a package whose own reader refuses it: refused by key.
    let with_accuracy = |le90: &str| good.replace("crop =", &format!("le90_m = {le90}\ncrop ="));
    assert!(run(with_accuracy("nan")).contains("elevation[0].le90_m is NaN"));
    assert!(run(with_accuracy("inf")).contains("elevation[0].le90_m is inf"));
    assert!(run(with_accuracy("-2.0")).contains("accuracy cannot be negative"));
    let origin = |lat: &str| {
        good.replace(
            "name = \"t\"",
            &format!("name = \"t\"\norigin = {{ lat_deg = {lat}, lon_deg = 6.5, h_m = 0.0 }}"),
        )
    };
    assert!(run(origin("200.0")).contains("origin.lat_deg: 200 is not a latitude"));
    assert!(run(origin("-nan")).contains("origin.lat_deg is NaN"));
    // A source that is a folder or an empty file is said as such, not "entity not found".
    assert!(run(good.replace("/n00_e006_3arc_v2.dt1", "")).contains("is a folder"));
    let empty = dir.path().join("empty.dt1");
    std::fs::write(&empty, b"").expect("empty file");
    let tile = repo("tiles/dted1-n00e006/n00_e006_3arc_v2.dt1");
    assert!(
        run(good.replace(&tile.display().to_string(), &empty.display().to_string()))
            .contains("is empty (0 bytes)")
    );
    assert!(
        !dir.path().join("x.vw").exists(),
        "a failed build leaves no package"
    );
}

// Written by hand, read back by the gltf crate's importer: the counts and the georeference
// (east, up, south) survive.
#[test]
fn an_exported_level_imports_as_gltf() {
    let dir = tempfile::tempdir().expect("dir");
    let out = build(dir.path(), "");
    let glb = dir.path().join("t.glb");
    let e = vworld(&[
        "export",
        out.to_str().expect("utf-8"),
        "--gltf",
        glb.to_str().expect("utf-8"),
        "--lod",
        "1",
    ]);
    assert!(e.status.success(), "{}", stderr(&e));
    let world = vanspr_world::World::open(&out).expect("open");
    let (document, buffers, _) = gltf::import(&glb).expect("a valid glTF file");
    let mesh = document.meshes().next().expect("a mesh");
    let primitive = mesh.primitives().next().expect("a primitive");
    let reader = primitive.reader(|b| Some(&buffers[b.index()]));
    let positions: Vec<[f32; 3]> = reader.read_positions().expect("positions").collect();
    let indices: Vec<u32> = reader.read_indices().expect("indices").into_u32().collect();
    let tiles = world.level(1).expect("readable");
    let vertices: usize = tiles.iter().map(|(_, m)| m.vertices.len()).sum();
    let triangles: usize = tiles.iter().map(|(_, m)| m.triangles.len()).sum();
    assert_eq!((positions.len(), indices.len()), (vertices, triangles * 3));
    let (_, first) = tiles.first().expect("a tile");
    assert_eq!(
        positions[0],
        [
            first.vertices[0][1],
            -first.vertices[0][2],
            -first.vertices[0][0]
        ]
    );
    let bad = vworld(&[
        "export",
        out.to_str().expect("utf-8"),
        "--gltf",
        glb.to_str().expect("utf-8"),
        "--lod",
        "5",
    ]);
    assert!(
        stderr(&bad).contains("level 5 does not exist"),
        "{}",
        stderr(&bad)
    );
}

// The Napa block: DSM and NAIP on one UTM grid. The imagery's coverage must match the share of
// valid NAIP pixels (71.4 %, from GDAL's own statistics) and its mean luma the source's.
#[test]
fn imagery_is_resampled_with_its_coverage_and_brightness() {
    let dir = tempfile::tempdir().expect("dir");
    let out = dir.path().join("napa.vw");
    let b = vworld(&[
        "build",
        repo("worlds/napa/block.toml").to_str().expect("utf-8"),
        "-o",
        out.to_str().expect("utf-8"),
        "--quiet",
    ]);
    assert!(b.status.success(), "{}", stderr(&b));
    let world = vanspr_world::World::open(&out).expect("open");
    let info = world.metadata.imagery_layers.first().expect("imagery");
    let (gsd, covered) = info.levels[0];
    assert_eq!(gsd, 1.0);
    assert!((covered - 0.714).abs() < 0.03, "covered {covered}");
    let [w, h] = info.size;
    let layer = world.imagery.layer(0).expect("readable");
    let image = vanspr_world::imagery::untile(&layer, info.tile_texels, info.tiles[0], w, h);
    let (gray, coverage) = (&image.gray, &image.coverage);
    let ours: Vec<f64> = gray
        .iter()
        .zip(coverage)
        .filter(|(_, c)| **c == 255)
        .map(|(g, _)| *g as f64)
        .collect();
    let ours_mean = ours.iter().sum::<f64>() / ours.len() as f64;
    let ds = gdal::Dataset::open(repo("tiles/napa-naip-lidar-1m/naip.tif")).expect("naip");
    let band = |b: usize| {
        ds.rasterband(b)
            .and_then(|r| r.read_band_as::<f64>())
            .expect("band")
            .into_shape_and_vec()
            .1
    };
    let (r, g, bl) = (band(1), band(2), band(3));
    let source: Vec<f64> = (0..r.len())
        .filter(|i| r[*i] != 256.0)
        .map(|i| 0.299 * r[i] + 0.587 * g[i] + 0.114 * bl[i])
        .collect();
    let source_mean = source.iter().sum::<f64>() / source.len() as f64;
    assert!(
        (ours_mean - source_mean).abs() < 0.02 * source_mean,
        "mean luma {ours_mean} vs source {source_mean}"
    );
    assert!(
        layer[0]
            .windows(2)
            .all(|w| w[1].0.len() * 4 == w[0].0.len()),
        "each level a quarter of the last"
    );
}

#[test]
fn imagery_that_misses_the_terrain_is_refused() {
    let dir = tempfile::tempdir().expect("dir");
    let naip = repo("tiles/napa-naip-lidar-1m/naip.tif");
    let m = manifest(dir.path(), "", "[780, 640, 101, 101]");
    let text = std::fs::read_to_string(&m).expect("manifest").replace(
        "[terrain]",
        &format!(
            "[[imagery]]\npath = {:?}\ngsd_m = 100.0\n[terrain]",
            naip.display().to_string()
        ),
    );
    std::fs::write(&m, text).expect("write");
    let o = vworld(&[
        "build",
        m.to_str().expect("utf-8"),
        "-o",
        dir.path().join("x.vw").to_str().expect("utf-8"),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("does not overlap the terrain"),
        "{}",
        stderr(&o)
    );
}

// The container stands on the terrain where the manifest puts it, its top 2.59 m above its
// base; the tank's base is at its stated height.
#[test]
fn objects_are_placed_on_the_terrain_or_at_their_height() {
    let dir = tempfile::tempdir().expect("dir");
    let out = dir.path().join("napa.vw");
    let b = vworld(&[
        "build",
        repo("worlds/napa/block.toml").to_str().expect("utf-8"),
        "-o",
        out.to_str().expect("utf-8"),
        "--quiet",
    ]);
    assert!(b.status.success(), "{}", stderr(&b));
    let world = vanspr_world::World::open(&out).expect("open");
    let m = &world.metadata;
    let frame = LocalTangentFrame::new(Geodetic::from_degrees(
        m.origin[0],
        m.origin[1],
        m.origin[2],
    ));
    let conex = &m.objects[0];
    let expected = frame.ned_of(&Geodetic::from_degrees(
        38.29300,
        -122.30950,
        conex.base_h_m,
    ));
    assert!((nalgebra::Vector3::from(conex.center_ned_m) - expected).norm() < 0.01);
    assert!(
        (12.0..32.0).contains(&conex.base_h_m),
        "on the DSM: {}",
        conex.base_h_m
    );
    let top = world.objects[0]
        .vertices
        .iter()
        .map(|v| -v[2] as f64)
        .fold(f64::MIN, f64::max);
    assert!((top - 2.59).abs() < 1e-5, "{top}");
    // Heading 30 degrees: the container's long axis points 30 degrees east of north.
    let far = world.objects[0]
        .vertices
        .iter()
        .max_by(|a, b| (a[0] * a[0] + a[1] * a[1]).total_cmp(&(b[0] * b[0] + b[1] * b[1])))
        .expect("vertex");
    let bearing = (far[1] as f64)
        .atan2(far[0] as f64)
        .to_degrees()
        .rem_euclid(180.0);
    let half_diagonal_bearing = (30.0 + (2.44f64 / 6.06).atan().to_degrees()).rem_euclid(180.0);
    let other = (30.0 - (2.44f64 / 6.06).atan().to_degrees()).rem_euclid(180.0);
    assert!(
        (bearing - half_diagonal_bearing).abs() < 0.01 || (bearing - other).abs() < 0.01,
        "{bearing}"
    );
    assert_eq!(m.objects[1].base_h_m, 18.0);
}

#[test]
fn objects_off_the_terrain_or_degenerate_are_refused() {
    let dir = tempfile::tempdir().expect("dir");
    let run = |object: &str| {
        let text = sample_manifest("worlds/napa/block.toml");
        let cut = text.find("[[object]]").expect("objects");
        let path = dir.path().join("bad.toml");
        std::fs::write(&path, format!("{}{object}", &text[..cut])).expect("write");
        let o = vworld(&[
            "build",
            path.to_str().expect("utf-8"),
            "-o",
            dir.path().join("x.vw").to_str().expect("utf-8"),
        ]);
        assert_eq!(o.status.code(), Some(2));
        stderr(&o)
    };
    assert!(run("[[object]]\nname = \"far\"\nshape = \"box\"\nsize_m = [1.0, 1.0, 1.0]\nlat_deg = 38.4\nlon_deg = -122.3\n").contains("outside the terrain"));
    // A stated height does not excuse a position off the terrain (a typed latitude).
    assert!(run("[[object]]\nname = \"far\"\nshape = \"box\"\nsize_m = [1.0, 1.0, 1.0]\nlat_deg = 38.4\nlon_deg = -122.3\nbase_h_m = 18.0\n").contains("outside the terrain"));
    assert!(run("[[object]]\nname = \"typo\"\nshape = \"box\"\nsize_m = [1.0, 1.0, 1.0]\nlat_deg = 200.0\nlon_deg = -122.3095\nbase_h_m = 18.0\n").contains("200 is not a latitude"));
    assert!(run("[[object]]\nname = \"spun\"\nshape = \"box\"\nsize_m = [1.0, 1.0, 1.0]\nlat_deg = 38.293\nlon_deg = -122.3095\nheading_deg = nan\n").contains("object[0].heading_deg is NaN"));
    assert!(run("[[object]]\nname = \"flat\"\nshape = \"box\"\nsize_m = [1.0, 0.0, 1.0]\nlat_deg = 38.293\nlon_deg = -122.3095\n").contains("degenerate"));
    assert!(run(
        "[[object]]\nname = \"odd\"\nshape = \"cone\"\nlat_deg = 38.293\nlon_deg = -122.3095\n"
    )
    .contains("not known"));
    assert!(run("[[object]]\nname = \"mixed\"\nshape = \"box\"\ndiameter_m = 2.0\nlat_deg = 38.293\nlon_deg = -122.3095\n").contains("size_m"));
}

// A JPEG with a world file carries no CRS: the manifest names it, and without it the build
// says so.
#[test]
fn a_jpeg_with_a_world_file_takes_its_crs_from_the_manifest() {
    let dir = tempfile::tempdir().expect("dir");
    let jpeg = dir.path().join("naip.jpg");
    let status = Command::new("gdal_translate")
        .args([
            "-q",
            "-of",
            "JPEG",
            "-ot",
            "Byte",
            "-b",
            "1",
            "-b",
            "2",
            "-b",
            "3",
            "-co",
            "WORLDFILE=YES",
        ])
        .arg(repo("tiles/napa-naip-lidar-1m/naip.tif"))
        .arg(&jpeg)
        .status()
        .expect("gdal_translate (gdal-bin) runs");
    assert!(status.success() && dir.path().join("naip.wld").is_file());
    let _ = std::fs::remove_file(dir.path().join("naip.jpg.aux.xml"));
    let base = sample_manifest("worlds/napa/block.toml");
    let cut = base.find("[[object]]").expect("objects");
    let with_jpeg = base[..cut].replace(
        &repo("tiles/napa-naip-lidar-1m/naip.tif")
            .display()
            .to_string(),
        &jpeg.display().to_string(),
    );
    let build = |text: String| {
        let path = dir.path().join("jpeg.toml");
        std::fs::write(&path, text).expect("write");
        vworld(&[
            "build",
            path.to_str().expect("utf-8"),
            "-o",
            dir.path().join("j.vw").to_str().expect("utf-8"),
            "--quiet",
        ])
    };
    let without = build(with_jpeg.clone());
    assert_eq!(without.status.code(), Some(2));
    assert!(
        stderr(&without).contains("no coordinate reference system"),
        "{}",
        stderr(&without)
    );
    // Given as elevation, the same JPEG is not told to add `crs =`, which [[elevation]] refuses.
    let dsm = repo("tiles/napa-naip-lidar-1m/dsm_min.tif")
        .display()
        .to_string();
    let as_elevation = build(base[..cut].replace(&dsm, &jpeg.display().to_string()));
    assert_eq!(as_elevation.status.code(), Some(2));
    let said = stderr(&as_elevation);
    assert!(
        said.contains("an elevation grid must carry its own") && !said.contains("crs = "),
        "{said}"
    );
    let with = build(with_jpeg.replace("gsd_m = 1.0", "gsd_m = 1.0\ncrs = \"EPSG:26910\""));
    assert!(with.status.success(), "{}", stderr(&with));
    let world = vanspr_world::World::open(&dir.path().join("j.vw")).expect("open");
    let covered = world
        .metadata
        .imagery_layers
        .first()
        .expect("imagery")
        .levels[0]
        .1;
    assert!(
        covered > 0.9,
        "the JPEG has no nodata, so it covers the block: {covered}"
    );
}

#[test]
fn render_writes_the_view_depth_and_mask_and_refuses_bad_poses() {
    let dir = tempfile::tempdir().expect("temp dir");
    let package = build(dir.path(), "");
    let world = vanspr_world::World::open(&package).expect("open");
    let camera = repo("model-compiler/tests/fixtures/thesis-camera.yaml");
    let (out, depth, mask) = (
        dir.path().join("v.png"),
        dir.path().join("d.exr"),
        dir.path().join("m.png"),
    );
    // 600 m above the origin, nose 10 degrees up (the camera 2.5 down): sky above, terrain below.
    let o = world.metadata.origin;
    let pose = format!("{},{},{},0,10,45", o[0], o[1], o[2] + 600.0);
    let r = vworld(&[
        "render",
        package.to_str().expect("utf-8"),
        "--camera",
        camera.to_str().expect("utf-8"),
        "--pose",
        &pose,
        "-o",
        out.to_str().expect("utf-8"),
        "--depth",
        depth.to_str().expect("utf-8"),
        "--mask",
        mask.to_str().expect("utf-8"),
    ]);
    assert!(r.status.success(), "{}", stderr(&r));
    let gray = image::open(&out).expect("png").to_luma8();
    assert_eq!(gray.dimensions(), (800, 533));
    let classes = image::open(&mask).expect("mask").to_luma8();
    // No imagery in this world: terrain is 128, sky 0 (the top rows look above the horizon).
    assert_eq!(classes.get_pixel(400, 500).0[0], 128);
    assert_eq!(classes.get_pixel(400, 0).0[0], 0);
    let exr = exr::prelude::read_first_flat_layer_from_file(&depth).expect("exr");
    assert_eq!(exr.layer_data.size.width(), 800);
    for bad in ["1,2,3", "95,0,0,0,0,0", "a,b,c,d,e,f", "0,0,NaN,0,0,0"] {
        let r = vworld(&[
            "render",
            package.to_str().expect("utf-8"),
            "--camera",
            camera.to_str().expect("utf-8"),
            "--pose",
            bad,
            "-o",
            out.to_str().expect("utf-8"),
        ]);
        assert_eq!(r.status.code(), Some(2), "{bad}");
        assert!(stderr(&r).contains("--pose"), "{bad}: {}", stderr(&r));
    }
    let r = vworld(&[
        "render",
        package.to_str().expect("utf-8"),
        "--camera",
        "missing.yaml",
        "--pose",
        &pose,
        "-o",
        out.to_str().expect("utf-8"),
    ]);
    assert_eq!(r.status.code(), Some(2));
    assert!(stderr(&r).contains("missing.yaml"), "{}", stderr(&r));
}

/// The usage the issue gives, `vworld build worlds/pira/conex.toml`: the conex site builds,
/// with its container on the terrain at the range world's height for it (123.15 m), and the
/// range's inset nested in its base.
#[test]
fn the_pira_conex_world_builds_as_the_usage_says() {
    let dir = tempfile::tempdir().expect("dir");
    let out = dir.path().join("conex.vw");
    let b = vworld(&[
        "build",
        repo("worlds/pira/conex.toml").to_str().expect("utf-8"),
        "-o",
        out.to_str().expect("utf-8"),
        "--quiet",
    ]);
    assert!(b.status.success(), "{}", stderr(&b));
    let world = vanspr_world::World::open(&out).expect("open");
    let conex = &world.metadata.objects[0];
    assert_eq!(conex.spec.name, "conex");
    assert!((conex.base_h_m - 123.15).abs() < 0.01, "{}", conex.base_h_m);
    let sizes: Vec<f64> = world
        .metadata
        .imagery_layers
        .iter()
        .map(|l| l.texel_m)
        .collect();
    assert_eq!(sizes, vec![1.0, 5.0]);
}

/// `manifest`'s 2 x 2 tile jobs into `tiles`, in the order `jobs` lists them, then the index.
fn build_tile_jobs(manifest: &str, tiles: &str, jobs: &[&str]) {
    for k in jobs {
        let t = vworld(&[
            "build", manifest, "--tiles", "2", "--tile", k, "-o", tiles, "--quiet",
        ]);
        assert!(t.status.success(), "{}", stderr(&t));
    }
    let i = vworld(&[
        "build", manifest, "--tiles", "2", "--index", "-o", tiles, "--quiet",
    ]);
    assert!(i.status.success(), "{}", stderr(&i));
}

/// `manifest` built whole into `dir/whole.vw`: that package, and `dir/tiles` for its tile jobs.
fn build_whole(manifest: &str, dir: &Path) -> (PathBuf, PathBuf) {
    let whole = dir.join("whole.vw");
    let b = vworld(&[
        "build",
        manifest,
        "-o",
        whole.to_str().expect("utf-8"),
        "--quiet",
    ]);
    assert!(b.status.success(), "{}", stderr(&b));
    (whole, dir.join("tiles"))
}

/// A layer of 2 x 2 imagery tiles (the Napa NAIP at 8 cm) built as 2 x 2 tile jobs, each job
/// resampling only its own imagery tile from the source's window over it: the index's world is
/// the world built whole, texel for texel, with the whole layer's coverage at every level and
/// the source's texels added up from the tiles' counts.
#[test]
fn a_layer_split_across_tile_jobs_is_the_whole_layer() {
    let dir = tempfile::tempdir().expect("dir");
    let text = sample_manifest("worlds/napa/block.toml");
    let fine = text.replacen("gsd_m = 1.0", "gsd_m = 0.08", 1);
    assert_ne!(fine, text);
    let manifest = dir.path().join("fine.toml");
    std::fs::write(&manifest, fine).expect("manifest");
    let manifest = manifest.to_str().expect("utf-8");
    let (whole, tiles) = build_whole(manifest, dir.path());
    let t = vworld(&[
        "build",
        manifest,
        "--tiles",
        "2",
        "-o",
        tiles.to_str().expect("utf-8"),
        "--quiet",
    ]);
    assert!(t.status.success(), "{}", stderr(&t));
    let built = vanspr_world::World::open(&whole).expect("the whole opens");
    assert_eq!(
        built.metadata.imagery_layers[0].tiles,
        [2, 2],
        "four imagery tiles"
    );
    let tiled = vanspr_world::World::open(&tiles.join("napa-block.vwi")).expect("the index");
    assert_eq!(tiled.metadata, built.metadata);
    assert!(tiled == built, "the tiled world differs from the whole");
}

/// A layer longer than a whole build resamples at once (the Napa NAIP at 4 mm: over 40,000
/// texels a side) is refused by the whole build, naming tile jobs, before it is resampled.
#[test]
fn a_whole_build_refuses_a_layer_it_cannot_hold_naming_tile_jobs() {
    let dir = tempfile::tempdir().expect("dir");
    let fine =
        sample_manifest("worlds/napa/block.toml").replacen("gsd_m = 1.0", "gsd_m = 0.004", 1);
    let manifest = dir.path().join("huge.toml");
    std::fs::write(&manifest, fine).expect("manifest");
    let out = dir.path().join("huge.vw");
    let b = vworld(&[
        "build",
        manifest.to_str().expect("utf-8"),
        "-o",
        out.to_str().expect("utf-8"),
        "--quiet",
    ]);
    assert!(!b.status.success(), "a 40,000-texel layer built whole");
    let err = stderr(&b);
    assert!(
        err.contains("naip.tif") && err.contains("--tiles") && err.contains("32768"),
        "{err}"
    );
    assert!(!out.exists(), "nothing written");
}

/// The napa block (two levels, imagery, two objects) built as 2 x 2 tile jobs and indexed
/// opens as the same world as built whole: every mesh, imagery tile and object, and the
/// metadata. A tile alone is refused as not a world, a tile changed after indexing is refused
/// by the index, and an index cannot be written while a tile is missing.
#[test]
fn a_world_built_as_tile_jobs_opens_as_the_world_built_whole() {
    let dir = tempfile::tempdir().expect("dir");
    let manifest = repo("worlds/napa/block.toml");
    let manifest = manifest.to_str().expect("utf-8");
    let (whole, tiles) = build_whole(manifest, dir.path());
    let tiles_s = tiles.to_str().expect("utf-8");
    build_tile_jobs(manifest, tiles_s, &["3", "1", "0", "2"]);
    let index = tiles.join("napa-block.vwi");
    let tiled = vanspr_world::World::open(&index).expect("the index opens");
    let built = vanspr_world::World::open(&whole).expect("the whole opens");
    assert_eq!(tiled.tiles.len(), 5);
    assert_eq!(tiled.objects.len(), 2);
    assert!(tiled == built, "the tiled world differs from the whole");

    let one = tiles.join("napa-block.tile-001.vw");
    let err = vanspr_world::World::open(&one).expect_err("a tile is not a world");
    assert!(err.to_string().contains("open its index"), "{err}");
    let mut bytes = std::fs::read(&one).expect("read");
    bytes.push(0);
    std::fs::write(&one, &bytes).expect("write");
    let err = vanspr_world::World::open(&index).expect_err("a changed tile");
    assert!(
        err.to_string().contains("napa-block.tile-001.vw") && err.to_string().contains("CRC-32"),
        "{err}"
    );
    let t = vworld(&[
        "build", manifest, "--tiles", "2", "--tile", "1", "-o", tiles_s, "--quiet",
    ]);
    assert!(t.status.success(), "{}", stderr(&t));
    std::fs::remove_file(tiles.join("napa-block.tile-002.vw")).expect("rm");
    let i = vworld(&[
        "build", manifest, "--tiles", "2", "--index", "-o", tiles_s, "--quiet",
    ]);
    assert!(!i.status.success());
    assert!(
        stderr(&i).contains("napa-block.tile-002.vw"),
        "{}",
        stderr(&i)
    );
}

/// A world on the origin's lattices (`[grid] anchor = "origin"`, terrain tiles of 16 posts over
/// the Napa lidar's projected grid) built as 2 x 2 tile jobs opens as the world built whole:
/// each job builds the terrain tiles of its share of every level's lattice, however many
/// columns and rows that level has.
#[test]
fn a_world_on_the_origin_lattice_built_as_tile_jobs_opens_as_the_world_built_whole() {
    let dir = tempfile::tempdir().expect("dir");
    let text = sample_manifest("worlds/napa/block.toml")
        .replace("format = \"vworld-manifest/1\"", "format = \"vworld-manifest/2\"")
        .replacen(
            "name = \"napa-block\"",
            "name = \"napa-block\"\n\n[origin]\nlat_deg = 38.293\nlon_deg = -122.3095\nh_m = 18.0\n\n[grid]\nanchor = \"origin\"\nterrain_tile_intervals = 16",
            1,
        );
    let manifest = dir.path().join("lattice.toml");
    std::fs::write(&manifest, text).expect("write");
    let manifest = manifest.to_str().expect("utf-8");
    let (whole, tiles) = build_whole(manifest, dir.path());
    build_tile_jobs(
        manifest,
        tiles.to_str().expect("utf-8"),
        &["2", "0", "3", "1"],
    );
    let tiled = vanspr_world::World::open(&tiles.join("napa-block.vwi")).expect("the index opens");
    let built = vanspr_world::World::open(&whole).expect("the whole opens");
    let level_0 = built
        .metadata
        .terrain
        .iter()
        .filter(|t| t.level == 0)
        .count();
    assert!(
        level_0 > 1,
        "level 0 is {level_0} lattice blocks, not one tile"
    );
    assert!(built.metadata.imagery_layers[0].on_origin_lattice());
    assert!(tiled == built, "the tiled world differs from the whole");
    assert!(built.metadata.sources[0].voids_filled > 10_000);
    // A job reads its windows of the lidar grid alone: job 5 of 4 x 4 (no imagery tile of
    // its own) well under half of it, margins for the voids included.
    let job = vworld(&[
        "build",
        manifest,
        "--tiles",
        "4",
        "--tile",
        "5",
        "-o",
        dir.path().join("tiles-4").to_str().expect("utf-8"),
    ]);
    assert!(job.status.success(), "{}", stderr(&job));
    let said = String::from_utf8_lossy(&job.stdout).into_owned();
    let read: usize = said
        .split_once("(read ")
        .and_then(|(_, rest)| rest.split_whitespace().next()?.parse().ok())
        .unwrap_or_else(|| panic!("no posts read in {said:?}"));
    assert!(
        said.contains(&format!("of the {}-post", 184 * 211)),
        "{said}"
    );
    assert!(read * 2 < 184 * 211, "{said}");
}
