//! The map index: features of the orthoimagery, each with its 3D point on the terrain,
//! bucketed on a grid of cells so that a region can be searched without the rest. It is what a
//! lost aircraft matches its rectified frames against (global capture).
//!
//! A level holds one imagery layer's features at one texel size, in chunks: one per imagery
//! tile of its layer (format version 4; a level of one chunk is stored as format version 3
//! stored every level), each chunk over its tile's cells. A chunk is read, and checked, when a
//! search first reaches its cells, and kept in the world's page cache. Sections (level k, in the
//! order of `metadata.map_index`; chunk c row-major over the layer's tile grid, the `<c>/` left
//! out where the level has one chunk):
//! - `map_index/<k>/<c>/features`: per feature five f32, north, east, down (local frame
//!   metres, the terrain's height under it), SIFT support diameter (metres), detector response;
//! - `map_index/<k>/<c>/descriptors`: per feature 128 u8, its SIFT descriptor;
//! - `map_index/<k>/<c>/cells`: u32, `columns x rows + 1` starts over the chunk's own cells:
//!   the features of its cell i (row-major from its north-west) are `starts[i]..starts[i + 1]`.

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::package::{PackageError, Section};
use crate::page_cache::{PageCache, PageKey};
use crate::section_files::{SectionAt, SectionFiles};

/// Bytes of one feature's descriptor.
pub const DESCRIPTOR_BYTES: usize = 128;
const FEATURE_BYTES: usize = 20;
/// The most cells a level's grid may have.
const MOST_CELLS: usize = 1 << 26;

/// A level's entry in the metadata.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MapIndexLevel {
    /// The imagery layer it was described from.
    pub layer: usize,
    /// Texel size of the image described, metres (the layer's texel, doubled per pyramid
    /// level).
    pub texel_m: f64,
    /// Number of features.
    pub features: usize,
    /// Local north of the cell grid's top edge, metres.
    pub north_m: f64,
    /// Local east of its left edge, metres.
    pub west_m: f64,
    /// Side of a cell, metres.
    pub cell_m: f64,
    /// Cell columns and rows.
    pub cells: [usize; 2],
    /// 1-sigma horizontal error of a feature's point, metres: its localization (half a texel
    /// of its scale) and its source's stated CE90, combined.
    pub sigma_h_m: f64,
    /// 1-sigma vertical error of a feature's point, metres: the elevation's stated LE90.
    pub sigma_v_m: f64,
    /// Chunk columns and rows (the layer's imagery tiles); [1, 1] where absent.
    #[serde(default = "one_chunk", skip_serializing_if = "is_one_chunk")]
    pub chunks: [usize; 2],
    /// Cells a side of a chunk; absent for one chunk (which holds every cell).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub chunk_cells: usize,
    /// Each chunk's features, row-major; absent for one chunk (which holds them all).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub chunk_features: Vec<usize>,
}

fn one_chunk() -> [usize; 2] {
    [1, 1]
}

fn is_one_chunk(chunks: &[usize; 2]) -> bool {
    *chunks == [1, 1]
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

/// The place of one chunk's cells: its grid's top-left corner, cell side and cells.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CellGrid {
    /// Local north of the top edge, metres.
    pub north_m: f64,
    /// Local east of the left edge, metres.
    pub west_m: f64,
    /// Side of a cell, metres.
    pub cell_m: f64,
    /// Columns and rows.
    pub cells: [usize; 2],
}

impl CellGrid {
    /// The cell (row-major index) of a point, or None outside the grid.
    fn cell_of(&self, north_m: f64, east_m: f64) -> Option<usize> {
        let row = ((self.north_m - north_m) / self.cell_m).floor();
        let col = ((east_m - self.west_m) / self.cell_m).floor();
        let [columns, rows] = self.cells;
        (row >= 0.0 && col >= 0.0 && (row as usize) < rows && (col as usize) < columns)
            .then(|| row as usize * columns + col as usize)
    }

    /// The cells' (first row, last row, first column, last column) that meet the box [min
    /// north, min east, max north, max east], or None where it misses the grid.
    fn cells_meeting(&self, [n0, e0, n1, e1]: [f64; 4]) -> Option<[usize; 4]> {
        let [columns, rows] = self.cells;
        if columns == 0
            || rows == 0
            || n1 < self.north_m - rows as f64 * self.cell_m
            || n0 > self.north_m
            || e1 < self.west_m
            || e0 > self.west_m + columns as f64 * self.cell_m
        {
            return None;
        }
        let clamp = |x: f64, n: usize| x.floor().clamp(0.0, n as f64 - 1.0) as usize;
        Some([
            clamp((self.north_m - n1) / self.cell_m, rows),
            clamp((self.north_m - n0) / self.cell_m, rows),
            clamp((e0 - self.west_m) / self.cell_m, columns),
            clamp((e1 - self.west_m) / self.cell_m, columns),
        ])
    }
}

impl MapIndexLevel {
    /// How many chunks.
    pub fn chunk_count(&self) -> usize {
        self.chunks[0] * self.chunks[1]
    }

    /// Cells a side of a chunk.
    fn cells_per_chunk(&self) -> usize {
        if self.chunk_count() == 1 {
            self.cells[0].max(self.cells[1])
        } else {
            self.chunk_cells
        }
    }

    /// The whole level's cells, as one grid.
    pub fn grid(&self) -> CellGrid {
        CellGrid {
            north_m: self.north_m,
            west_m: self.west_m,
            cell_m: self.cell_m,
            cells: self.cells,
        }
    }

    /// Chunk `c`'s cells: its part of the level's grid (the last row and column of chunks
    /// hold what is left).
    pub fn chunk_grid(&self, c: usize) -> CellGrid {
        let side = self.cells_per_chunk();
        let (row, col) = (c / self.chunks[0], c % self.chunks[0]);
        let left = |n: usize, i: usize| n.saturating_sub(i * side).min(side);
        CellGrid {
            north_m: self.north_m - (row * side) as f64 * self.cell_m,
            west_m: self.west_m + (col * side) as f64 * self.cell_m,
            cell_m: self.cell_m,
            cells: [left(self.cells[0], col), left(self.cells[1], row)],
        }
    }

    /// Chunk `c`'s features.
    pub fn features_of_chunk(&self, c: usize) -> usize {
        if self.chunk_count() == 1 {
            self.features
        } else {
            self.chunk_features.get(c).copied().unwrap_or(0)
        }
    }

    /// The name of chunk `c`'s section `part` in level `k`.
    pub fn section_name(&self, k: usize, c: usize, part: &str) -> String {
        if self.chunk_count() == 1 {
            format!("map_index/{k}/{part}")
        } else {
            format!("map_index/{k}/{c}/{part}")
        }
    }

    /// Whether this entry can describe a level: its figures finite and positive, its grid and
    /// chunks within bounds, and its chunks' features adding up to its own.
    pub fn check(&self, k: usize) -> Result<(), String> {
        let sane = self.texel_m > 0.0
            && self.cell_m > 0.0
            && self.sigma_h_m >= 0.0
            && self.sigma_v_m >= 0.0
            && self.north_m.is_finite()
            && self.west_m.is_finite();
        if !sane {
            return Err(format!(
                "map index level {k}: texel {} m, cell {} m, sigmas {} / {} m, grid at {} N {} E",
                self.texel_m,
                self.cell_m,
                self.sigma_h_m,
                self.sigma_v_m,
                self.north_m,
                self.west_m
            ));
        }
        self.cells[0]
            .checked_mul(self.cells[1])
            .filter(|c| *c <= MOST_CELLS)
            .ok_or_else(|| format!("map index level {k}: {:?} cells", self.cells))?;
        let chunks = self.chunks[0].checked_mul(self.chunks[1]).unwrap_or(0);
        if chunks == 0 || chunks > crate::imagery::MAX_TILES_PER_LAYER {
            return Err(format!("map index level {k}: {:?} chunks", self.chunks));
        }
        if chunks > 1 {
            let side = self.chunk_cells;
            // The chunks cover the cells (a last row or column may hold none: a tile of a few
            // texels has no cells at a coarse level).
            if side == 0
                || self.cells[0] > self.chunks[0] * side
                || self.cells[1] > self.chunks[1] * side
                || self.chunks[0] > self.cells[0].div_ceil(side) + 1
                || self.chunks[1] > self.cells[1].div_ceil(side) + 1
                || self.chunk_features.len() != chunks
                || self.chunk_features.iter().sum::<usize>() != self.features
            {
                return Err(format!(
                    "map index level {k}: {:?} chunks of {side} cells a side with {} feature counts do not make its {:?} cells and {} features",
                    self.chunks,
                    self.chunk_features.len(),
                    self.cells,
                    self.features
                ));
            }
        }
        Ok(())
    }
}

/// One feature: its point and scale.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MapFeature {
    /// North, east, down of its point on the terrain, local frame metres.
    pub point_ned_m: [f32; 3],
    /// SIFT support diameter on the ground, metres.
    pub size_m: f32,
    /// Detector response.
    pub response: f32,
}

/// One chunk: its features in cell order, their descriptors and its cells' starts.
#[derive(Clone, Debug, PartialEq)]
pub struct MapChunk {
    /// Its cells.
    pub grid: CellGrid,
    /// The features, cell by cell.
    pub features: Vec<MapFeature>,
    /// Their descriptors, `DESCRIPTOR_BYTES` each, in the same order.
    pub descriptors: Vec<u8>,
    starts: Vec<u32>,
}

impl MapChunk {
    /// A chunk from features in any order (with their descriptors): sorted into `grid`'s
    /// cells; features outside it are dropped.
    pub fn new(grid: CellGrid, features: Vec<(MapFeature, [u8; DESCRIPTOR_BYTES])>) -> Self {
        let mut keyed: Vec<(usize, MapFeature, [u8; DESCRIPTOR_BYTES])> = features
            .into_iter()
            .filter_map(|(f, d)| {
                let [n, e, _] = f.point_ned_m.map(f64::from);
                grid.cell_of(n, e).map(|c| (c, f, d))
            })
            .collect();
        // Stable: within a cell the features keep the order they came in (deterministic).
        keyed.sort_by_key(|(c, _, _)| *c);
        let cells = grid.cells[0] * grid.cells[1];
        let mut starts = vec![0u32; cells + 1];
        for (c, _, _) in &keyed {
            starts[c + 1] += 1;
        }
        for c in 0..cells {
            starts[c + 1] += starts[c];
        }
        Self {
            grid,
            features: keyed.iter().map(|(_, f, _)| *f).collect(),
            descriptors: keyed.iter().flat_map(|(_, _, d)| *d).collect(),
            starts,
        }
    }

    /// The indices of the features in the cells that meet the box [min north, min east,
    /// max north, max east] (metres): every feature inside it, and some around it.
    pub fn in_area(&self, area_ne_m: [f64; 4]) -> Vec<usize> {
        let Some([row0, row1, col0, col1]) = self.grid.cells_meeting(area_ne_m) else {
            return vec![];
        };
        let columns = self.grid.cells[0];
        let mut out = Vec::new();
        for row in row0..=row1 {
            let (a, b) = (row * columns + col0, row * columns + col1 + 1);
            out.extend(self.starts[a] as usize..self.starts[b] as usize);
        }
        out
    }

    /// Feature `i`'s descriptor.
    pub fn descriptor(&self, i: usize) -> &[u8] {
        &self.descriptors[i * DESCRIPTOR_BYTES..(i + 1) * DESCRIPTOR_BYTES]
    }

    /// Bytes held.
    fn bytes(&self) -> usize {
        self.features.len() * FEATURE_BYTES + self.descriptors.len() + 4 * self.starts.len()
    }

    /// The chunk's sections, as chunk `c` of level `k` of `info`.
    pub fn sections(&self, info: &MapIndexLevel, k: usize, c: usize) -> Vec<Section> {
        let features = self
            .features
            .iter()
            .flat_map(|f| {
                let [n, e, d] = f.point_ned_m;
                [n, e, d, f.size_m, f.response]
            })
            .flat_map(f32::to_le_bytes)
            .collect();
        vec![
            Section {
                name: info.section_name(k, c, "features"),
                bytes: features,
            },
            Section {
                name: info.section_name(k, c, "descriptors"),
                bytes: self.descriptors.clone(),
            },
            Section {
                name: info.section_name(k, c, "cells"),
                bytes: self.starts.iter().flat_map(|s| s.to_le_bytes()).collect(),
            },
        ]
    }

    /// Chunk `c` of level `k` (entry `info`, checked) from its sections' bytes: sizes, finite
    /// values, cell starts that count up to the features, and each feature inside its own
    /// cell.
    pub fn decode(
        info: &MapIndexLevel,
        k: usize,
        c: usize,
        [features, descriptors, cells]: [&[u8]; 3],
    ) -> Result<Self, String> {
        let grid = info.chunk_grid(c);
        let n = info.features_of_chunk(c);
        let cell_count = grid.cells[0] * grid.cells[1];
        let name = if info.chunk_count() == 1 {
            format!("map index level {k}")
        } else {
            format!("map index level {k} chunk {c}")
        };
        if features.len() != n * FEATURE_BYTES
            || descriptors.len() != n * DESCRIPTOR_BYTES
            || cells.len() != (cell_count + 1) * 4
        {
            return Err(format!(
                "{name}: {} feature, {} descriptor and {} cell bytes for {n} features in {cell_count} cells",
                features.len(),
                descriptors.len(),
                cells.len()
            ));
        }
        let f = |c: &[u8]| f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
        let parsed: Vec<MapFeature> = features
            .chunks_exact(FEATURE_BYTES)
            .map(|c| MapFeature {
                point_ned_m: [f(&c[0..4]), f(&c[4..8]), f(&c[8..12])],
                size_m: f(&c[12..16]),
                response: f(&c[16..20]),
            })
            .collect();
        let starts: Vec<u32> = cells
            .chunks_exact(4)
            .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        if starts[0] != 0
            || starts[cell_count] as usize != n
            || starts.windows(2).any(|w| w[0] > w[1])
        {
            return Err(format!(
                "{name}: the cell starts do not count up from 0 to its {n} features"
            ));
        }
        for cell in 0..cell_count {
            let (first, end) = (starts[cell] as usize, starts[cell + 1] as usize);
            for (i, p) in parsed.iter().enumerate().take(end).skip(first) {
                let [north, east, down] = p.point_ned_m.map(f64::from);
                if !(down.is_finite() && p.size_m.is_finite() && p.response.is_finite())
                    || grid.cell_of(north, east) != Some(cell)
                {
                    return Err(format!(
                        "{name}: feature {i} ({north} N, {east} E, {down} D) is not a finite point of its cell {cell}"
                    ));
                }
            }
        }
        Ok(Self {
            grid,
            features: parsed,
            descriptors: descriptors.to_vec(),
            starts,
        })
    }
}

/// One level: its entry and its chunks, held in memory or paged from the package's files.
#[derive(Clone, Debug)]
pub struct MapLevel {
    /// The metadata entry.
    pub info: MapIndexLevel,
    chunks: Chunks,
}

#[derive(Clone, Debug)]
enum Chunks {
    Resident(Vec<Arc<MapChunk>>),
    Paged(Arc<ChunkPager>),
}

/// Where a paged level's chunks are: its index in the metadata, each chunk's three sections.
#[derive(Debug)]
struct ChunkPager {
    level: usize,
    files: Arc<SectionFiles>,
    sections: Vec<[SectionAt; 3]>,
    cache: Arc<PageCache>,
}

impl PartialEq for MapLevel {
    /// The same entry and chunks (paged chunks read to compare; unreadable ones differ).
    fn eq(&self, other: &Self) -> bool {
        self.info == other.info
            && (0..self.info.chunk_count())
                .all(|c| matches!((self.chunk(c), other.chunk(c)), (Ok(a), Ok(b)) if a == b))
    }
}

/// A chunk and the indices of its features a search found.
pub type ChunkFeatures = (Arc<MapChunk>, Vec<usize>);

impl MapLevel {
    /// A level from its chunks (row-major over `info.chunks`): the entry's feature counts set
    /// from them.
    pub fn new(mut info: MapIndexLevel, chunks: Vec<MapChunk>) -> Self {
        info.features = chunks.iter().map(|c| c.features.len()).sum();
        info.chunk_features = if chunks.len() > 1 {
            chunks.iter().map(|c| c.features.len()).collect()
        } else {
            vec![]
        };
        Self {
            info,
            chunks: Chunks::Resident(chunks.into_iter().map(Arc::new).collect()),
        }
    }

    /// Level `k` of entry `info` (checked), its chunks' sections found among `files` by name
    /// and read, each checked, when a search first reaches them, held in `cache`.
    pub(crate) fn paged(
        info: &MapIndexLevel,
        k: usize,
        files: Arc<SectionFiles>,
        find: &dyn Fn(&str) -> Option<SectionAt>,
        cache: Arc<PageCache>,
    ) -> Result<Self, String> {
        let mut sections = Vec::with_capacity(info.chunk_count());
        for c in 0..info.chunk_count() {
            let at = |part: &str| {
                find(&info.section_name(k, c, part))
                    .ok_or_else(|| format!("{} is missing", info.section_name(k, c, part)))
            };
            sections.push([at("features")?, at("descriptors")?, at("cells")?]);
        }
        Ok(Self {
            info: info.clone(),
            chunks: Chunks::Paged(Arc::new(ChunkPager {
                level: k,
                files,
                sections,
                cache,
            })),
        })
    }

    /// Chunk `c`, read and checked if it is not held.
    pub fn chunk(&self, c: usize) -> Result<Arc<MapChunk>, PackageError> {
        match &self.chunks {
            Chunks::Resident(chunks) => {
                chunks.get(c).cloned().ok_or_else(|| PackageError::Corrupt {
                    path: std::path::PathBuf::new(),
                    message: format!("map index chunk {c} of {}", chunks.len()),
                })
            }
            Chunks::Paged(pager) => pager.chunk(&self.info, c),
        }
    }

    /// The features in the cells that meet the box [min north, min east, max north, max east]
    /// (metres), by chunk: every feature inside it, and some around it. Reads the chunks it
    /// reaches that are not held; an error, naming the file, where one is damaged.
    pub fn in_area(&self, area_ne_m: [f64; 4]) -> Result<Vec<ChunkFeatures>, PackageError> {
        let info = &self.info;
        let mut out = Vec::new();
        // The chunks whose cells meet the box: the box's cells on the whole grid, by chunk.
        let Some([row0, row1, col0, col1]) = info.grid().cells_meeting(area_ne_m) else {
            return Ok(out);
        };
        let side = info.cells_per_chunk().max(1);
        for chunk_row in row0 / side..=row1 / side {
            for chunk_col in col0 / side..=col1 / side {
                let c = chunk_row * info.chunks[0] + chunk_col;
                if info.features_of_chunk(c) == 0 {
                    continue;
                }
                let chunk = self.chunk(c)?;
                let ids = chunk.in_area(area_ne_m);
                if !ids.is_empty() {
                    out.push((chunk, ids));
                }
            }
        }
        Ok(out)
    }
}

impl ChunkPager {
    fn chunk(&self, info: &MapIndexLevel, c: usize) -> Result<Arc<MapChunk>, PackageError> {
        let places = self.sections.get(c).ok_or_else(|| PackageError::Corrupt {
            path: std::path::PathBuf::new(),
            message: format!("map index level {} has no chunk {c}", self.level),
        })?;
        self.cache.get(PageKey::MapChunk(self.level, c), || {
            let bytes = self.files.read(places)?;
            let chunk = MapChunk::decode(
                info,
                self.level,
                c,
                [bytes.get(0), bytes.get(1), bytes.get(2)],
            )
            .map_err(|why| self.files.corrupt(places[0], why))?;
            let size = chunk.bytes();
            Ok((chunk, size))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 4 x 4 grid of 50 m cells in 2 x 2 chunks of 2 x 2 cells.
    fn info() -> MapIndexLevel {
        MapIndexLevel {
            layer: 0,
            texel_m: 2.0,
            features: 0,
            north_m: 100.0,
            west_m: -100.0,
            cell_m: 50.0,
            cells: [4, 4],
            sigma_h_m: 1.5,
            sigma_v_m: 3.0,
            chunks: [2, 2],
            chunk_cells: 2,
            chunk_features: vec![0; 4],
        }
    }

    fn feature(north: f32, east: f32, tag: u8) -> (MapFeature, [u8; DESCRIPTOR_BYTES]) {
        (
            MapFeature {
                point_ned_m: [north, east, -20.0],
                size_m: 4.0,
                response: 0.01,
            },
            [tag; DESCRIPTOR_BYTES],
        )
    }

    /// The level of `info()` with features spread over its chunks (each given to every chunk:
    /// a chunk keeps only those in its cells).
    fn level() -> MapLevel {
        let info = info();
        let all = vec![
            feature(90.0, -90.0, 1), // chunk 0, its cell 0
            feature(-90.0, 90.0, 2), // chunk 3, its cell 3
            feature(10.0, 10.0, 3),  // chunk 1 (row 1, column 2 of the grid): its cell 2
            feature(500.0, 0.0, 4),  // off the grid
            feature(95.0, -60.0, 5), // chunk 0, its cell 0
        ];
        let chunks = (0..4)
            .map(|c| MapChunk::new(info.chunk_grid(c), all.clone()))
            .collect();
        MapLevel::new(info, chunks)
    }

    fn tags(found: Vec<ChunkFeatures>) -> Vec<u8> {
        let mut t: Vec<u8> = found
            .iter()
            .flat_map(|(chunk, ids)| ids.iter().map(|&i| chunk.descriptor(i)[0]))
            .collect();
        t.sort();
        t
    }

    /// A feature is found by any box that contains it and by no box whose cells miss it,
    /// whichever chunk holds it; one outside the grid is dropped; the counts add up by chunk;
    /// each chunk's sections read back to the same chunk.
    #[test]
    fn features_are_found_by_area_across_chunks_and_survive_their_sections() {
        let level = level();
        assert_eq!(level.info.features, 4);
        assert_eq!(level.info.chunk_features, vec![2, 1, 0, 1]);
        level.info.check(0).expect("a consistent entry");
        let found = |area| tags(level.in_area(area).expect("resident"));
        assert_eq!(found([80.0, -95.0, 99.0, -55.0]), vec![1, 5]);
        assert_eq!(found([0.0, 0.0, 20.0, 20.0]), vec![3]);
        assert_eq!(found([-1e4, -1e4, 1e4, 1e4]), vec![1, 2, 3, 5]);
        // A box across the four chunks' corner finds what each holds there.
        assert_eq!(found([-95.0, -95.0, 95.0, 95.0]), vec![1, 2, 3, 5]);
        assert!(found([200.0, 200.0, 300.0, 300.0]).is_empty());
        for c in 0..4 {
            let chunk = level.chunk(c).expect("resident");
            let s = chunk.sections(&level.info, 7, c);
            assert_eq!(s[0].name, format!("map_index/7/{c}/features"));
            let back = MapChunk::decode(&level.info, 7, c, [&s[0].bytes, &s[1].bytes, &s[2].bytes])
                .expect("reads back");
            assert_eq!(back, *chunk);
        }
    }

    /// A level of one chunk is named and counted as a level was before chunks: its sections
    /// `map_index/<k>/<part>`, no chunk fields in its entry.
    #[test]
    fn a_level_of_one_chunk_is_stored_as_before_chunks() {
        let mut info = info();
        info.chunks = [1, 1];
        info.chunk_cells = 0;
        info.chunk_features = vec![];
        let chunk = MapChunk::new(info.chunk_grid(0), vec![feature(90.0, -90.0, 1)]);
        assert_eq!(chunk.grid, info.grid());
        let level = MapLevel::new(info, vec![chunk]);
        assert_eq!(level.info.features, 1);
        let json = serde_json::to_string(&level.info).expect("serializes");
        assert!(!json.contains("chunk"), "{json}");
        let chunk = level.chunk(0).expect("resident");
        let names: Vec<String> = chunk
            .sections(&level.info, 2, 0)
            .into_iter()
            .map(|s| s.name)
            .collect();
        assert_eq!(
            names,
            [
                "map_index/2/features",
                "map_index/2/descriptors",
                "map_index/2/cells"
            ]
        );
    }

    /// A feature moved out of its cell, a cell count that does not add up, a short section,
    /// or chunk counts that do not add up to the level's are refused by what they are.
    #[test]
    fn a_damaged_level_is_refused() {
        let level = level();
        let chunk = level.chunk(0).expect("resident");
        let s = chunk.sections(&level.info, 2, 0);
        let decode = |f: &[u8], d: &[u8], c: &[u8]| MapChunk::decode(&level.info, 2, 0, [f, d, c]);
        let mut moved = s[0].bytes.clone();
        moved[0..4].copy_from_slice(&(-90.0f32).to_le_bytes());
        let err = decode(&moved, &s[1].bytes, &s[2].bytes).expect_err("refused");
        assert!(err.contains("not a finite point of its cell"), "{err}");
        let mut cells = s[2].bytes.clone();
        cells[4..8].copy_from_slice(&7u32.to_le_bytes());
        let err = decode(&s[0].bytes, &s[1].bytes, &cells).expect_err("refused");
        assert!(err.contains("cell starts"), "{err}");
        let err = decode(&s[0].bytes, &s[1].bytes[1..], &s[2].bytes).expect_err("refused");
        assert!(err.contains("map index level 2 chunk 0"), "{err}");
        let mut info = level.info.clone();
        info.chunk_features[1] += 1;
        let err = info.check(3).expect_err("refused");
        assert!(err.contains("map index level 3"), "{err}");
        let mut info = level.info.clone();
        info.chunks = [1, 2];
        assert!(info.check(0).is_err(), "chunks that do not cover the cells");
    }
}
