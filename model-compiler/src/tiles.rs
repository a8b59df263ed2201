//! Tiled builds (`docs/world-format.md`, "Tiled worlds"): a world built as `grid` x `grid`
//! tile jobs, each its own process (a Slurm array task, say), and an index over them that
//! `World::open` reads as the one world they make.
//!
//! A tile job builds the whole world's sections that its cell owns, named as the whole build
//! names them: the terrain tiles (level 0, one tile, to cell 0; a tile of a level with p tiles
//! a side to cell (row x grid / p, column x grid / p)), the imagery tiles (likewise over each
//! layer's tile grid) and the objects (object i to cell i mod grid^2). The terrain meshing is
//! split so, and each job resamples only its own imagery tiles, from the sources' windows over
//! them (a texel depends on none but its own position), and describes the map index's chunks
//! over its own imagery tiles. What only the whole world gives (each level's coverage, each
//! source's texels, each map-index chunk's features) each job counts over its own tiles; the
//! index, written once every tile is built, adds the counts up into the whole world's
//! metadata, and holds each tile package's CRC-32, so tiles of different builds are never
//! mixed.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use vanspr_world::metadata::Metadata;
use vanspr_world::package::Section;

use crate::share::Share;
use crate::BuildError;

/// The `format` of a tile package's `tile` section.
pub const TILE_FORMAT: &str = "vanspr-world-tile/3";

/// A tile package's own section (`tile`): which tile it is, the whole-world index of each
/// terrain tile its metadata lists, and its share of each imagery layer's counts and of the
/// elevation's filled voids (its metadata states the whole layer's coverage, sources' texels
/// and voids as zero: the index adds the tiles' counts up).
#[derive(Debug, Serialize, Deserialize)]
struct TileSection {
    format: String,
    grid: usize,
    tile: usize,
    terrain_indices: Vec<usize>,
    imagery_counts: Vec<crate::build::LayerCounts>,
    voids_filled: usize,
}

/// `metadata` without what only the whole world gives and the index fills in: each imagery
/// level's coverage, each source's texels, each map-index level's feature counts, and the
/// elevation's filled voids.
fn without_whole_world_figures(mut metadata: Metadata) -> Metadata {
    for source in &mut metadata.sources {
        source.voids_filled = 0;
    }
    for layer in &mut metadata.imagery_layers {
        for level in &mut layer.levels {
            level.1 = 0.0;
        }
        for source in &mut layer.sources {
            source.texels = 0;
        }
    }
    for level in &mut metadata.map_index {
        level.features = 0;
        level.chunk_features.iter_mut().for_each(|n| *n = 0);
    }
    metadata
}

/// Where tile `tile` of the world `name` is written in `dir`.
pub fn tile_path(dir: &Path, name: &str, tile: usize) -> PathBuf {
    dir.join(format!("{name}.tile-{tile:03}.vw"))
}

/// Build `share` of `manifest` into its tile package in `dir` (atomically); its path, and
/// the job's report.
pub fn build_tile(
    manifest: &Path,
    share: Share,
    dir: &Path,
    on_step: &mut dyn FnMut(&str),
) -> Result<(PathBuf, crate::build::BuildReport), BuildError> {
    let built = crate::build::build_share(manifest, Some(&share), on_step)?;
    let name = metadata_of(&built.sections)?.name;
    let tile = TileSection {
        format: TILE_FORMAT.into(),
        grid: share.grid,
        tile: share.tile,
        terrain_indices: built.terrain_indices,
        imagery_counts: built.imagery_counts,
        voids_filled: built.report.voids_filled,
    };
    let mut sections = vec![Section {
        name: vanspr_world::tiled::TILE_SECTION.into(),
        bytes: serde_json::to_vec_pretty(&tile)
            .map_err(|e| BuildError::Invalid(format!("the tile section: {e}")))?,
    }];
    sections.extend(built.sections);
    let path = tile_path(dir, &name, share.tile);
    std::fs::create_dir_all(dir).map_err(BuildError::read(dir))?;
    vanspr_world::package::write(&path, &sections)?;
    Ok((path, built.report))
}

fn metadata_of(sections: &[Section]) -> Result<Metadata, BuildError> {
    let bytes = sections
        .iter()
        .find(|s| s.name == "metadata")
        .map(|s| s.bytes.as_slice())
        .ok_or_else(|| BuildError::Invalid("a build without metadata".into()))?;
    parse_metadata(bytes)
}

fn parse_metadata(bytes: &[u8]) -> Result<Metadata, BuildError> {
    serde_json::from_slice(bytes).map_err(|e| BuildError::Invalid(format!("metadata: {e}")))
}

/// Tile package `path`'s `tile` and `metadata` sections, read alone (a tile's imagery is most
/// of its bytes, and the index needs none of it), and the package, opened.
fn tile_sections(
    path: &Path,
) -> Result<(TileSection, Metadata, vanspr_world::package::PackageFile), BuildError> {
    let package = vanspr_world::package::PackageFile::open(path)?;
    let position = |name: &str| package.entries().iter().position(|e| e.name == name);
    let not_a_tile = || BuildError::Invalid(format!("{}: not a tile package", path.display()));
    let places = [
        position(vanspr_world::tiled::TILE_SECTION).ok_or_else(not_a_tile)?,
        position("metadata").ok_or_else(not_a_tile)?,
    ];
    let bytes = package.read_sections(&places)?;
    let tile: TileSection = serde_json::from_slice(bytes.get(0)).map_err(|_| not_a_tile())?;
    let metadata = parse_metadata(bytes.get(1))?;
    Ok((tile, metadata, package))
}

/// Assemble the index of the `grid` x `grid` tiles of world `name` in `dir` into
/// `dir/<name>.vwi` (atomically), once every tile is built: the whole world's metadata, each
/// tile's file and CRC-32. Refuses a missing tile, tiles of another grid or build, and
/// terrain tiles missing or built twice.
pub fn write_index(dir: &Path, name: &str, grid: usize) -> Result<PathBuf, BuildError> {
    let mut whole: Option<Metadata> = None;
    let mut first_agreed: Option<Metadata> = None;
    let mut imagery_counts: Vec<crate::build::LayerCounts> = Vec::new();
    // Each map-index level's features and its chunks', added up over the tiles.
    let mut map_counts: Vec<(usize, Vec<usize>)> = Vec::new();
    let mut terrain = Vec::new();
    let mut tiles = Vec::new();
    let mut voids_filled = 0;
    for k in 0..grid * grid {
        let path = tile_path(dir, name, k);
        let (tile, mut metadata, package) = tile_sections(&path)?;
        if tile.format != TILE_FORMAT || tile.grid != grid || tile.tile != k {
            return Err(BuildError::Invalid(format!(
                "{}: tile {} of a {} x {} grid ({}), expected tile {k} of {grid} x {grid}",
                path.display(),
                tile.tile,
                tile.grid,
                tile.grid,
                tile.format
            )));
        }
        if metadata.terrain.len() != tile.terrain_indices.len() {
            return Err(BuildError::Invalid(format!(
                "{}: {} terrain tiles listed, {} indexed",
                path.display(),
                metadata.terrain.len(),
                tile.terrain_indices.len()
            )));
        }
        voids_filled += tile.voids_filled;
        terrain.extend(
            tile.terrain_indices
                .into_iter()
                .zip(metadata.terrain.drain(..)),
        );
        if tile.imagery_counts.len() != metadata.imagery_layers.len()
            || tile
                .imagery_counts
                .iter()
                .zip(&metadata.imagery_layers)
                .any(|(c, l)| c.covered.len() != l.levels.len() || c.given.len() != l.sources.len())
        {
            return Err(BuildError::Invalid(format!(
                "{}: its imagery counts do not fit its layers",
                path.display()
            )));
        }
        if map_counts.is_empty() {
            map_counts = metadata
                .map_index
                .iter()
                .map(|l| (0, vec![0; l.chunk_features.len()]))
                .collect();
        }
        for ((sum, chunks), level) in map_counts.iter_mut().zip(&metadata.map_index) {
            *sum += level.features;
            for (s, c) in chunks.iter_mut().zip(&level.chunk_features) {
                *s += c;
            }
        }
        // Tiles agree on all but what the index fills in.
        let agreed = without_whole_world_figures(metadata.clone());
        match &first_agreed {
            None => {
                first_agreed = Some(agreed);
                whole = Some(metadata);
            }
            Some(first) if *first != agreed => {
                return Err(BuildError::Invalid(format!(
                    "{}: built from another manifest or sources than tile 0",
                    path.display()
                )))
            }
            Some(_) => {}
        }
        if imagery_counts.is_empty() {
            imagery_counts = tile.imagery_counts;
        } else {
            for (sum, counts) in imagery_counts.iter_mut().zip(&tile.imagery_counts) {
                for (s, c) in sum.covered.iter_mut().zip(&counts.covered) {
                    *s += c;
                }
                for (s, c) in sum.given.iter_mut().zip(&counts.given) {
                    *s += c;
                }
            }
        }
        tiles.push(vanspr_world::tiled::TileFile {
            file: path
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
            crc32: vanspr_files::crc32_of_regular(&path).map_err(BuildError::read(&path))?,
            index_crc32: Some(package.index_crc32()),
        });
    }
    let mut metadata = whole.ok_or_else(|| BuildError::Invalid("no tiles".into()))?;
    terrain.sort_by_key(|(index, _)| *index);
    if terrain
        .iter()
        .enumerate()
        .any(|(k, (index, _))| k != *index)
    {
        return Err(BuildError::Invalid(format!(
            "{}: the tiles' terrain is not the whole world's (a tile missing or built twice)",
            dir.display()
        )));
    }
    metadata.terrain = terrain.into_iter().map(|(_, lod)| lod).collect();
    // The whole layers' coverage and sources' texels: the tiles' counts added up (each texel
    // is one tile's), as the whole build counts them.
    for (layer, counts) in metadata.imagery_layers.iter_mut().zip(&imagery_counts) {
        let [width, height] = layer.size;
        for (k, (level, covered)) in layer.levels.iter_mut().zip(&counts.covered).enumerate() {
            level.1 = vanspr_world::imagery::covered_fraction(*covered, width, height, k);
        }
        for (source, given) in layer.sources.iter_mut().zip(&counts.given) {
            source.texels = *given;
        }
    }
    if let Some(source) = metadata.sources.first_mut() {
        source.voids_filled = voids_filled;
    }
    for (level, (features, chunks)) in metadata.map_index.iter_mut().zip(map_counts) {
        level.features = features;
        level.chunk_features = chunks;
    }
    let index = vanspr_world::tiled::TileIndex {
        format: vanspr_world::tiled::INDEX_FORMAT.into(),
        grid,
        metadata,
        tiles,
    };
    let path = dir.join(format!("{name}.vwi"));
    vanspr_world::package::refuse_replacing_other_than(&path, "a tile index", |start| {
        String::from_utf8_lossy(start).contains(vanspr_world::tiled::INDEX_FORMAT)
    })?;
    let text = serde_json::to_vec_pretty(&index)
        .map_err(|e| BuildError::Invalid(format!("the index: {e}")))?;
    vanspr_runlog::write_atomically(&path, &text)
        .map_err(|e| BuildError::Invalid(e.to_string()))?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every terrain tile, imagery tile and object belongs to exactly one share, for grids of
    /// 1 to 5 a side over levels and layers of other sizes than the grid.
    #[test]
    fn every_piece_of_a_world_has_exactly_one_owner() {
        for grid in 1..=5 {
            let shares: Vec<Share> = (0..grid * grid)
                .map(|k| Share::new(grid, k).expect("share"))
                .collect();
            let owners = |owns: &dyn Fn(&Share) -> bool| shares.iter().filter(|s| owns(s)).count();
            for per_side in [1, 2, 3, 4, 8, 16] {
                for row in 0..per_side {
                    for col in 0..per_side {
                        let n = owners(&|s| s.owns_terrain([per_side, per_side], row, col));
                        assert_eq!(n, 1, "grid {grid}, level of {per_side}: ({row}, {col})");
                    }
                }
            }
            for tiles in [[1, 1], [3, 2], [16, 16], [5, 9], [47, 1]] {
                for index in 0..tiles[0] * tiles[1] {
                    assert_eq!(owners(&|s| s.owns_imagery(tiles, index)), 1);
                }
            }
            for index in 0..7 {
                assert_eq!(owners(&|s| s.owns_object(index)), 1);
            }
        }
        // A level with as many tiles a side as the grid gives each share one tile.
        let share = Share::new(4, 6).expect("share");
        let owned: Vec<(usize, usize)> = (0..4)
            .flat_map(|r| (0..4).map(move |c| (r, c)))
            .filter(|&(r, c)| share.owns_terrain([4, 4], r, c))
            .collect();
        assert_eq!(owned, [(1, 2)]);
        assert!(Share::new(4, 16).is_err() && Share::new(0, 0).is_err());
        // A corridor's one row of 47 imagery tiles over 7 x 7 jobs: a job a tile, not 7 jobs
        // of 7 tiles.
        let jobs: Vec<Share> = (0..49).map(|k| Share::new(7, k).expect("share")).collect();
        let owner = |t: usize| jobs.iter().position(|s| s.owns_imagery([47, 1], t));
        let owners: std::collections::BTreeSet<_> = (0..47).map(owner).collect();
        assert_eq!(owners.len(), 47);
        assert!(Share::new(64, 4095).is_ok() && Share::new(65, 0).is_err());
    }

    /// The posts each share counts as its own (its voids) partition the grid, and lie in the
    /// posts it reads for its terrain; on lattices and halvings, grids of 1 to 5 a side.
    #[test]
    fn the_shares_own_posts_partition_the_grid() {
        use crate::lattice::TerrainTiling;
        let lattice = TerrainTiling::Lattice {
            anchor: [7, -3],
            finest_intervals: 8,
        };
        for (tiling, posts) in [(lattice, [101, 77]), (TerrainTiling::Halving, [129, 129])] {
            for grid in 1..=5 {
                let mut count = vec![0; posts[0] * posts[1]];
                for k in 0..grid * grid {
                    let share = Share::new(grid, k).expect("share");
                    let Some([r0, c0, rows, cols]) = share.finest_posts_owned(&tiling, posts, 3)
                    else {
                        continue;
                    };
                    let [tr, tc, th, tw] = share.terrain_posts(&tiling, posts, 3).expect("tiles");
                    assert!(tr <= r0 && tc <= c0 && r0 + rows <= tr + th && c0 + cols <= tc + tw);
                    for r in r0..r0 + rows {
                        for c in c0..c0 + cols {
                            count[r * posts[0] + c] += 1;
                        }
                    }
                }
                assert!(count.iter().all(|&n| n == 1), "grid {grid} over {posts:?}");
            }
        }
    }
}
