//! Manifest to package: `vworld build`. Version 1 compiles the terrain; imagery and objects
//! join it in later versions of the manifest (`docs/manifest.md`).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use vanspr_geodesy::{Geodetic, LocalTangentFrame};

use crate::error::BuildError;
use crate::ground::Ground;
use crate::ingest::{
    mosaic, raster_operation_to_wgs84, read_dted, read_hgt, resample_imagery, ElevationGrid,
    GeoidGrid, Heightfield, RasterElevation, VerticalDatum, MAX_TEXELS_PER_SIDE,
    MAX_WHOLE_TEXELS_PER_SIDE,
};
use crate::lattice::{GridAnchor, LayerGrid, TerrainTiling};
use crate::mesh_import::{import_mesh, ObjectMesh};
use crate::photo_texture::{photo_texture, DEFAULT_TEXTURE_PX};
use crate::simplify::simplify;
use vanspr_world::imagery::{layer_levels, tile_layer, Raster};
use vanspr_world::metadata::{
    ImageryLayer, ImagerySource, LayerSource, LodInfo, Metadata, ObjectInfo, ObjectSpec,
    SourceInfo, MAX_IMAGERY_LAYERS,
};
use vanspr_world::package::Section;

/// The `format` of the manifests this version writes in its examples; it reads
/// [`MANIFEST_FORMATS`].
pub const MANIFEST_FORMAT: &str = "vworld-manifest/2";
/// Every manifest `format` this version reads: version 1 takes at most one imagery source.
pub const MANIFEST_FORMATS: [&str; 2] = ["vworld-manifest/1", "vworld-manifest/2"];

/// A world manifest as written in TOML.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// One of [`MANIFEST_FORMATS`].
    pub format: String,
    /// World name.
    pub name: String,
    /// The package's origin; the centre of the elevation grid when absent.
    pub origin: Option<Origin>,
    /// Elevation sources (version 1 takes one).
    pub elevation: Vec<ElevationSource>,
    /// Orthoimagery: sources of one `gsd_m` mosaic into a layer, layers of different `gsd_m`
    /// nest (version 1 takes at most one source).
    #[serde(default)]
    pub imagery: Vec<ImagerySource>,
    /// Terrain meshing.
    pub terrain: TerrainOptions,
    /// Measured objects.
    #[serde(default)]
    pub object: Vec<ObjectSpec>,
    /// The map index for global capture (default: three pyramid levels of each layer).
    #[serde(default)]
    pub map_index: crate::map_index::MapIndexOptions,
    /// Where texels, imagery tiles and terrain tiles lie (default: the world's own grids).
    #[serde(default)]
    pub grid: crate::lattice::GridOptions,
}

/// An object's geometry as the package takes it.
struct ObjectGeometry {
    mesh: ObjectMesh,
    /// One texture coordinate per vertex, for a measured mesh that has them.
    uv: Option<Vec<[f32; 2]>>,
    /// CRC-32 of a measured mesh's file.
    mesh_crc32: Option<u32>,
}

/// The object's closed mesh in its own frame: parametric from its measured dimensions, or a
/// measured mesh read from `mesh` (relative to the manifest's directory `dir`).
fn object_geometry(dir: &Path, spec: &ObjectSpec) -> Result<ObjectGeometry, BuildError> {
    match (spec.shape.as_str(), &spec.mesh) {
        ("mesh", Some(file))
            if spec.size_m.is_none() && spec.diameter_m.is_none() && spec.height_m.is_none() =>
        {
            let path = dir.join(file);
            let imported = import_mesh(&path).map_err(|e| e.for_object(&spec.name))?;
            let crc = crc32fast::hash(
                &vanspr_files::read_regular(&path).map_err(BuildError::read(&path))?,
            );
            Ok(ObjectGeometry {
                mesh: imported.mesh,
                uv: imported.uv,
                mesh_crc32: Some(crc),
            })
        }
        ("mesh", _) => Err(BuildError::Invalid(format!(
            "object {:?}: a mesh takes mesh = \"file.obj|.gltf|.glb\" and no dimensions",
            spec.name
        ))),
        (_, Some(_)) => Err(BuildError::Invalid(format!(
            "object {:?}: mesh is only for shape = \"mesh\"",
            spec.name
        ))),
        _ => Ok(ObjectGeometry {
            mesh: object_shape(spec)?.mesh(),
            uv: None,
            mesh_crc32: None,
        }),
    }
}

/// A textured object's texture (photo processed) and the photo's CRC-32.
fn object_texture(
    dir: &Path,
    spec: &ObjectSpec,
    uv: Option<&Vec<[f32; 2]>>,
) -> Result<Option<(image::GrayImage, u32)>, BuildError> {
    let Some(file) = &spec.texture else {
        if spec.photo_camera.is_some() || spec.texture_px.is_some() {
            return Err(BuildError::Invalid(format!(
                "object {:?}: photo_camera and texture_px need a texture",
                spec.name
            )));
        }
        return Ok(None);
    };
    if uv.is_none() {
        return Err(BuildError::Invalid(format!(
            "object {:?}: a texture needs a mesh with texture coordinates on every vertex (OBJ vt, glTF TEXCOORD_0); boxes and cylinders have none",
            spec.name
        )));
    }
    let path = dir.join(file);
    photo_texture(
        &path,
        spec.photo_camera.as_ref(),
        spec.texture_px.unwrap_or(DEFAULT_TEXTURE_PX),
    )
    .map(Some)
    .map_err(|e| e.for_object(&spec.name))
}

fn object_shape(spec: &ObjectSpec) -> Result<crate::objects::Shape, BuildError> {
    let shape = match (
        spec.shape.as_str(),
        spec.size_m,
        spec.diameter_m,
        spec.height_m,
    ) {
        ("box", Some(size_m), None, None) => crate::objects::Shape::Box { size_m },
        ("cylinder", None, Some(diameter_m), Some(height_m)) => crate::objects::Shape::Cylinder {
            diameter_m,
            height_m,
        },
        ("box", ..) => {
            return Err(BuildError::Invalid(format!(
                "object {:?}: a box takes size_m = [length, width, height] only",
                spec.name
            )))
        }
        ("cylinder", ..) => {
            return Err(BuildError::Invalid(format!(
                "object {:?}: a cylinder takes diameter_m and height_m only",
                spec.name
            )))
        }
        (other, ..) => {
            return Err(BuildError::Invalid(format!(
                "object {:?}: shape {other:?} is not known; use \"box\", \"cylinder\" or \"mesh\"",
                spec.name
            )))
        }
    };
    shape.check().map_err(|e| e.for_object(&spec.name))?;
    Ok(shape)
}

/// The origin of the package's local NED frame, WGS-84 (height ellipsoidal).
#[derive(Clone, Copy, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Origin {
    /// Latitude, degrees.
    pub lat_deg: f64,
    /// Longitude, degrees.
    pub lon_deg: f64,
    /// Ellipsoidal height, metres.
    pub h_m: f64,
}

/// One elevation grid.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ElevationSource {
    /// File, relative to the manifest.
    pub path: PathBuf,
    /// `dted`, `hgt`, `geotiff` (any raster GDAL reads, in any CRS PROJ knows) or `exr` (one
    /// float channel, placed by `grid`).
    pub kind: String,
    /// `egm96` (DTED and SRTM always are), `egm2008` or `wgs84-ellipsoid`; a GeoTIFF's must be
    /// stated.
    pub vertical_datum: String,
    /// Posts to keep: first row, first column, rows, columns.
    pub crop: Option<[usize; 4]>,
    /// Vertical accuracy, 90 % linear error, metres (default per kind).
    pub le90_m: Option<f64>,
    /// Horizontal accuracy, 90 % circular error, metres (default per kind).
    pub ce90_m: Option<f64>,
    /// Where an EXR grid's posts are (EXR carries no georeference); only with `kind = "exr"`.
    pub grid: Option<crate::ingest::GridGeoreference>,
}

/// Terrain meshing options.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct TerrainOptions {
    /// The maximum vertical error of each level of detail, coarsest first, metres.
    pub lod_max_error_m: Vec<f64>,
}

/// Default accuracy of SRTM-derived DTED level 1: the SRTM mission's 16 m LE90 and 20 m CE90.
const SRTM_LE90_M: f64 = 16.0;
const SRTM_CE90_M: f64 = 20.0;
/// Default horizontal accuracy of an orthoimage: NAIP's 5 m CE90 (`ImagerySource::ce90_m`).
const DEFAULT_IMAGERY_CE90_M: f64 = 5.0;

/// What the build did, for the CLI to report.
#[derive(Clone, Debug, PartialEq)]
pub struct BuildReport {
    /// Triangles per level.
    pub triangles: Vec<usize>,
    /// Largest error at any post per level, metres.
    pub max_error_m: Vec<f64>,
    /// Voids filled in the elevation.
    pub voids_filled: usize,
    /// The elevation grid's posts, and how many of the source's posts were read (margins
    /// included): a tile job on the origin's lattice reads its windows alone.
    pub elevation_posts: [usize; 2],
}

/// Every number of the manifest finite: TOML allows `nan` and `inf`, which would build a package
/// whose metadata its own reader refuses. The first non-finite value, by its key.
fn non_finite_key(table: &toml::Table) -> Option<(String, f64)> {
    fn walk(value: &toml::Value, key: String) -> Option<(String, f64)> {
        match value {
            toml::Value::Float(x) if !x.is_finite() => Some((key, *x)),
            toml::Value::Array(items) => items
                .iter()
                .enumerate()
                .find_map(|(k, v)| walk(v, format!("{key}[{k}]"))),
            toml::Value::Table(t) => t.iter().find_map(|(k, v)| {
                let inner = if key.is_empty() {
                    k.clone()
                } else {
                    format!("{key}.{k}")
                };
                walk(v, inner)
            }),
            _ => None,
        }
    }
    table.iter().find_map(|(k, v)| walk(v, k.clone()))
}

/// Latitudes, longitudes and stated accuracies in their ranges, by key.
fn check_ranges(m: &Manifest) -> Result<(), BuildError> {
    let invalid =
        |key: String, problem: &str| Err(BuildError::Invalid(format!("{key}: {problem}")));
    let latitude = |key: String, v: f64| {
        if (-90.0..=90.0).contains(&v) {
            Ok(())
        } else {
            invalid(key, &format!("{v} is not a latitude (-90 to 90 degrees)"))
        }
    };
    let longitude = |key: String, v: f64| {
        if (-180.0..=360.0).contains(&v) {
            Ok(())
        } else {
            invalid(
                key,
                &format!("{v} is not a longitude (-180 to 360 degrees)"),
            )
        }
    };
    let accuracy = |key: String, v: Option<f64>| match v {
        Some(v) if v < 0.0 => invalid(key, &format!("{v} m: an accuracy cannot be negative")),
        _ => Ok(()),
    };
    if let Some(o) = &m.origin {
        latitude("origin.lat_deg".into(), o.lat_deg)?;
        longitude("origin.lon_deg".into(), o.lon_deg)?;
    }
    for (k, e) in m.elevation.iter().enumerate() {
        accuracy(format!("elevation[{k}].le90_m"), e.le90_m)?;
        accuracy(format!("elevation[{k}].ce90_m"), e.ce90_m)?;
    }
    for (k, i) in m.imagery.iter().enumerate() {
        accuracy(format!("imagery[{k}].ce90_m"), i.ce90_m)?;
    }
    for (k, o) in m.object.iter().enumerate() {
        latitude(format!("object[{k}].lat_deg ({:?})", o.name), o.lat_deg)?;
        longitude(format!("object[{k}].lon_deg ({:?})", o.name), o.lon_deg)?;
    }
    Ok(())
}

/// Parse and validate a manifest's text: every number finite, latitudes, longitudes and
/// accuracies in range, a format this vworld reads (the sources are not opened).
pub fn checked_manifest(text: &str) -> Result<Manifest, BuildError> {
    let table: toml::Table =
        toml::from_str(text).map_err(|e| BuildError::Invalid(e.to_string()))?;
    if let Some((key, value)) = non_finite_key(&table) {
        return Err(BuildError::Invalid(format!(
            "{key} is {value}: every number of a manifest must be finite"
        )));
    }
    let m: Manifest = toml::from_str(text).map_err(|e| BuildError::Invalid(e.to_string()))?;
    check_ranges(&m)?;
    if !MANIFEST_FORMATS.contains(&m.format.as_str()) {
        return Err(BuildError::Invalid(format!(
            "format is {:?}; this vworld reads {MANIFEST_FORMATS:?}",
            m.format
        )));
    }
    if m.format == MANIFEST_FORMATS[0] && m.imagery.len() > 1 {
        return Err(BuildError::Invalid(format!(
            "{} [[imagery]] sources; manifest version 1 takes at most one (mosaics and nested layers need format = {MANIFEST_FORMAT:?})",
            m.imagery.len()
        )));
    }
    if m.imagery
        .iter()
        .any(|i| !(i.gsd_m.is_finite() && i.gsd_m > 0.0))
    {
        return Err(BuildError::Invalid("imagery gsd_m must be positive".into()));
    }
    if m.elevation.len() != 1 {
        return Err(BuildError::Invalid(format!("{} [[elevation]] sources; manifest version 1 takes exactly one (mosaics come with imagery)", m.elevation.len())));
    }
    m.grid.check(m.origin.is_some())?;
    let lods = &m.terrain.lod_max_error_m;
    if lods.is_empty()
        || lods.iter().any(|e| !(e.is_finite() && *e > 0.0))
        || lods.windows(2).any(|w| w[1] >= w[0])
    {
        return Err(BuildError::Invalid(format!(
            "terrain.lod_max_error_m must be positive and decreasing, coarsest first; got {lods:?}"
        )));
    }
    Ok(m)
}

/// A source the manifest names is a file with something in it: a folder, an empty file or a
/// missing one is said as such, before a reader's own message (GDAL's is empty for all three).
fn check_source_file(path: &Path) -> Result<(), BuildError> {
    match std::fs::metadata(path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            Err(BuildError::source(path, "not found"))
        }
        Err(source) => Err(BuildError::Read {
            path: path.to_path_buf(),
            source,
        }),
        Ok(m) if m.is_dir() => Err(BuildError::source(
            path,
            "is a folder; the manifest must name a file",
        )),
        Ok(m) if !m.is_file() => Err(BuildError::Read {
            path: path.to_path_buf(),
            source: vanspr_files::require_regular(path)
                .err()
                .unwrap_or_else(|| std::io::Error::other("not a regular file")),
        }),
        Ok(m) if m.len() == 0 => Err(BuildError::source(path, "is empty (0 bytes)")),
        Ok(_) => Ok(()),
    }
}

/// The manifest's elevation source as the grid the world reads (its crop), and the file's
/// CRC-32 (read in a stream: a job's memory does not hold the file).
fn read_elevation(
    manifest_dir: &Path,
    source: &ElevationSource,
) -> Result<(ElevationGrid, u32), BuildError> {
    let path = manifest_dir.join(&source.path);
    check_source_file(&path)?;
    let datum = match source.vertical_datum.as_str() {
        "egm96" => VerticalDatum::Egm96,
        "egm2008" => VerticalDatum::Egm2008,
        "wgs84-ellipsoid" => VerticalDatum::Wgs84Ellipsoid,
        other => {
            return Err(BuildError::Invalid(format!(
                "{}: vertical_datum {other:?} is not known; use \"egm96\", \"egm2008\" or \"wgs84-ellipsoid\"",
                path.display()
            )))
        }
    };
    let held = |field| held_grid(field, source.crop, &path);
    let grid = match source.kind.as_str() {
        "dted" | "hgt" if datum != VerticalDatum::Egm96 => {
            return Err(BuildError::Invalid(format!(
                "{}: {} heights are EGM96, but vertical_datum says {:?}",
                path.display(),
                source.kind,
                source.vertical_datum
            )))
        }
        "dted" => held(read_dted(&path)?)?,
        "hgt" => held(read_hgt(&path)?)?,
        "geotiff" => {
            let mut raster = RasterElevation::open(&path, datum)?;
            if let Some(crop) = source.crop {
                raster.crop(crop)?;
            }
            ElevationGrid::Raster(raster)
        }
        "exr" if source.le90_m.is_none() => {
            return Err(BuildError::Invalid(format!(
                "{}: an EXR grid's vertical accuracy cannot be guessed; state le90_m",
                path.display()
            )))
        }
        "exr" => match &source.grid {
            Some(grid) => held(crate::ingest::read_exr_elevation(&path, grid, datum)?)?,
            None => {
                return Err(BuildError::Invalid(format!(
                    "{}: an EXR grid carries no georeference; give [elevation.grid] with north_lat_deg, west_lon_deg, lat_spacing_deg and lon_spacing_deg",
                    path.display()
                )))
            }
        },
        other => {
            return Err(BuildError::Invalid(format!(
                "elevation kind {other:?} is not known; use \"dted\", \"hgt\", \"geotiff\" or \"exr\""
            )))
        }
    };
    let crc = vanspr_files::crc32_of_regular(&path).map_err(BuildError::read(&path))?;
    Ok((grid, crc))
}

/// A grid read whole at open, cut to the manifest's `crop` (first row, first column, rows,
/// columns) where it states one.
fn held_grid(
    field: Heightfield,
    crop: Option<[usize; 4]>,
    path: &Path,
) -> Result<ElevationGrid, BuildError> {
    let file_posts = field.width * field.height;
    let field = match crop {
        Some([r, c, rows, cols]) => field.crop(r, c, rows, cols).ok_or_else(|| {
            BuildError::source(
                path,
                format!(
                    "crop {:?} does not fit the {}x{} grid",
                    [r, c, rows, cols],
                    field.height,
                    field.width
                ),
            )
        })?,
        None => field,
    };
    Ok(ElevationGrid::held(field, file_posts))
}

/// Compile the manifest at `manifest_path` into package sections, telling `on_step` what
/// each long step is as it starts: the manifest, the elevation and its datum, the terrain's
/// levels of detail, the imagery layers, the objects, and the metadata that describes them.
pub fn build(
    manifest_path: &Path,
    on_step: &mut dyn FnMut(&str),
) -> Result<(Vec<Section>, BuildReport), BuildError> {
    let built = build_share(manifest_path, None, on_step)?;
    Ok((built.sections, built.report))
}

/// A build's sections (the metadata first), its report, and the index in the whole world of
/// each terrain tile its metadata lists (0, 1, ... for a whole build).
pub struct Built {
    /// The package's sections, `metadata` first.
    pub sections: Vec<Section>,
    /// Triangles and errors per level (of the tiles built).
    pub report: BuildReport,
    /// Each listed terrain tile's index among the whole world's.
    pub terrain_indices: Vec<usize>,
    /// A tile job's share of each imagery layer's counts, which the index adds up into the
    /// whole world's metadata (empty for a whole build).
    pub imagery_counts: Vec<LayerCounts>,
}

/// What of an imagery layer a tile job's own tiles hold: covered texels at each level, and
/// the texels each source gave, which its metadata's `levels` and `sources` state for the
/// whole layer.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LayerCounts {
    /// Covered texels at each level, finest first.
    pub covered: Vec<usize>,
    /// Texels each source gave the mosaic, in the layer's order of sources.
    pub given: Vec<usize>,
}

/// Build `manifest_path` whole (`share` None) or only one tile job's share of it
/// (`crate::tiles`): the same sections, named as in the whole build, of the terrain tiles,
/// imagery tiles and objects the share owns.
pub fn build_share(
    manifest_path: &Path,
    share: Option<&crate::share::Share>,
    on_step: &mut dyn FnMut(&str),
) -> Result<Built, BuildError> {
    let text = vanspr_files::read_regular_to_string(manifest_path)
        .map_err(BuildError::read(manifest_path))?;
    let manifest = checked_manifest(&text).map_err(|e| e.in_manifest(manifest_path))?;
    let dir = manifest_path.parent().unwrap_or(Path::new("."));
    let source = &manifest.elevation[0];
    on_step(&format!("reading {}", source.path.display()));
    let source_path = dir.join(&source.path);
    let (grid, crc) = read_elevation(dir, source)?;
    let on_lattice = manifest.grid.anchor == GridAnchor::Origin;
    // A tile job on the origin's lattice reads only the windows of posts its own pieces
    // need; anywhere else the level-0 mesh, which every piece's imagery is placed by, needs
    // the whole grid.
    let (ground, geoid) = if on_lattice && share.is_some() {
        let geoid = geoid_of(grid.datum(), on_step)?;
        let info = geoid.as_ref().map(|(_, name, crc)| (name.clone(), *crc));
        (
            Ground::windows(&source_path, grid, geoid.map(|(g, _, _)| g)),
            info,
        )
    } else {
        let mut whole = grid.into_whole()?;
        let geoid = to_ellipsoidal_heights(&mut whole.field, on_step)?;
        (Ground::whole(&source_path, whole), geoid)
    };
    let origin = match manifest.origin {
        Some(o) => Geodetic::from_degrees(o.lat_deg, o.lon_deg, o.h_m),
        None => ground.middle_post()?,
    };
    let frame = LocalTangentFrame::new(origin);
    let mut sections = Vec::new();
    let tiling = TerrainTiling::new(&manifest.grid, || {
        ground.nearest_post(origin.lat_deg(), origin.lon_deg())
    })?;
    let bounds_m = &manifest.terrain.lod_max_error_m;
    let terrain_posts = match share {
        Some(share) if ground.by_window() => {
            share.terrain_posts(&tiling, ground.grid_posts(), bounds_m.len())
        }
        _ => Some([0, 0, ground.grid_posts()[1], ground.grid_posts()[0]]),
    };
    let voids_filled = voids_of_share(&ground, &tiling, bounds_m.len(), share)?;
    let mut terrain = match terrain_posts {
        Some(posts) => terrain_levels(
            &*ground.window(posts)?,
            &frame,
            (bounds_m, tiling),
            share,
            !on_lattice,
            &mut sections,
            on_step,
        )?,
        None => Terrain::empty(bounds_m.len()),
    };
    terrain.report.voids_filled = voids_filled;
    // On the lattice the terrain's extent is its border posts', which a job reads alone;
    // otherwise it is the level-0 mesh's.
    let extent_ne_m = match on_lattice {
        true => ground.border_extent_ne_m(&frame)?,
        false => terrain.level_0_extent_ne_m,
    };
    let mut index = crate::map_index::IndexDescription::new(
        &ground,
        &frame,
        source.le90_m.unwrap_or(SRTM_LE90_M),
        manifest.map_index,
    );
    let LayersBuilt {
        layers: imagery_layers,
        counts: imagery_counts,
    } = imagery_layers(
        dir,
        &manifest.imagery,
        &frame,
        (extent_ne_m, manifest.grid.anchor),
        share,
        &mut index,
        &mut sections,
        on_step,
    )?;
    let mut objects = Vec::new();
    for spec in &manifest.object {
        let index = objects.len();
        // Every share places every object (its metadata lists them all); only the owner
        // keeps its sections.
        let mut placed = Vec::new();
        objects.push(place_object(
            dir,
            spec,
            &ground,
            &frame,
            index,
            &mut placed,
        )?);
        if share.is_none_or(|s| s.owns_object(index)) {
            sections.extend(placed);
        }
    }
    // A tile states no voids: its share is in its tile section, which the index adds up.
    let stated_voids = if share.is_some() { 0 } else { voids_filled };
    let elevation_info = source_info(dir, source, crc, ground.grid_posts(), stated_voids)?;
    // Each job describes the map index's chunks over its own imagery tiles.
    let (map_index, map_sections) = index.finish();
    sections.extend(map_sections);
    // The lowest version that holds the world: 4 only for a map index in chunks or a layer
    // of more tiles than version 3 took.
    let format_version = if map_index.iter().any(|l| l.chunk_count() > 1)
        || imagery_layers
            .iter()
            .any(|l| l.tiles[0] * l.tiles[1] > VERSION_3_MOST_TILES)
    {
        vanspr_world::package::FORMAT_VERSION
    } else {
        3
    };
    let (lods, terrain_indices, mut report) = (terrain.lods, terrain.indices, terrain.report);
    report.elevation_posts = [
        ground.grid_posts()[0] * ground.grid_posts()[1],
        ground.posts_read(),
    ];
    let metadata = Metadata {
        format_version,
        name: manifest.name.clone(),
        origin: [origin.lat_deg(), origin.lon_deg(), origin.h_m],
        terrain: lods,
        sources: vec![elevation_info],
        geoid,
        imagery: None,
        imagery_layers,
        objects,
        map_index,
        manifest: text,
    };
    let json = serde_json::to_vec_pretty(&metadata)
        .map_err(|e| BuildError::Invalid(format!("the metadata cannot be written: {e}")))?;
    sections.insert(
        0,
        Section {
            name: "metadata".into(),
            bytes: json,
        },
    );
    Ok(Built {
        sections,
        report,
        terrain_indices,
        imagery_counts,
    })
}

/// The terrain a build made: its tiles' metadata entries and their indices in the whole
/// world, the report, and level 0's extent (which places the imagery off the lattice).
struct Terrain {
    lods: Vec<LodInfo>,
    indices: Vec<usize>,
    report: BuildReport,
    level_0_extent_ne_m: [f64; 4],
}

impl Terrain {
    /// A share's terrain that owns no tile, of `levels` levels.
    fn empty(levels: usize) -> Self {
        Self {
            lods: Vec::new(),
            indices: Vec::new(),
            report: BuildReport {
                triangles: vec![0; levels],
                max_error_m: vec![0.0; levels],
                voids_filled: 0,
                elevation_posts: [0, 0],
            },
            level_0_extent_ne_m: [0.0; 4],
        }
    }
}

/// Every level of detail's tiles (those `share` owns, or all), cut as `tiling` cuts them,
/// meshed to its bound from `field` (the grid, or a window of it holding those tiles) and
/// pushed as sections; each tile's entry for the metadata, and the report's triangles and
/// worst error per level. Where level 0 places the imagery (`level_0_places_imagery`),
/// every share meshes it whole for its extent.
fn terrain_levels(
    field: &Heightfield,
    frame: &LocalTangentFrame,
    (bounds_m, tiling): (&[f64], TerrainTiling),
    share: Option<&crate::share::Share>,
    level_0_places_imagery: bool,
    sections: &mut Vec<Section>,
    on_step: &mut dyn FnMut(&str),
) -> Result<Terrain, BuildError> {
    let mut terrain = Terrain::empty(0);
    let mut level_0 = Vec::new();
    let mut first_of_level = 0;
    for (level, bound) in bounds_m.iter().enumerate() {
        on_step(&format!("meshing terrain level {level} to {bound} m"));
        let (mut level_triangles, mut level_error) = (0usize, 0.0f64);
        let cuts = tiling.level(field.grid_posts, level, bounds_m.len());
        let [columns, rows] = cuts.tiles();
        let owns = |row: usize, col: usize| {
            share.is_none_or(|s| s.owns_terrain([columns, rows], row, col))
        };
        let meshed = mesh_level(field, &cuts, *bound, &|row, col| {
            (level == 0 && level_0_places_imagery) || owns(row, col)
        })?;
        // Every tile a share owns is meshed (from the window that holds it), at every level.
        let owned = (0..columns * rows)
            .filter(|k| owns(k / columns, k % columns))
            .count();
        if share.is_some() && meshed.iter().filter(|(r, c, ..)| owns(*r, *c)).count() != owned {
            return Err(BuildError::Invalid(format!(
                "terrain level {level} lost a tile: this world cannot be built in tiles"
            )));
        }
        for (row, col, piece, tin) in meshed {
            let index = match share {
                None => terrain.lods.len(),
                Some(_) => first_of_level + row * columns + col,
            };
            let tile = TerrainTile {
                piece: &piece,
                level,
                tile: [col, row],
                bound: *bound,
            };
            let surface_triangles = tin.triangles.len();
            let mut pushed = Vec::new();
            let lod = push_terrain_tile(&mut pushed, index, frame, tile, tin);
            if level == 0 {
                level_0.push(lod.clone());
            }
            if !owns(row, col) {
                continue;
            }
            sections.extend(pushed);
            level_triangles += surface_triangles;
            level_error = level_error.max(lod.measured_error_m);
            terrain.lods.push(lod);
            terrain.indices.push(index);
        }
        first_of_level += columns * rows;
        terrain.report.triangles.push(level_triangles);
        terrain.report.max_error_m.push(level_error);
    }
    terrain.level_0_extent_ne_m = vanspr_world::metadata::level_0_extent_ne_m(&level_0);
    Ok(terrain)
}

/// The elevation source's entry in the metadata: its file, datum, checksum, posts, accuracy and
/// (for a GeoTIFF) its horizontal operation to WGS-84.
fn source_info(
    dir: &Path,
    source: &ElevationSource,
    crc: u32,
    [width, height]: [usize; 2],
    voids_filled: usize,
) -> Result<SourceInfo, BuildError> {
    Ok(SourceInfo {
        path: source.path.display().to_string(),
        kind: source.kind.clone(),
        vertical_datum: source.vertical_datum.clone(),
        crc32: crc,
        posts: [width, height],
        voids_filled,
        le90_m: source.le90_m.unwrap_or(SRTM_LE90_M),
        ce90_m: source.ce90_m.unwrap_or(SRTM_CE90_M),
        to_wgs84: match source.kind.as_str() {
            "geotiff" => Some(raster_operation_to_wgs84(&dir.join(&source.path))?),
            _ => None,
        },
    })
}

/// A meshed terrain tile's place: its grid piece, level, (column, row) and bound.
struct TerrainTile<'a> {
    piece: &'a Heightfield,
    level: usize,
    tile: [usize; 2],
    bound: f64,
}

/// Geoid heights (EGM96, EGM2008) to WGS-84 ellipsoidal, in place; the grid's file name and
/// CRC-32 for the metadata, or None for heights already ellipsoidal.
fn to_ellipsoidal_heights(
    field: &mut Heightfield,
    on_step: &mut dyn FnMut(&str),
) -> Result<Option<(String, u32)>, BuildError> {
    let Some((grid, name, crc)) = geoid_of(field.datum, on_step)? else {
        return Ok(None);
    };
    field.to_ellipsoidal(&grid);
    Ok(Some((name, crc)))
}

/// The geoid grid of a geoid datum, with its file name and CRC-32 for the metadata; None for
/// ellipsoidal heights.
fn geoid_of(
    datum: VerticalDatum,
    on_step: &mut dyn FnMut(&str),
) -> Result<Option<(GeoidGrid, String, u32)>, BuildError> {
    if datum == VerticalDatum::Wgs84Ellipsoid {
        return Ok(None);
    }
    on_step(&format!("converting {datum:?} heights to the ellipsoid"));
    let grid = crate::ingest::geoid::grid_for_datum(datum)?;
    let name = grid
        .path()
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let crc = vanspr_files::crc32_of_regular(grid.path()).map_err(BuildError::read(grid.path()))?;
    Ok(Some((grid, name, crc)))
}

/// The voids a build's metadata counts as its own: a whole build's, or a tile job's share,
/// which the index adds up: a grid read by window counts its voids over the posts of the
/// finest terrain tiles the job owns (they partition the grid); a grid read whole, whose
/// count is its file's, gives it all to tile 0.
fn voids_of_share(
    ground: &Ground,
    tiling: &TerrainTiling,
    levels: usize,
    share: Option<&crate::share::Share>,
) -> Result<usize, BuildError> {
    let whole = ground.whole_voids();
    match (share, whole) {
        (None, _) => Ok(whole.unwrap_or(0)),
        (Some(share), Some(count)) => Ok(if share.tile == 0 { count } else { 0 }),
        (Some(share), None) => {
            match share.finest_posts_owned(tiling, ground.grid_posts(), levels) {
                Some(posts) => ground.void_count(posts),
                None => Ok(0),
            }
        }
    }
}

/// Level tiles as `cuts` cuts them (those `keep` keeps, by row and column), each meshed to
/// `bound`; neighbours share their border posts. Tiles are independent: they are meshed on
/// every core, then returned in tile order (row, then column), so the package does not
/// depend on the scheduling.
fn mesh_level(
    field: &Heightfield,
    cuts: &crate::lattice::LevelTiling,
    bound: f64,
    keep: &(dyn Fn(usize, usize) -> bool + Sync),
) -> Result<Vec<(usize, usize, Heightfield, crate::simplify::Tin)>, BuildError> {
    let [columns, rows] = cuts.tiles();
    let tiles: Vec<(usize, usize)> = (0..rows)
        .flat_map(|row| (0..columns).map(move |col| (row, col)))
        .filter(|&(row, col)| keep(row, col))
        .collect();
    if tiles.is_empty() {
        return Ok(Vec::new());
    }
    let workers = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(tiles.len())
        .max(1);
    std::thread::scope(|scope| {
        let handles: Vec<_> = tiles
            .chunks(tiles.len().div_ceil(workers))
            .map(|chunk| {
                scope.spawn(move || {
                    chunk
                        .iter()
                        .filter_map(|&(row, col)| {
                            let [r0, c0, height, width] = cuts.posts(row, col);
                            let [first_row, first_col] = field.first_post;
                            let piece = field.crop(
                                r0.checked_sub(first_row)?,
                                c0.checked_sub(first_col)?,
                                height,
                                width,
                            )?;
                            let tin = simplify(&piece, bound);
                            Some((row, col, piece, tin))
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join()
                    .map_err(|_| BuildError::Invalid("a terrain meshing thread failed".into()))
            })
            .collect::<Result<Vec<_>, BuildError>>()
            .map(|parts| parts.concat())
    })
}

/// Push a meshed terrain tile as `terrain/<index>/vertices|triangles`, with skirts twice the
/// bound deep: f32 NED offsets from the tile's rounded centre, triangles counter-clockwise
/// seen from above. Its entry for the metadata.
fn push_terrain_tile(
    sections: &mut Vec<Section>,
    index: usize,
    frame: &LocalTangentFrame,
    TerrainTile {
        piece,
        level,
        tile,
        bound,
    }: TerrainTile,
    mut tin: crate::simplify::Tin,
) -> LodInfo {
    let skirt_depth_m = 2.0 * bound;
    let skirts = crate::simplify::add_skirts(&mut tin, skirt_depth_m);
    let ned: Vec<[f64; 3]> = tin
        .vertices
        .iter()
        .map(|v| {
            let (lat, lon) = piece.post_position_deg(v[1] as usize, v[0] as usize);
            let p = frame.ned_of(&Geodetic::from_degrees(lat, lon, v[2]));
            [p.x, p.y, p.z]
        })
        .collect();
    let n = ned.len() as f64;
    let center = [0, 1, 2].map(|k| (ned.iter().map(|p| p[k]).sum::<f64>() / n).round());
    let extent = [
        ned.iter().map(|p| p[0]).fold(f64::INFINITY, f64::min),
        ned.iter().map(|p| p[1]).fold(f64::INFINITY, f64::min),
        ned.iter().map(|p| p[0]).fold(f64::NEG_INFINITY, f64::max),
        ned.iter().map(|p| p[1]).fold(f64::NEG_INFINITY, f64::max),
    ];
    let vertices: Vec<u8> = ned
        .iter()
        .flat_map(|p| (0..3).map(move |k| (p[k] - center[k]) as f32))
        .flat_map(f32::to_le_bytes)
        .collect();
    // Grid rows run south, so (column, row) counter-clockwise is clockwise from above: swap
    // two corners to make triangles counter-clockwise seen from above.
    let triangles: Vec<u8> = tin
        .triangles
        .iter()
        .flat_map(|t| [t[0], t[2], t[1]])
        .flat_map(u32::to_le_bytes)
        .collect();
    sections.push(Section {
        name: format!("terrain/{index}/vertices"),
        bytes: vertices,
    });
    sections.push(Section {
        name: format!("terrain/{index}/triangles"),
        bytes: triangles,
    });
    LodInfo {
        level,
        tile,
        max_error_m: bound,
        skirt_depth_m,
        skirt_triangles: skirts,
        measured_error_m: tin.max_error_m,
        vertices: ned.len(),
        triangles: tin.triangles.len(),
        center_ned_m: center,
        extent_ne_m: extent,
    }
}

/// The object's base height (WGS-84 ellipsoidal): as stated, or the terrain's under it plus
/// `above_terrain_m` (zero when neither is given). An object must stand on the world's terrain
/// either way: one outside it (a typed latitude) would be placed kilometres off every view.
fn object_base_h_m(spec: &ObjectSpec, ground: &Ground) -> Result<f64, BuildError> {
    let ground = ground
        .height_at(spec.lat_deg, spec.lon_deg)?
        .ok_or_else(|| {
            BuildError::Invalid(format!(
                "object {:?} at ({}, {}) lies outside the terrain",
                spec.name, spec.lat_deg, spec.lon_deg
            ))
        })?;
    Ok(match (spec.base_h_m, spec.above_terrain_m) {
        (Some(_), Some(_)) => {
            return Err(BuildError::Invalid(format!(
                "object {:?}: give base_h_m or above_terrain_m, not both",
                spec.name
            )))
        }
        (Some(h), None) => h,
        (None, Some(above)) if above.is_finite() => ground + above,
        (None, Some(_)) => {
            return Err(BuildError::Invalid(format!(
                "object {:?}: above_terrain_m must be finite",
                spec.name
            )))
        }
        (None, None) => ground,
    })
}

/// Place the measured object `spec` (the `index`th) on the terrain or at its stated height,
/// turned by its heading, and push its mesh (and texture) as `object/<index>/...`.
fn place_object(
    dir: &Path,
    spec: &ObjectSpec,
    ground: &Ground,
    frame: &LocalTangentFrame,
    index: usize,
    sections: &mut Vec<Section>,
) -> Result<ObjectInfo, BuildError> {
    let geometry = object_geometry(dir, spec)?;
    let texture = object_texture(dir, spec, geometry.uv.as_ref())?;
    let (vertices, triangles) = &geometry.mesh;
    let base_h_m = object_base_h_m(spec, ground)?;
    let base = frame.ned_of(&Geodetic::from_degrees(
        spec.lat_deg,
        spec.lon_deg,
        base_h_m,
    ));
    let (s, c) = spec.heading_deg.to_radians().sin_cos();
    let bytes: Vec<u8> = vertices
        .iter()
        .flat_map(|v| [c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]].map(|x| x as f32))
        .flat_map(f32::to_le_bytes)
        .collect();
    sections.push(Section {
        name: format!("object/{index}/vertices"),
        bytes,
    });
    sections.push(Section {
        name: format!("object/{index}/triangles"),
        bytes: triangles
            .iter()
            .flatten()
            .flat_map(|i| i.to_le_bytes())
            .collect(),
    });
    if let (Some((gray, _)), Some(uv)) = (&texture, &geometry.uv) {
        sections.push(Section {
            name: format!("object/{index}/uv"),
            bytes: uv.iter().flatten().flat_map(|x| x.to_le_bytes()).collect(),
        });
        sections.push(Section {
            name: format!("object/{index}/texture"),
            bytes: gray.as_raw().clone(),
        });
    }
    Ok(ObjectInfo {
        spec: spec.clone(),
        base_h_m,
        center_ned_m: [base.x, base.y, base.z],
        vertices: vertices.len(),
        triangles: triangles.len(),
        mesh_crc32: geometry.mesh_crc32,
        texture_size: texture
            .as_ref()
            .map(|(t, _)| [t.width() as usize, t.height() as usize]),
        texture_crc32: texture.as_ref().map(|(_, crc)| *crc),
    })
}

/// Build `manifest` into the package file `package` (written atomically) and open it as the
/// runtime would: for tools and tests that want the world, not the sections.
pub fn build_package(manifest: &Path, package: &Path) -> Result<vanspr_world::World, BuildError> {
    let (sections, _) = build(manifest, &mut |_| {})?;
    vanspr_world::package::write(package, &sections)?;
    Ok(vanspr_world::World::open(package)?)
}

/// The most tiles a layer of format version 3 holds.
const VERSION_3_MOST_TILES: usize = 256;

/// One layer: its sources of one `gsd_m` resampled onto one grid, mosaicked (the earlier
/// listed wins) and cut into tiles with their pyramids.
fn imagery_layer(
    dir: &Path,
    members: &[&ImagerySource],
    frame: &LocalTangentFrame,
    grid: &LayerGrid,
    gsd_m: f64,
    on_step: &mut dyn FnMut(&str),
) -> Result<(ImageryLayer, vanspr_world::imagery::LayerTiles, Raster), BuildError> {
    let mut pieces = Vec::new();
    let mut checksums = Vec::new();
    let mut operations = Vec::new();
    for source in members {
        on_step(&format!(
            "resampling {} to {gsd_m} m",
            source.path.display()
        ));
        let path = dir.join(&source.path);
        check_source_file(&path)?;
        let (image, covered, to_wgs84) = resample_imagery(
            &path,
            source.crs.as_deref(),
            frame,
            grid.extent_ne_m(),
            gsd_m,
        )?;
        pieces.push((image, covered));
        operations.push(to_wgs84);
        checksums.push(vanspr_files::crc32_of_regular(&path).map_err(BuildError::read(&path))?);
    }
    let (image, covered, given) = mosaic(&pieces, gsd_m, &|b| grid.grow(b)).map_err(|(w, h)| {
        BuildError::Invalid(format!("the {gsd_m} m imagery layer spans {w}x{h} texels: more than the {MAX_WHOLE_TEXELS_PER_SIDE} a side a whole build resamples at once; build the world as tile jobs (vworld build --tiles), choose a larger gsd_m, or sources closer together"))
    })?;
    let (tile_texels, grid, tiles) =
        tile_layer(&image).ok_or_else(|| too_many_tiles(gsd_m, image.width, image.height))?;
    let layer = ImageryLayer {
        north_m: covered[2],
        west_m: covered[1],
        texel_m: gsd_m,
        size: [image.width, image.height],
        tile_texels,
        tiles: grid,
        levels: layer_levels(&tiles, image.width, image.height, gsd_m),
        sources: members
            .iter()
            .zip(checksums)
            .zip(given)
            .zip(operations)
            .map(|(((source, crc32), texels), to_wgs84)| LayerSource {
                source: (*source).clone(),
                crc32,
                texels,
                to_wgs84: Some(to_wgs84),
            })
            .collect(),
    };
    Ok((layer, tiles, image))
}

/// The imagery sources as layers, finest first: sources of one `gsd_m` are resampled onto one
/// grid and mosaicked (the earlier listed wins where they overlap), each layer is cut into
/// tiles with their own pyramids, pushed as `imagery/<layer>/<tile>/<level>/gray|coverage`.
/// A tile job resamples only the tiles it owns, reading only their windows of the sources,
/// and returns their counts. Each tile made is described into `index`, from its texels and
/// the margin around them.
#[allow(clippy::too_many_arguments)]
fn imagery_layers(
    dir: &Path,
    sources: &[ImagerySource],
    frame: &LocalTangentFrame,
    (extent_ne_m, anchor): ([f64; 4], GridAnchor),
    share: Option<&crate::share::Share>,
    index: &mut crate::map_index::IndexDescription,
    sections: &mut Vec<Section>,
    on_step: &mut dyn FnMut(&str),
) -> Result<LayersBuilt, BuildError> {
    let mut sizes: Vec<f64> = Vec::new();
    for source in sources {
        if !sizes.contains(&source.gsd_m) {
            sizes.push(source.gsd_m);
        }
    }
    sizes.sort_by(f64::total_cmp);
    if sizes.len() > MAX_IMAGERY_LAYERS {
        return Err(BuildError::Invalid(format!(
            "imagery at {} texel sizes ({sizes:?} m); a package nests at most {MAX_IMAGERY_LAYERS} layers: resample some sources to a shared gsd_m",
            sizes.len()
        )));
    }
    let (mut layers, mut counts) = (Vec::new(), Vec::new());
    for (layer_index, gsd_m) in sizes.into_iter().enumerate() {
        let members: Vec<&ImagerySource> = sources.iter().filter(|s| s.gsd_m == gsd_m).collect();
        let grid = LayerGrid::new(anchor, extent_ne_m, gsd_m);
        let Some(share) = share else {
            let (layer, tiles, image) = imagery_layer(dir, &members, frame, &grid, gsd_m, on_step)?;
            if index.start_layer(layer_index, &layer, worst_ce90_m(&layer)) {
                for t in 0..tiles.len() {
                    let [rows, columns] = crate::map_index::chunk_box(&layer, t);
                    let around = vanspr_world::imagery::cut(
                        &image,
                        [rows.start, columns.start],
                        [columns.len(), rows.len()],
                    );
                    index.describe(&layer, t, &around, on_step)?;
                }
            }
            push_imagery_tiles(sections, layer_index, tiles.into_iter().enumerate());
            layers.push(layer);
            continue;
        };
        let LayerShare {
            layer,
            owned,
            counts: layer_counts,
        } = imagery_layer_share(
            dir,
            &members,
            frame,
            &grid,
            (layer_index, gsd_m),
            share,
            index,
            on_step,
        )?;
        push_imagery_tiles(sections, layer_index, owned.into_iter());
        layers.push(layer);
        counts.push(layer_counts);
    }
    Ok(LayersBuilt { layers, counts })
}

/// The error for a layer of `width` x `height` texels of `gsd_m` that takes more tiles than a
/// layer may.
fn too_many_tiles(gsd_m: f64, width: usize, height: usize) -> BuildError {
    BuildError::Invalid(format!(
        "the {gsd_m} m imagery layer of {width}x{height} texels needs more than {} tiles of {}; choose a larger gsd_m",
        vanspr_world::imagery::MAX_TILES_PER_LAYER,
        vanspr_world::imagery::MAX_TILE_TEXELS
    ))
}

/// The worst CE90 a layer's sources state (or the default where one states none), metres.
fn worst_ce90_m(layer: &ImageryLayer) -> f64 {
    layer
        .sources
        .iter()
        .map(|s| s.source.ce90_m.unwrap_or(DEFAULT_IMAGERY_CE90_M))
        .fold(0.0, f64::max)
}

/// The imagery layers a build made: their metadata, and a tile job's counts over its own
/// tiles.
struct LayersBuilt {
    layers: Vec<ImageryLayer>,
    counts: Vec<LayerCounts>,
}

/// A tile job's share of one layer: the layer's metadata (its whole-layer figures zero), its
/// own tiles (index, levels), and their counts.
struct LayerShare {
    layer: ImageryLayer,
    owned: Vec<(usize, vanspr_world::TileLevels)>,
    counts: LayerCounts,
}

/// Push tiles (index, levels) of imagery layer `index` as sections.
fn push_imagery_tiles(
    sections: &mut Vec<Section>,
    index: usize,
    tiles: impl Iterator<Item = (usize, vanspr_world::TileLevels)>,
) {
    for (t, levels) in tiles {
        for (k, (gray, coverage)) in levels.into_iter().enumerate() {
            sections.push(Section {
                name: format!("imagery/{index}/{t}/{k}/gray"),
                bytes: gray,
            });
            sections.push(Section {
                name: format!("imagery/{index}/{t}/{k}/coverage"),
                bytes: coverage,
            });
        }
    }
}

/// One layer (`layer_index`, of texel `gsd_m`) as a tile job builds it: the layer's grid from
/// its sources' footprints alone, then each tile the job owns resampled from the sources'
/// windows over it, with the margin the map index describes it with, and mosaicked as the
/// whole layer is (the earlier source wins), with its pyramid; each described into `index`.
/// The layer's metadata with its coverage and its sources' texels left to the index (zero
/// here), the owned tiles, and their counts.
#[allow(clippy::too_many_arguments)]
fn imagery_layer_share(
    dir: &Path,
    members: &[&ImagerySource],
    frame: &LocalTangentFrame,
    grid: &LayerGrid,
    (layer_index, gsd_m): (usize, f64),
    share: &crate::share::Share,
    index: &mut crate::map_index::IndexDescription,
    on_step: &mut dyn FnMut(&str),
) -> Result<LayerShare, BuildError> {
    let mut opened = Vec::new();
    let mut checksums = Vec::new();
    for source in members {
        let path = dir.join(&source.path);
        check_source_file(&path)?;
        opened.push(crate::ingest::ImagerySource::open(
            &path,
            source.crs.as_deref(),
            frame,
            grid.extent_ne_m(),
            gsd_m,
        )?);
        checksums.push(vanspr_files::crc32_of_regular(&path).map_err(BuildError::read(&path))?);
    }
    let boxes: Vec<[f64; 4]> = opened.iter().map(|o| o.covered_ne_m).collect();
    let (union, [width, height]) = crate::ingest::union_grid(&boxes, gsd_m, MAX_TEXELS_PER_SIDE, &|b| grid.grow(b))
    .map_err(|(w, h)| {
        BuildError::Invalid(format!("the {gsd_m} m imagery layer spans {w}x{h} texels: more than {MAX_TEXELS_PER_SIDE} a side; choose a larger gsd_m or sources closer together"))
    })?;
    let (side, grid) = vanspr_world::imagery::tiling(width, height)
        .ok_or_else(|| too_many_tiles(gsd_m, width, height))?;
    let levels = vanspr_world::imagery::levels_per_tile(side);
    let layer = ImageryLayer {
        north_m: union[2],
        west_m: union[1],
        texel_m: gsd_m,
        size: [width, height],
        tile_texels: side,
        tiles: grid,
        levels: (0..levels)
            .map(|k| (gsd_m * 2f64.powi(k as i32), 0.0))
            .collect(),
        sources: members
            .iter()
            .zip(checksums)
            .zip(&opened)
            .map(|((source, crc32), o)| LayerSource {
                source: (*source).clone(),
                crc32,
                texels: 0,
                to_wgs84: Some(o.operation.clone()),
            })
            .collect(),
    };
    let described = index.start_layer(layer_index, &layer, worst_ce90_m(&layer));
    let mut counts = LayerCounts {
        covered: vec![0; levels],
        given: vec![0; opened.len()],
    };
    let mut owned = Vec::new();
    for t in (0..grid[0] * grid[1]).filter(|&t| share.owns_imagery(grid, t)) {
        on_step(&format!("resampling imagery tile {t} at {gsd_m} m"));
        let (row0, col0) = ((t / grid[0]) * side, (t % grid[0]) * side);
        let core = [
            row0..(row0 + side).min(height),
            col0..(col0 + side).min(width),
        ];
        let [box_rows, box_columns] = if described {
            crate::map_index::chunk_box(&layer, t)
        } else {
            core.clone()
        };
        let (box_width, box_height) = (box_columns.len(), box_rows.len());
        let mut around = Raster {
            width: box_width,
            height: box_height,
            gray: vec![0; box_width * box_height],
            coverage: vec![0; box_width * box_height],
        };
        // The tile within the box: each source's texels there are counted as the whole layer
        // counts them, the texels it newly covers (an earlier source wins).
        let tile_in_box = [row0 - box_rows.start, col0 - box_columns.start];
        let covered_in_tile = |r: &Raster| {
            (tile_in_box[0]..tile_in_box[0] + core[0].len())
                .map(|row| {
                    let start = row * r.width + tile_in_box[1];
                    r.coverage[start..start + core[1].len()]
                        .iter()
                        .filter(|c| **c == 255)
                        .count()
                })
                .sum::<usize>()
        };
        for (i, (source, b)) in opened.iter().zip(&boxes).enumerate() {
            // The source's box on the layer's grid, as the mosaic places it.
            let (top, left) = crate::ingest::place_on_grid(union, *b, gsd_m);
            let [w, h] = source.size;
            let rows = box_rows.start.max(top)..box_rows.end.min(top + h);
            let columns = box_columns.start.max(left)..box_columns.end.min(left + w);
            if rows.is_empty() || columns.is_empty() {
                continue;
            }
            let piece = source.resample(
                frame,
                rows.start - top..rows.end - top,
                columns.start - left..columns.end - left,
            )?;
            let before = covered_in_tile(&around);
            crate::ingest::paste_uncovered(
                &mut around,
                (
                    rows.start - box_rows.start,
                    columns.start - box_columns.start,
                ),
                &piece,
            );
            counts.given[i] += covered_in_tile(&around) - before;
        }
        let finest = vanspr_world::imagery::cut(&around, tile_in_box, [side, side]);
        if described {
            index.describe(&layer, t, &around, on_step)?;
        }
        let pyramid = vanspr_world::imagery::tile_pyramid(finest);
        for (k, (_, coverage)) in pyramid.iter().enumerate() {
            counts.covered[k] += coverage.iter().filter(|c| **c == 255).count();
        }
        owned.push((t, pyramid));
    }
    Ok(LayerShare {
        layer,
        owned,
        counts,
    })
}
