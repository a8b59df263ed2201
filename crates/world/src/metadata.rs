//! The package's metadata section (JSON, `docs/world-format.md`): what `vworld` recorded about
//! the world, its sources and each section, and what the runtime needs to use the meshes.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

/// The most imagery layers a package nests (the renderer binds one texture-array pair for each).
pub const MAX_IMAGERY_LAYERS: usize = 4;

/// A measured object as written in the manifest.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ObjectSpec {
    /// Name, for reports.
    pub name: String,
    /// `box`, `cylinder` or `mesh`.
    pub shape: String,
    /// A measured mesh (`.obj`, `.gltf` or `.glb`, metres, glTF's +Y up and +Z forward; its
    /// origin goes to the base point), relative to the manifest; for `shape = "mesh"` only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mesh: Option<PathBuf>,
    /// Box: length along the heading, width, height, metres.
    pub size_m: Option<[f64; 3]>,
    /// Cylinder: diameter, metres.
    pub diameter_m: Option<f64>,
    /// Cylinder: height, metres.
    pub height_m: Option<f64>,
    /// Latitude of the base's centre, degrees.
    pub lat_deg: f64,
    /// Longitude of the base's centre, degrees.
    pub lon_deg: f64,
    /// Heading of the length axis, degrees from north.
    #[serde(default)]
    pub heading_deg: f64,
    /// WGS-84 ellipsoidal height of the base; absent: on the terrain.
    pub base_h_m: Option<f64>,
    /// Height of the base above the terrain (a tower's cab on its legs), metres; not with
    /// `base_h_m`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub above_terrain_m: Option<f64>,
    /// Constant gray, 0-255 (default 128); a textured object's texture replaces it.
    pub gray: Option<u8>,
    /// A photo texture for a mesh with texture coordinates (OBJ `vt`, glTF `TEXCOORD_0`),
    /// relative to the manifest: undistorted, made grayscale and downsampled by vworld.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub texture: Option<PathBuf>,
    /// The longest side of the texture after downsampling, pixels (default 800, as the thesis
    /// took its 4384 x 3288 photos to 800 x 600).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub texture_px: Option<u32>,
    /// The photo's camera (its intrinsics and distortion), to remove the lens distortion
    /// first; absent: the photo is taken as already undistorted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub photo_camera: Option<PhotoCamera>,
}

/// The camera a texture photo was taken with: OpenCV's pinhole and radial-tangential model
/// (the thesis's table 4.4), in the photo's own pixels.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PhotoCamera {
    /// Focal length along u, pixels.
    pub fx: f64,
    /// Focal length along v, pixels.
    pub fy: f64,
    /// Principal point u, pixels.
    pub cx: f64,
    /// Principal point v, pixels.
    pub cy: f64,
    /// Radial k1.
    pub k1: f64,
    /// Radial k2.
    pub k2: f64,
    /// Tangential p1.
    pub p1: f64,
    /// Tangential p2.
    pub p2: f64,
    /// Radial k3 (default 0).
    #[serde(default)]
    pub k3: f64,
}
/// An object as the package records it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectInfo {
    /// The manifest's entry.
    pub spec: ObjectSpec,
    /// The base's ellipsoidal height used, metres.
    pub base_h_m: f64,
    /// The base's centre in the local NED frame (vertices are f32 offsets from it).
    pub center_ned_m: [f64; 3],
    /// Vertex count.
    pub vertices: usize,
    /// Triangle count.
    pub triangles: usize,
    /// CRC-32 of a measured mesh's file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mesh_crc32: Option<u32>,
    /// A textured object's texture: its width and height after processing, texels.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub texture_size: Option<[usize; 2]>,
    /// CRC-32 of the texture's photo file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub texture_crc32: Option<u32>,
}

/// One orthoimage.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ImagerySource {
    /// File (any raster GDAL reads, georeferenced, north-up), relative to the manifest.
    pub path: PathBuf,
    /// Texel size of the finest level, metres.
    pub gsd_m: f64,
    /// The CRS of an image that carries none (PNG or JPEG with a world file), e.g. `EPSG:32610`.
    pub crs: Option<String>,
    /// Horizontal accuracy, 90 % circular error, metres (default 5 m, NAIP's specification).
    pub ce90_m: Option<f64>,
    /// Acquisition date, as the provider states it.
    pub acquired: Option<String>,
    /// Sun elevation at acquisition, degrees, where known.
    pub sun_elevation_deg: Option<f64>,
}

/// The package's metadata section, as JSON (`docs/world-format.md`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Metadata {
    /// Package format version.
    pub format_version: u32,
    /// World name.
    pub name: String,
    /// Origin of the local frame.
    pub origin: [f64; 3],
    /// Terrain tiles, level by level (coarsest first), row-major within a level.
    pub terrain: Vec<LodInfo>,
    /// Sources with their accuracy and checksums.
    pub sources: Vec<SourceInfo>,
    /// The geoid grid used, when any (file name and CRC-32).
    pub geoid: Option<(String, u32)>,
    /// Format version 1's single imagery pyramid; a version-1 package is read as one layer of
    /// `imagery_layers` and this is None.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub imagery: Option<ImageryInfo>,
    /// The imagery layers, finest first: where a finer layer has no coverage, the next coarser
    /// one shows through (a wide base with fine insets).
    #[serde(default)]
    pub imagery_layers: Vec<ImageryLayer>,
    /// The objects, in section order.
    #[serde(default)]
    pub objects: Vec<ObjectInfo>,
    /// The map index's levels (format version 3; `crate::map_index`), none in older packages
    /// and in worlds without imagery.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub map_index: Vec<crate::map_index::MapIndexLevel>,
    /// The manifest, verbatim.
    pub manifest: String,
}

impl Metadata {
    /// A world with nothing in it yet, at the origin of the current format: the start of a
    /// world built in code.
    pub fn empty(name: &str) -> Self {
        Self {
            format_version: crate::package::FORMAT_VERSION,
            name: name.into(),
            origin: [0.0; 3],
            terrain: vec![],
            sources: vec![],
            geoid: None,
            imagery: None,
            imagery_layers: vec![],
            objects: vec![],
            map_index: vec![],
            manifest: String::new(),
        }
    }
}

/// One imagery layer: the sources of one texel size mosaicked onto one grid, cut into square
/// tiles (`crate::imagery`), each tile with its own pyramid.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ImageryLayer {
    /// Local north of the image's (and the tile grid's) top edge, metres.
    pub north_m: f64,
    /// Local east of its left edge, metres.
    pub west_m: f64,
    /// Texel size of the finest level, metres.
    pub texel_m: f64,
    /// The image's width and height, finest texels (the grid's last tiles are padded,
    /// uncovered).
    pub size: [usize; 2],
    /// A tile's side at the finest level, texels (a power of two).
    pub tile_texels: usize,
    /// Tile columns and rows.
    pub tiles: [usize; 2],
    /// Per level, finest first: (texel size m, covered fraction of the image).
    pub levels: Vec<(f64, f64)>,
    /// The sources as the manifest gives them, in order of precedence (where two overlap, the
    /// earlier one's texels are kept), with what each contributed.
    pub sources: Vec<LayerSource>,
}

impl ImageryLayer {
    /// The texel of pyramid level `level` (0 the finest), metres: each level halves the last.
    pub fn level_texel_m(&self, level: usize) -> f64 {
        self.texel_m * (1u64 << level) as f64
    }

    /// Whether its tiles lie at whole tiles north and east of the origin (as `vworld`'s
    /// `[grid] anchor = "origin"` puts them), so that the same ground is the same texels in
    /// every world of that lattice.
    pub fn on_origin_lattice(&self) -> bool {
        let tile_m = self.tile_texels as f64 * self.texel_m;
        let whole = |v: f64| ((v / tile_m) - (v / tile_m).round()).abs() < 1e-9;
        whole(self.north_m) && whole(self.west_m)
    }
}

/// One source of an imagery layer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LayerSource {
    /// The manifest's entry.
    pub source: ImagerySource,
    /// CRC-32 of the image file.
    pub crc32: u32,
    /// Texels of the layer's finest level taken from this source.
    pub texels: usize,
    /// The operation its coordinates took to WGS-84 (None in packages of format 1).
    #[serde(default)]
    pub to_wgs84: Option<DatumOperation>,
}

/// The horizontal operation from a source's CRS to WGS-84, as PROJ names and rates it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DatumOperation {
    /// The source's CRS, as PROJ names it ("NAD83 / UTM zone 10N").
    #[serde(default)]
    pub crs: String,
    /// PROJ's name for it ("Inverse of UTM zone 10N + NAD83 to WGS 84 (1)"), or why it is
    /// unknown.
    pub name: String,
    /// The accuracy PROJ reports, metres (0 for a projection within WGS 84); None where PROJ
    /// states none.
    pub accuracy_m: Option<f64>,
}

/// Format version 1's imagery pyramid: one source.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ImageryInfo {
    /// Local north of the finest level's top edge, metres.
    pub north_m: f64,
    /// Local east of its left edge, metres.
    pub west_m: f64,
    /// Levels, finest first: (width, height, texel size m, covered fraction).
    pub levels: Vec<(usize, usize, f64, f64)>,
    /// The source as the manifest gives it, with the file's CRC-32.
    pub source: ImagerySource,
    /// CRC-32 of the image file.
    pub crc32: u32,
}

/// One terrain tile of one level of detail.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LodInfo {
    /// Level of detail, 0 the coarsest.
    pub level: usize,
    /// Tile column (east) and row (south) within the level.
    pub tile: [usize; 2],
    /// The stated bound, metres: the tile's geometric error for screen-space LOD selection.
    pub max_error_m: f64,
    /// Depth of the skirts hung below the tile's border, metres (twice the bound).
    pub skirt_depth_m: f64,
    /// Of the triangles, how many are skirt (the rest are surface).
    pub skirt_triangles: usize,
    /// The largest error measured at any post, metres.
    pub measured_error_m: f64,
    /// Vertex count.
    pub vertices: usize,
    /// Triangle count.
    pub triangles: usize,
    /// The tile centre in the local NED frame (f64; vertices are f32 offsets from it).
    pub center_ned_m: [f64; 3],
    /// Extent of the tile, local NED metres: [min north, min east, max north, max east].
    pub extent_ne_m: [f64; 4],
}

/// One source as recorded.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SourceInfo {
    /// Path as written in the manifest.
    pub path: String,
    /// Kind.
    pub kind: String,
    /// Datum of the input (the package holds ellipsoidal heights).
    pub vertical_datum: String,
    /// CRC-32 of the input file.
    pub crc32: u32,
    /// Grid size used (columns, rows).
    pub posts: [usize; 2],
    /// Voids filled by interpolation in the whole source file (before any crop).
    pub voids_filled: usize,
    /// Vertical accuracy LE90, metres.
    pub le90_m: f64,
    /// Horizontal accuracy CE90, metres.
    pub ce90_m: f64,
    /// The operation its coordinates took to WGS-84, for a source in a projected or other CRS
    /// (GeoTIFF); None for DTED, SRTM and EXR grids, which are WGS-84 latitude/longitude.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub to_wgs84: Option<DatumOperation>,
}

/// The north/east extent (south, west, north, east edges in the local frame, metres) of the
/// coarsest level's tiles: the whole terrain. Infinite edges for no tiles.
pub fn level_0_extent_ne_m(terrain: &[LodInfo]) -> [f64; 4] {
    terrain
        .iter()
        .filter(|t| t.level == 0)
        .map(|t| t.extent_ne_m)
        .fold(
            [
                f64::INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::NEG_INFINITY,
            ],
            |a, e| {
                [
                    a[0].min(e[0]),
                    a[1].min(e[1]),
                    a[2].max(e[2]),
                    a[3].max(e[3]),
                ]
            },
        )
}
