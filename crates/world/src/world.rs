//! Reading a package back as a world: the metadata and each level's mesh, validated.

use std::collections::HashMap;
use std::path::Path;

use std::sync::Arc;

use crate::imagery::{layer_levels, levels_per_tile, tile_layer, LayerTiles, Raster};
use crate::imagery_store::Imagery;
use crate::map_index::{MapChunk, MapLevel};
use crate::metadata::{ImageryLayer, LayerSource, LodInfo, Metadata, MAX_IMAGERY_LAYERS};
use crate::package::{self, PackageError, SectionRef, Sections};
use crate::page_cache::{PageCache, DEFAULT_WORLD_MEMORY_BYTES};
use crate::section_files::{SectionAt, SectionFiles};
use crate::terrain_store::TerrainTiles;

/// One level of the terrain: f32 NED offsets from the level's centre, and counter-clockwise
/// triangles.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TerrainMesh {
    /// Vertex positions.
    pub vertices: Vec<[f32; 3]>,
    /// Vertex indices.
    pub triangles: Vec<[u32; 3]>,
}

/// The barycentric weights of the point (`north`, `east`) in the triangle `a`, `b`, `c`
/// (north, east, down; the third ignored), projected onto the horizontal plane: all three at
/// least zero inside. None for a triangle with no horizontal area.
pub fn barycentric_ne(
    a: &[f64; 3],
    b: &[f64; 3],
    c: &[f64; 3],
    north: f64,
    east: f64,
) -> Option<[f64; 3]> {
    let det = (b[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (b[1] - a[1]);
    if det.abs() < 1e-12 {
        return None;
    }
    let l1 = ((north - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (east - a[1])) / det;
    let l2 = ((b[0] - a[0]) * (east - a[1]) - (north - a[0]) * (b[1] - a[1])) / det;
    Some([1.0 - l1 - l2, l1, l2])
}

/// A loaded world package.
#[derive(Clone, Debug, PartialEq)]
pub struct World {
    /// The metadata section.
    pub metadata: Metadata,
    /// Each terrain tile's mesh, in the order of `metadata.terrain`: paged from the package
    /// as the views need them where the world was opened from a file.
    pub tiles: TerrainTiles,
    /// Each imagery layer's tiles (in the order of `metadata.imagery_layers`), each tile's
    /// levels finest first as (luma, coverage): paged from the package as they are needed
    /// where the world was opened from a file.
    pub imagery: Imagery,
    /// Each object's mesh (f32 NED offsets from its base centre, triangles outward).
    pub objects: Vec<TerrainMesh>,
    /// Each object's texture, where it has one (in the order of `objects`).
    pub object_textures: Vec<Option<ObjectTexture>>,
    /// The map index's levels, in the order of `metadata.map_index`.
    pub map_index: Vec<MapLevel>,
}

/// A textured object's texture coordinates (one per vertex: u right, v down, 0-1 across the
/// texture) and its grayscale texels, row-major from the top-left.
#[derive(Clone, Debug, PartialEq)]
pub struct ObjectTexture {
    /// Texture coordinates, one pair per vertex.
    pub uv: Vec<[f32; 2]>,
    /// Width, texels.
    pub width: usize,
    /// Height, texels.
    pub height: usize,
    /// Luma.
    pub gray: Vec<u8>,
}

impl World {
    /// Read and check everything paged, one page at a time: every terrain mesh, imagery tile
    /// and map-index chunk, each against its CRC-32s and what the metadata states (for a tool
    /// that vouches for a whole package, as `vworld info` does; a flight reads what it needs).
    pub fn check_every_page(&self) -> Result<(), PackageError> {
        for k in 0..self.tiles.len() {
            self.tiles.mesh(k)?;
        }
        for layer in 0..self.imagery.len() {
            for tile in 0..self.imagery.tile_count(layer) {
                self.imagery.read_levels(layer, tile, 0)?;
            }
        }
        for level in &self.map_index {
            for c in 0..level.info.chunk_count() {
                level.chunk(c)?;
            }
        }
        Ok(())
    }

    /// The tiles of one level, read: (metadata, mesh) pairs.
    pub fn level(&self, level: usize) -> Result<Vec<(&LodInfo, Arc<TerrainMesh>)>, PackageError> {
        let mut out = Vec::new();
        for (k, info) in self.metadata.terrain.iter().enumerate() {
            if info.level == level {
                out.push((info, self.tiles.mesh(k)?.unwrap_or_default()));
            }
        }
        Ok(out)
    }

    /// The terrain's local down coordinate at local north/east (metres), from the finest level
    /// (skirts excluded); None off the terrain, and where the tile there cannot be read (the
    /// renderer, which reads every tile its views draw, refuses a damaged one with its error).
    pub fn terrain_down_at(&self, north_m: f64, east_m: f64) -> Option<f64> {
        let finest = self.metadata.terrain.iter().map(|t| t.level).max()?;
        for (index, info) in self.metadata.terrain.iter().enumerate() {
            let [n0, e0, n1, e1] = info.extent_ne_m;
            if info.level != finest || !(n0..=n1).contains(&north_m) || !(e0..=e1).contains(&east_m)
            {
                continue;
            }
            let Ok(Some(mesh)) = self.tiles.mesh(index) else {
                continue;
            };
            let (pn, pe) = (
                north_m - info.center_ned_m[0],
                east_m - info.center_ned_m[1],
            );
            let surface = mesh.triangles.len().saturating_sub(info.skirt_triangles);
            for t in &mesh.triangles[..surface] {
                let [a, b, c] = t.map(|i| mesh.vertices[i as usize].map(f64::from));
                let Some([l0, l1, l2]) = barycentric_ne(&a, &b, &c, pn, pe) else {
                    continue;
                };
                if l0 >= -1e-9 && l1 >= -1e-9 && l2 >= -1e-9 {
                    return Some(info.center_ned_m[2] + l0 * a[2] + l1 * b[2] + l2 * c[2]);
                }
            }
        }
        None
    }

    /// The thesis's world (its 3.3.2): the imagery draped on flat ground at one constant
    /// elevation, the terrain's at the origin (or its mean where the origin is off it), and no
    /// objects. `vanspr fly --thesis-flat` flies against it, to show the constant-elevation
    /// error that the elevation data remove. Reads every terrain tile (an error names a
    /// damaged one).
    pub fn flattened(&self) -> Result<World, PackageError> {
        let mut flat = self.clone();
        let meshes = flat.tiles.make_resident()?;
        let origin_down = self.terrain_down_at(0.0, 0.0).unwrap_or_else(|| {
            let (sum, count) = self
                .metadata
                .terrain
                .iter()
                .zip(meshes.iter())
                .flat_map(|(info, mesh)| {
                    mesh.vertices
                        .iter()
                        .map(move |v| info.center_ned_m[2] + f64::from(v[2]))
                })
                .fold((0.0, 0usize), |(s, n), d| (s + d, n + 1));
            sum / count.max(1) as f64
        });
        for (info, mesh) in self.metadata.terrain.iter().zip(meshes.iter_mut()) {
            let down = (origin_down - info.center_ned_m[2]) as f32;
            for v in &mut Arc::make_mut(mesh).vertices {
                v[2] = down;
            }
        }
        flat.objects.clear();
        flat.object_textures.clear();
        flat.metadata.objects.clear();
        Ok(flat)
    }

    /// Open and validate a package ([`World::open_with`] with the default options).
    pub fn open(path: &Path) -> Result<Self, PackageError> {
        Self::open_with(path, &OpenOptions::default())
    }

    /// Open and validate a package: its header and index, its metadata, every object's mesh
    /// and texture, read and checked now; its imagery tiles', map-index chunks' and terrain
    /// meshes' sizes checked against the index now, and their bytes read (and checked) when
    /// first needed, within `options`' budget.
    /// A tile index (`<name>.vwi`, `crate::tiled`) opens as the world its tiles make.
    pub fn open_with(path: &Path, options: &OpenOptions) -> Result<Self, PackageError> {
        vanspr_files::require_regular(path).map_err(|source| PackageError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let mut start = [0u8; 64];
        let head = std::fs::File::open(path)
            .and_then(|mut f| std::io::Read::read(&mut f, &mut start))
            .unwrap_or(0);
        let (files, index_metadata) = if crate::tiled::is_index(&start[..head]) {
            let text = std::fs::read(path).map_err(|source| PackageError::Io {
                path: path.to_path_buf(),
                source,
            })?;
            let (metadata, files) = crate::tiled::open(path, &text)?;
            (files, Some(metadata))
        } else {
            (SectionFiles::package(path)?, None)
        };
        let files = Arc::new(files);
        // One pass over the names: those read now, and those paged, by name.
        let mut eager: Vec<(&str, SectionAt)> = Vec::new();
        let mut places: HashMap<&str, SectionAt> = HashMap::new();
        for (name, at) in files.names() {
            if !is_paged_section(name) {
                eager.push((name, at));
            } else if places.insert(name, at).is_some() {
                return Err(PackageError::Corrupt {
                    path: path.to_path_buf(),
                    message: format!("section {name:?} appears twice in the index"),
                });
            }
        }
        let bytes = files.read(&eager.iter().map(|(_, at)| *at).collect::<Vec<_>>())?;
        let mut refs: Vec<SectionRef> = index_metadata
            .iter()
            .map(|m| SectionRef {
                name: "metadata",
                bytes: m,
            })
            .collect();
        refs.extend(eager.iter().enumerate().map(|(k, (name, _))| SectionRef {
            name,
            bytes: bytes.get(k),
        }));
        let sections = Sections::new(refs).map_err(|name| PackageError::Corrupt {
            path: path.to_path_buf(),
            message: format!("section {name:?} appears twice"),
        })?;
        Self::from_sections(
            path,
            sections,
            Some(PagedFrom {
                files: files.clone(),
                places: &places,
                budget_bytes: options.memory_budget_bytes,
            }),
        )
    }

    /// [`World::open`] on package bytes already in memory, read from `path` (named in errors).
    pub fn from_bytes(path: &Path, bytes: &[u8]) -> Result<Self, PackageError> {
        Self::from_sections(path, package::index(path, bytes)?, None)
    }

    /// The world of `sections`; its imagery tiles, map-index chunks and terrain meshes paged
    /// from `paged`'s files within its budget where given, else read from `sections`.
    fn from_sections(
        path: &Path,
        sections: Sections,
        paged: Option<PagedFrom>,
    ) -> Result<Self, PackageError> {
        let package = Contents {
            path,
            sections,
            next: std::cell::Cell::new(0),
        };
        if package.sections.get(crate::tiled::TILE_SECTION).is_some() {
            return Err(package
                .corrupt("one tile of a tiled world, not a world: open its index (.vwi)".into()));
        }
        let meta_bytes = package.get("metadata", || "no metadata section".into())?;
        let mut metadata: Metadata = serde_json::from_slice(meta_bytes)
            .map_err(|e| package.corrupt(format!("metadata: {e}")))?;
        crate::meaning::check(&metadata).map_err(|why| package.corrupt(why))?;
        let mut tiles = package.meshes(&metadata, paged.is_none())?;
        if metadata.imagery_layers.len() > MAX_IMAGERY_LAYERS {
            return Err(package.corrupt(format!(
                "{} imagery layers; the format nests at most {MAX_IMAGERY_LAYERS}",
                metadata.imagery_layers.len()
            )));
        }
        // One cache for what is paged, imagery and map index alike: one memory budget.
        let cache = paged
            .as_ref()
            .map(|p| Arc::new(PageCache::new(p.budget_bytes)));
        let imagery = match metadata.imagery.take() {
            Some(v1) if metadata.format_version == 1 => {
                let (layer, layer_tiles) = package.version_1_imagery(v1)?;
                metadata.imagery_layers = vec![layer];
                Imagery::resident(vec![layer_tiles])
            }
            Some(_) => {
                return Err(package.corrupt(format!(
                    "format version {} has imagery_layers, not a version-1 imagery entry",
                    metadata.format_version
                )))
            }
            None => {
                package.check_imagery_layers(&metadata.imagery_layers)?;
                match (&paged, &cache) {
                    (Some(p), Some(cache)) => Imagery::paged(
                        p.files.clone(),
                        &metadata.imagery_layers,
                        cache.clone(),
                        &|name| p.find(name),
                        |why| package.corrupt(why),
                    )?,
                    _ => Imagery::resident(package.imagery_layers(&metadata.imagery_layers)?),
                }
            }
        };
        let (terrain, objects) = match (&paged, &cache) {
            (Some(p), Some(cache)) => (
                TerrainTiles::paged(
                    p.files.clone(),
                    &metadata.terrain,
                    cache.clone(),
                    &|name| p.find(name),
                    |why| package.corrupt(why),
                )?,
                tiles,
            ),
            _ => {
                let objects = tiles.split_off(metadata.terrain.len());
                (TerrainTiles::resident(tiles), objects)
            }
        };
        let object_textures = package.object_textures(&metadata, &objects)?;
        let map_index = package.map_index(&metadata, paged.as_ref().zip(cache.as_ref()))?;
        Ok(Self {
            metadata,
            tiles: terrain,
            imagery,
            objects,
            object_textures,
            map_index,
        })
    }
}

/// Where a world opened from files pages from: its files, the paged sections' places by name
/// (found in the one pass over the names that also picks what is read at open), and the
/// memory budget.
struct PagedFrom<'a> {
    files: Arc<SectionFiles>,
    places: &'a HashMap<&'a str, SectionAt>,
    budget_bytes: usize,
}

impl PagedFrom<'_> {
    fn find(&self, name: &str) -> Option<SectionAt> {
        self.places.get(name).copied()
    }
}

/// How a world is opened.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct OpenOptions {
    /// The most bytes of imagery tiles, map-index chunks and terrain meshes kept in memory at
    /// once ([`DEFAULT_WORLD_MEMORY_BYTES`] by default).
    pub memory_budget_bytes: usize,
}

impl Default for OpenOptions {
    fn default() -> Self {
        Self {
            memory_budget_bytes: DEFAULT_WORLD_MEMORY_BYTES,
        }
    }
}

/// Whether `name` is a section read only when it is needed: a tiled imagery layer's
/// (`imagery/<layer>/<tile>/<level>/gray|coverage`; a version-1 package's untiled
/// `imagery/<level>/...` is read at open), the map index's or a terrain tile's.
fn is_paged_section(name: &str) -> bool {
    (name.starts_with("imagery/") && name.split('/').count() == 5)
        || name.starts_with("map_index/")
        || name.starts_with("terrain/")
}

/// A package's sections as read, found by name (a package of a million objects has
/// millions of sections), for the validation steps of [`World::open`]; every error names the
/// package.
struct Contents<'p, 'a> {
    path: &'p Path,
    sections: Sections<'a>,
    /// Where the section after the last one found is.
    next: std::cell::Cell<usize>,
}

impl Contents<'_, '_> {
    fn corrupt(&self, message: String) -> PackageError {
        PackageError::Corrupt {
            path: self.path.to_path_buf(),
            message,
        }
    }

    /// The section `name`, or the error `missing` says.
    fn get(&self, name: &str, missing: impl FnOnce() -> String) -> Result<&[u8], PackageError> {
        let k = self
            .sections
            .position_near(name, self.next.get())
            .ok_or_else(|| self.corrupt(missing()))?;
        self.next.set(k + 1);
        Ok(self.sections.at(k).bytes)
    }

    /// The map index's levels, each entry checked; their chunks paged from `paged`'s files
    /// into its cache (their sections found, not read) where given, else read from the
    /// sections and checked.
    fn map_index(
        &self,
        metadata: &Metadata,
        paged: Option<(&PagedFrom, &Arc<PageCache>)>,
    ) -> Result<Vec<MapLevel>, PackageError> {
        for (k, info) in metadata.map_index.iter().enumerate() {
            info.check(k).map_err(|why| self.corrupt(why))?;
            if info.chunk_count() > 1 && metadata.format_version < 4 {
                return Err(self.corrupt(format!(
                    "map index level {k} is in {} chunks, which format version {} does not have",
                    info.chunk_count(),
                    metadata.format_version
                )));
            }
        }
        if let Some((paged, cache)) = paged {
            return metadata
                .map_index
                .iter()
                .enumerate()
                .map(|(k, info)| {
                    MapLevel::paged(
                        info,
                        k,
                        paged.files.clone(),
                        &|name| paged.find(name),
                        cache.clone(),
                    )
                    .map_err(|why| self.corrupt(why))
                })
                .collect();
        }
        metadata
            .map_index
            .iter()
            .enumerate()
            .map(|(k, info)| {
                let chunks = (0..info.chunk_count())
                    .map(|c| {
                        let part = |what: &str| {
                            let name = info.section_name(k, c, what);
                            self.get(&name, || format!("{name} is missing"))
                        };
                        MapChunk::decode(
                            info,
                            k,
                            c,
                            [part("features")?, part("descriptors")?, part("cells")?],
                        )
                        .map_err(|why| self.corrupt(why))
                    })
                    .collect::<Result<Vec<_>, _>>()?;
                let level = MapLevel::new(info.clone(), chunks);
                Ok(level)
            })
            .collect()
    }

    /// The terrain levels' meshes (where `with_terrain`), then the objects', each checked
    /// against the metadata's counts, its indices in range and its vertices finite.
    fn meshes(
        &self,
        metadata: &Metadata,
        with_terrain: bool,
    ) -> Result<Vec<TerrainMesh>, PackageError> {
        let terrain = metadata
            .terrain
            .iter()
            .enumerate()
            .filter(|_| with_terrain)
            .map(|(k, t)| ("terrain", k, t.vertices, t.triangles, Some(t)));
        let objects = metadata
            .objects
            .iter()
            .enumerate()
            .map(|(k, o)| ("object", k, o.vertices, o.triangles, None));
        let mut tiles = Vec::with_capacity(metadata.terrain.len() + metadata.objects.len());
        // One name buffer for all: a million objects are two million names.
        let mut name = String::new();
        for (kind, index, vertex_count, triangle_count, tile) in terrain.chain(objects) {
            use std::fmt::Write;
            name.clear();
            let _ = write!(name, "{kind}/{index}/vertices");
            let v = self.get(&name, || format!("{kind} {index} has no vertices"))?;
            name.clear();
            let _ = write!(name, "{kind}/{index}/triangles");
            let t = self.get(&name, || format!("{kind} {index} has no triangles"))?;
            let mesh = crate::terrain_store::decode_mesh(
                (kind, index),
                [v, t],
                [vertex_count, triangle_count],
                tile,
            )
            .map_err(|why| self.corrupt(why))?;
            tiles.push(mesh);
        }
        Ok(tiles)
    }

    /// Version 1 held one untiled pyramid (`imagery/<level>/...`): its finest level, tiled
    /// as vworld now tiles, as the one layer.
    fn version_1_imagery(
        &self,
        v1: crate::metadata::ImageryInfo,
    ) -> Result<(ImageryLayer, LayerTiles), PackageError> {
        let Some(&(width, height, texel_m, covered)) = v1.levels.first() else {
            return Err(self.corrupt("the version-1 imagery has no levels".into()));
        };
        let image = Raster {
            width,
            height,
            gray: self
                .get("imagery/0/gray", || {
                    "imagery level 0 has no gray section".into()
                })?
                .to_vec(),
            coverage: self
                .get("imagery/0/coverage", || {
                    "imagery level 0 has no coverage section".into()
                })?
                .to_vec(),
        };
        if image.gray.len() != width * height || image.coverage.len() != width * height {
            return Err(self.corrupt(format!(
                "imagery level 0: {} and {} bytes for {width}x{height} texels",
                image.gray.len(),
                image.coverage.len()
            )));
        }
        let (tile_texels, grid, tiles) = tile_layer(&image).ok_or_else(|| {
            self.corrupt(format!(
                "imagery of {width}x{height} texels is too large to tile"
            ))
        })?;
        let layer = ImageryLayer {
            north_m: v1.north_m,
            west_m: v1.west_m,
            texel_m,
            size: [width, height],
            tile_texels,
            tiles: grid,
            levels: layer_levels(&tiles, width, height, texel_m),
            sources: vec![LayerSource {
                source: v1.source,
                crc32: v1.crc32,
                to_wgs84: None,
                texels: (covered * (width * height) as f64).round() as usize,
            }],
        };
        Ok((layer, tiles))
    }

    /// Every imagery layer's tiling as its metadata states it: tiles of a power-of-two side,
    /// as many as the format takes, with a level for each halving.
    fn check_imagery_layers(&self, layers: &[ImageryLayer]) -> Result<(), PackageError> {
        for (index, layer) in layers.iter().enumerate() {
            let side = layer.tile_texels;
            let count = layer.tiles[0] * layer.tiles[1];
            if !side.is_power_of_two()
                || count == 0
                || count > crate::imagery::MAX_TILES_PER_LAYER
                || layer.levels.len() != levels_per_tile(side)
            {
                return Err(self.corrupt(format!(
                    "imagery layer {index}: {count} tiles of {side} texels with {} levels",
                    layer.levels.len()
                )));
            }
        }
        Ok(())
    }

    /// Every tile's pyramid of every imagery layer (tilings checked), each level of its
    /// stated size.
    fn imagery_layers(&self, layers: &[ImageryLayer]) -> Result<Vec<LayerTiles>, PackageError> {
        let mut imagery = Vec::new();
        for (index, layer) in layers.iter().enumerate() {
            let side = layer.tile_texels;
            let count = layer.tiles[0] * layer.tiles[1];
            let mut tiles = Vec::with_capacity(count);
            for tile in 0..count {
                let mut levels = Vec::new();
                for k in 0..layer.levels.len() {
                    let prefix = format!("imagery/{index}/{tile}/{k}");
                    let gray = self.get(&format!("{prefix}/gray"), || {
                        format!("{prefix} has no gray section")
                    })?;
                    let coverage = self.get(&format!("{prefix}/coverage"), || {
                        format!("{prefix} has no coverage section")
                    })?;
                    let texels = (side >> k) * (side >> k);
                    if gray.len() != texels || coverage.len() != texels {
                        return Err(self.corrupt(format!(
                            "{prefix}: {} and {} bytes for {texels} texels",
                            gray.len(),
                            coverage.len()
                        )));
                    }
                    levels.push((gray.to_vec(), coverage.to_vec()));
                }
                tiles.push(levels);
            }
            imagery.push(tiles);
        }
        Ok(imagery)
    }

    /// Each textured object's uv per vertex and its gray texels.
    fn object_textures(
        &self,
        metadata: &Metadata,
        objects: &[TerrainMesh],
    ) -> Result<Vec<Option<ObjectTexture>>, PackageError> {
        let mut object_textures = Vec::new();
        for (k, (info, mesh)) in metadata.objects.iter().zip(objects).enumerate() {
            let Some([width, height]) = info.texture_size else {
                object_textures.push(None);
                continue;
            };
            let uv = self.get(&format!("object/{k}/uv"), || {
                format!("object {k} is textured but has no uv section")
            })?;
            let gray = self.get(&format!("object/{k}/texture"), || {
                format!("object {k} is textured but has no texture section")
            })?;
            if uv.len() != mesh.vertices.len() * 8
                || gray.len() != width * height
                || gray.is_empty()
            {
                return Err(self.corrupt(format!(
                    "object {k}: {} uv bytes for {} vertices and {} texels for {width}x{height}",
                    uv.len(),
                    mesh.vertices.len(),
                    gray.len()
                )));
            }
            let uv: Vec<[f32; 2]> = uv
                .chunks_exact(8)
                .map(|c| {
                    [
                        f32::from_le_bytes([c[0], c[1], c[2], c[3]]),
                        f32::from_le_bytes([c[4], c[5], c[6], c[7]]),
                    ]
                })
                .collect();
            if uv.iter().flatten().any(|x| !x.is_finite()) {
                return Err(self.corrupt(format!("object {k}: a texture coordinate is not finite")));
            }
            object_textures.push(Some(ObjectTexture {
                uv,
                width,
                height,
                gray: gray.to_vec(),
            }));
        }
        Ok(object_textures)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metadata::{ImageryInfo, ImagerySource};
    use crate::package::{encode, Section};

    /// A world of one triangle of terrain, which every package must have.
    fn metadata(format_version: u32) -> Metadata {
        Metadata {
            format_version,
            terrain: vec![crate::metadata::LodInfo {
                level: 0,
                tile: [0, 0],
                max_error_m: 0.0,
                skirt_depth_m: 0.0,
                skirt_triangles: 0,
                measured_error_m: 0.0,
                vertices: 3,
                triangles: 1,
                center_ned_m: [0.0; 3],
                extent_ne_m: [0.0, 0.0, 1.0, 1.0],
            }],
            ..Metadata::empty("flat")
        }
    }

    /// The sections of `metadata`'s one terrain triangle.
    fn terrain_sections() -> [Section; 2] {
        let vertices: Vec<u8> = [0.0f32, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        let triangles: Vec<u8> = [0u32, 1, 2].iter().flat_map(|i| i.to_le_bytes()).collect();
        [
            Section {
                name: "terrain/0/vertices".into(),
                bytes: vertices,
            },
            Section {
                name: "terrain/0/triangles".into(),
                bytes: triangles,
            },
        ]
    }

    fn source() -> ImagerySource {
        ImagerySource {
            path: "ortho.tif".into(),
            gsd_m: 1.0,
            crs: None,
            ce90_m: Some(3.0),
            acquired: None,
            sun_elevation_deg: None,
        }
    }

    /// Package bytes of `sections` under header version `version` (its checksum redone).
    fn package_bytes(sections: &[Section], version: u32) -> Vec<u8> {
        let mut bytes = encode(sections).expect("encode");
        bytes[8..12].copy_from_slice(&version.to_le_bytes());
        let crc = crc32fast::hash(&bytes[..60]);
        bytes[60..64].copy_from_slice(&crc.to_le_bytes());
        bytes
    }

    fn open(bytes: &[u8]) -> Result<World, PackageError> {
        let dir = tempfile::tempdir().expect("dir");
        let path = dir.path().join("w.vw");
        std::fs::write(&path, bytes).expect("write");
        World::open(&path)
    }

    /// The thesis's flat world: every terrain vertex of every tile at the terrain's height at
    /// the origin, the imagery untouched, no objects.
    #[test]
    fn a_flattened_world_is_level_at_the_origins_elevation() {
        let mut m = metadata(2);
        let mut second = m.terrain[0].clone();
        second.tile = [0, 1];
        second.center_ned_m = [0.0, 5.0, 12.0];
        second.extent_ne_m = [0.0, 5.0, 1.0, 6.0];
        m.terrain[0].center_ned_m = [0.0, 0.0, -4.0];
        m.terrain.push(second);
        let mesh = |downs: [f32; 3]| TerrainMesh {
            vertices: vec![
                [0.0, 0.0, downs[0]],
                [1.0, 0.0, downs[1]],
                [0.0, 1.0, downs[2]],
            ],
            triangles: vec![[0, 1, 2]],
        };
        let world = World {
            metadata: m,
            tiles: TerrainTiles::resident(vec![mesh([-1.5, 3.0, 7.0]), mesh([2.0, -6.0, 0.5])]),
            imagery: Imagery::resident(vec![]),
            objects: vec![mesh([0.0, -10.0, -20.0])],
            object_textures: vec![None],
            map_index: vec![],
        };
        assert_eq!(world.terrain_down_at(0.0, 0.0), Some(-5.5));
        let flat = world.flattened().expect("resident");
        let tiles = flat.tiles.all().expect("resident");
        for (info, tile) in flat.metadata.terrain.iter().zip(&tiles) {
            for v in &tile.vertices {
                assert_eq!(info.center_ned_m[2] + f64::from(v[2]), -5.5);
            }
        }
        assert_eq!(flat.terrain_down_at(0.2, 5.3), Some(-5.5));
        assert!(flat.objects.is_empty() && flat.object_textures.is_empty());
        assert_eq!(flat.imagery, world.imagery);
    }

    /// A version-1 package (one pyramid, sections `imagery/<level>/...`) reads as one layer
    /// with the same texels, georeference and source.
    #[test]
    fn a_version_1_package_reads_as_one_imagery_layer() {
        let mut m = metadata(1);
        m.imagery = Some(ImageryInfo {
            north_m: 10.0,
            west_m: -20.0,
            levels: vec![(2, 2, 1.0, 0.75)],
            source: source(),
            crc32: 7,
        });
        let [vertices, triangles] = terrain_sections();
        let sections = [
            Section {
                name: "metadata".into(),
                bytes: serde_json::to_vec(&m).expect("json"),
            },
            vertices,
            triangles,
            Section {
                name: "imagery/0/gray".into(),
                bytes: vec![1, 2, 3, 4],
            },
            Section {
                name: "imagery/0/coverage".into(),
                bytes: vec![255, 255, 255, 0],
            },
        ];
        let world = open(&package_bytes(&sections, 1)).expect("a version-1 package opens");
        assert!(world.metadata.imagery.is_none());
        let [layer] = world.metadata.imagery_layers.as_slice() else {
            panic!("one layer: {:?}", world.metadata.imagery_layers);
        };
        assert_eq!(
            (layer.north_m, layer.west_m, layer.texel_m),
            (10.0, -20.0, 1.0)
        );
        assert_eq!(
            (layer.size, layer.tile_texels, layer.tiles),
            ([2, 2], 16, [1, 1])
        );
        assert_eq!(layer.levels, vec![(1.0, 0.75)]);
        assert_eq!(layer.sources[0].source, source());
        assert_eq!((layer.sources[0].crc32, layer.sources[0].texels), (7, 3));
        let image =
            crate::imagery::untile(&world.imagery.layer(0).expect("in memory"), 16, 1, 2, 2);
        assert_eq!(
            (image.gray, image.coverage),
            (vec![1, 2, 3, 4], vec![255, 255, 255, 0])
        );
    }

    /// A package whose checksums all hold but whose terrain vertex lies 100 km off its tile
    /// (a hostile or mis-written package) is refused by name, not drawn.
    #[test]
    fn a_terrain_vertex_off_its_tile_is_refused() {
        let m = metadata(3);
        let [_, triangles] = terrain_sections();
        let far: Vec<u8> = [0.0f32, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0e5, 0.0]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        let sections = [
            Section {
                name: "metadata".into(),
                bytes: serde_json::to_vec(&m).expect("json"),
            },
            Section {
                name: "terrain/0/vertices".into(),
                bytes: far,
            },
            triangles,
        ];
        // Opened from a file, the mesh is read, and refused, when it is first needed; read
        // whole from bytes, at open.
        let dir = tempfile::tempdir().expect("dir");
        let path = dir.path().join("w.vw");
        let bytes = package_bytes(&sections, 3);
        std::fs::write(&path, &bytes).expect("write");
        let world = World::open(&path).expect("meshes are read as they are needed");
        let read = world.tiles.mesh(0).expect_err("a far vertex").to_string();
        let whole = World::from_bytes(&path, &bytes)
            .expect_err("a far vertex")
            .to_string();
        for err in [read, whole] {
            assert!(
                err.contains("terrain 0: the vertex [0.0, 100000.0, 0.0]"),
                "{err}"
            );
            assert!(err.contains("outside its tile's extent"), "{err}");
            assert!(err.contains("w.vw"), "{err}");
        }
    }

    #[test]
    fn too_many_layers_and_a_layer_without_its_texels_are_named() {
        let layer = ImageryLayer {
            north_m: 0.0,
            west_m: 0.0,
            texel_m: 1.0,
            size: [16, 16],
            tile_texels: 16,
            tiles: [1, 1],
            levels: vec![(1.0, 1.0)],
            sources: vec![],
        };
        let with_layers = |n: usize, texels: bool| {
            let mut m = metadata(crate::package::FORMAT_VERSION);
            m.imagery_layers = vec![layer.clone(); n];
            let mut sections = vec![Section {
                name: "metadata".into(),
                bytes: serde_json::to_vec(&m).expect("json"),
            }];
            sections.extend(terrain_sections());
            for k in 0..n {
                for part in ["gray", "coverage"] {
                    if texels {
                        sections.push(Section {
                            name: format!("imagery/{k}/0/0/{part}"),
                            bytes: vec![9; 256],
                        });
                    }
                }
            }
            open(&package_bytes(&sections, crate::package::FORMAT_VERSION))
        };
        let two = with_layers(2, true).expect("two layers open");
        assert_eq!(two.imagery.len(), 2);
        let err = with_layers(MAX_IMAGERY_LAYERS + 1, true)
            .expect_err("too many")
            .to_string();
        assert!(err.contains("imagery layers"), "{err}");
        let err = with_layers(1, false).expect_err("no texels").to_string();
        assert!(err.contains("imagery/0/0/0 has no gray section"), "{err}");
    }

    /// A world of one layer of `columns` tiles of 16 texels (one level each), tile t's luma t.
    fn tiled_imagery_package(columns: usize) -> Vec<u8> {
        let mut m = metadata(crate::package::FORMAT_VERSION);
        m.imagery_layers = vec![ImageryLayer {
            north_m: 0.0,
            west_m: 0.0,
            texel_m: 1.0,
            size: [16 * columns, 16],
            tile_texels: 16,
            tiles: [columns, 1],
            levels: vec![(1.0, 1.0)],
            sources: vec![],
        }];
        let mut sections = vec![Section {
            name: "metadata".into(),
            bytes: serde_json::to_vec(&m).expect("json"),
        }];
        sections.extend(terrain_sections());
        for t in 0..columns {
            sections.push(Section {
                name: format!("imagery/0/{t}/0/gray"),
                bytes: vec![t as u8; 256],
            });
            sections.push(Section {
                name: format!("imagery/0/{t}/0/coverage"),
                bytes: vec![255; 256],
            });
        }
        package_bytes(&sections, crate::package::FORMAT_VERSION)
    }

    /// Paged within a budget of two tiles, a world's tiles read as the package holds them,
    /// the least recently used dropped first, and never more than the budget held.
    #[test]
    fn imagery_pages_within_its_budget_least_recently_used_first() {
        let bytes = tiled_imagery_package(6);
        let dir = tempfile::tempdir().expect("dir");
        let path = dir.path().join("w.vw");
        std::fs::write(&path, &bytes).expect("write");
        let one_tile = 2 * 256;
        let paged = World::open_with(
            &path,
            &OpenOptions {
                memory_budget_bytes: 2 * one_tile,
            },
        )
        .expect("open");
        let resident = World::from_bytes(&path, &bytes).expect("in memory");
        assert_eq!(
            paged.imagery.paging_stats().reads,
            0,
            "nothing read at open"
        );
        for t in [0, 1, 0, 2, 0, 3] {
            let tile = paged.imagery.tile(0, t).expect("readable").expect("a tile");
            assert_eq!(tile[0].0, vec![t as u8; 256]);
        }
        // 0 and 1 read, 0 held, 2 read in place of 1, 0 held, 3 in place of 2.
        let stats = paged.imagery.paging_stats();
        assert_eq!((stats.reads, stats.evictions), (4, 2), "{stats:?}");
        assert!(stats.peak_bytes <= 2 * one_tile, "{stats:?}");
        assert_eq!(paged.imagery.tile(0, 6).expect("no error"), None);
        assert_eq!(
            paged.imagery, resident.imagery,
            "the same texels paged and in memory"
        );
        assert_eq!(paged, resident);
    }

    /// A damaged imagery tile does not stop the world opening (its size is checked, its bytes
    /// are not read); reading it is refused naming the file and the section, and the other
    /// tiles read. Damaged terrain is refused at open.
    #[test]
    fn a_damaged_imagery_tile_is_refused_when_read_naming_it() {
        let mut bytes = tiled_imagery_package(3);
        let dir = tempfile::tempdir().expect("dir");
        let path = dir.path().join("w.vw");
        std::fs::write(&path, &bytes).expect("write");
        let offset = crate::package::PackageFile::open(&path)
            .expect("intact")
            .entries()
            .iter()
            .find(|e| e.name == "imagery/0/1/0/gray")
            .expect("there")
            .offset as usize;
        bytes[offset + 7] ^= 0x10;
        std::fs::write(&path, &bytes).expect("write");
        let world = World::open(&path).expect("opens: the tile is not read yet");
        let err = world.imagery.tile(0, 1).expect_err("damaged").to_string();
        assert!(err.contains("w.vw"), "{err}");
        assert!(
            err.contains("imagery/0/1/0/gray") && err.contains("checksum"),
            "{err}"
        );
        assert!(world.imagery.tile(0, 2).expect("intact").is_some());

        let mut bytes = tiled_imagery_package(3);
        std::fs::write(&path, &bytes).expect("write");
        let terrain = crate::package::PackageFile::open(&path)
            .expect("intact")
            .entries()
            .iter()
            .find(|e| e.name == "terrain/0/vertices")
            .expect("there")
            .offset as usize;
        bytes[terrain] ^= 1;
        std::fs::write(&path, &bytes).expect("write");
        let world = World::open(&path).expect("terrain is read as it is needed");
        let err = world
            .tiles
            .mesh(0)
            .expect_err("damaged terrain")
            .to_string();
        assert!(
            err.contains("terrain/0/vertices") && err.contains("checksum"),
            "{err}"
        );
    }

    /// A package whose map index is one level of three chunks (16 m cells, one a chunk) over
    /// the imagery of `tiled_imagery_package(3)`, one feature in each chunk, at `version`.
    fn chunked_index_package(version: u32) -> Vec<u8> {
        use crate::map_index::{MapChunk, MapFeature, MapIndexLevel};
        let info = MapIndexLevel {
            layer: 0,
            texel_m: 1.0,
            features: 0,
            north_m: 0.0,
            west_m: 0.0,
            cell_m: 16.0,
            cells: [3, 1],
            sigma_h_m: 1.0,
            sigma_v_m: 1.0,
            chunks: [3, 1],
            chunk_cells: 1,
            chunk_features: vec![0; 3],
        };
        let chunks: Vec<MapChunk> = (0..3)
            .map(|c| {
                let feature = MapFeature {
                    point_ned_m: [-8.0, 16.0 * c as f32 + 8.0, 0.0],
                    size_m: 2.0,
                    response: 0.1,
                };
                MapChunk::new(info.chunk_grid(c), vec![(feature, [c as u8; 128])])
            })
            .collect();
        let level = MapLevel::new(info, chunks);
        let mut sections =
            crate::package::decode(Path::new("w.vw"), &tiled_imagery_package(3)).expect("decodes");
        let mut m: Metadata = serde_json::from_slice(&sections[0].bytes).expect("metadata");
        m.format_version = version;
        m.map_index = vec![level.info.clone()];
        sections[0].bytes = serde_json::to_vec(&m).expect("json");
        for c in 0..3 {
            sections.extend(
                level
                    .chunk(c)
                    .expect("resident")
                    .sections(&level.info, 0, c),
            );
        }
        package_bytes(&sections, version)
    }

    /// A map index in chunks is not read at open; a search reads the chunks its area reaches
    /// and no other; a damaged chunk is refused when read, naming the file and the section; a
    /// version-3 package cannot hold chunks.
    #[test]
    fn map_index_chunks_are_read_as_searches_reach_them() {
        let mut bytes = chunked_index_package(crate::package::FORMAT_VERSION);
        let dir = tempfile::tempdir().expect("dir");
        let path = dir.path().join("w.vw");
        std::fs::write(&path, &bytes).expect("write");
        let world = World::open(&path).expect("opens");
        assert_eq!(
            world.imagery.paging_stats().reads,
            0,
            "nothing read at open"
        );
        let level = &world.map_index[0];
        let found = level.in_area([-10.0, 20.0, -6.0, 28.0]).expect("intact");
        assert_eq!(found.len(), 1);
        assert_eq!(
            found[0].0.descriptor(found[0].1[0])[0],
            1,
            "chunk 1's feature"
        );
        assert_eq!(world.imagery.paging_stats().reads, 1, "one chunk read");
        let all = level.in_area([-16.0, 0.0, 0.0, 48.0]).expect("intact");
        assert_eq!(all.iter().map(|(_, ids)| ids.len()).sum::<usize>(), 3);

        let offset = crate::package::PackageFile::open(&path)
            .expect("intact")
            .entries()
            .iter()
            .find(|e| e.name == "map_index/0/2/descriptors")
            .expect("there")
            .offset as usize;
        bytes[offset + 3] ^= 0x40;
        std::fs::write(&path, &bytes).expect("write");
        let world = World::open(&path).expect("opens: the chunk is not read yet");
        let level = &world.map_index[0];
        assert!(
            level.in_area([-10.0, 0.0, -6.0, 10.0]).is_ok(),
            "chunk 0 reads"
        );
        let err = level
            .in_area([-10.0, 40.0, -6.0, 44.0])
            .expect_err("damaged")
            .to_string();
        assert!(
            err.contains("w.vw") && err.contains("map_index/0/2/descriptors"),
            "{err}"
        );

        std::fs::write(&path, chunked_index_package(3)).expect("write");
        let err = World::open(&path).expect_err("version 3").to_string();
        assert!(err.contains("format version 3 does not have"), "{err}");
    }
}
