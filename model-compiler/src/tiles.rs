//! Tiled builds (`docs/world-format.md`, "Tiled worlds"): a world built as `grid` x `grid`
//! tile jobs, each its own process (a Slurm array task, say), and an index over them that
//! `World::open` reads as the one world they make.
//!
//! A tile job builds the whole world's sections that its cell owns, named as the whole build
//! names them: the terrain tiles (level 0, one tile, to cell 0; a tile of a level with p tiles
//! a side to cell (row x grid / p, column x grid / p)), the imagery tiles (likewise over each
//! layer's tile grid) and the objects (object i to cell i mod grid^2). The terrain meshing,
//! most of a large world's work, is split so; every job still resamples each imagery layer
//! whole (a layer is one grid, and its texels depend on none but their own position, so this
//! is work repeated, not a difference) and keeps its own tiles of it. The index, written once
//! every tile is built, holds the whole world's metadata and each tile package's CRC-32, so
//! tiles of different builds are never mixed.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use vanspr_world::metadata::Metadata;
use vanspr_world::package::Section;

use crate::share::Share;
use crate::BuildError;

/// The `format` of a tile package's `tile` section.
pub const TILE_FORMAT: &str = "vanspr-world-tile/1";

/// A tile package's own section (`tile`): which tile it is and the whole-world index of each
/// terrain tile its metadata lists.
#[derive(Debug, Serialize, Deserialize)]
struct TileSection {
    format: String,
    grid: usize,
    tile: usize,
    terrain_indices: Vec<usize>,
}

/// Where tile `tile` of the world `name` is written in `dir`.
pub fn tile_path(dir: &Path, name: &str, tile: usize) -> PathBuf {
    dir.join(format!("{name}.tile-{tile:03}.vw"))
}

/// Build `share` of `manifest` into its tile package in `dir` (atomically); its path.
pub fn build_tile(
    manifest: &Path,
    share: Share,
    dir: &Path,
    on_step: &mut dyn FnMut(&str),
) -> Result<PathBuf, BuildError> {
    let built = crate::build::build_share(manifest, Some(&share), on_step)?;
    let name = metadata_of(&built.sections)?.name;
    let tile = TileSection {
        format: TILE_FORMAT.into(),
        grid: share.grid,
        tile: share.tile,
        terrain_indices: built.terrain_indices,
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
    Ok(path)
}

fn metadata_of(sections: &[Section]) -> Result<Metadata, BuildError> {
    let bytes = sections
        .iter()
        .find(|s| s.name == "metadata")
        .map(|s| s.bytes.as_slice())
        .ok_or_else(|| BuildError::Invalid("a build without metadata".into()))?;
    serde_json::from_slice(bytes).map_err(|e| BuildError::Invalid(format!("metadata: {e}")))
}

/// Assemble the index of the `grid` x `grid` tiles of world `name` in `dir` into
/// `dir/<name>.vwi` (atomically), once every tile is built: the whole world's metadata, each
/// tile's file and CRC-32. Refuses a missing tile, tiles of another grid or build, and
/// terrain tiles missing or built twice.
pub fn write_index(dir: &Path, name: &str, grid: usize) -> Result<PathBuf, BuildError> {
    let mut whole: Option<Metadata> = None;
    let mut terrain = Vec::new();
    let mut tiles = Vec::new();
    for k in 0..grid * grid {
        let path = tile_path(dir, name, k);
        let bytes = vanspr_files::read_regular(&path).map_err(BuildError::read(&path))?;
        let sections = vanspr_world::package::decode(&path, &bytes)?;
        let tile: TileSection = sections
            .iter()
            .find(|s| s.name == vanspr_world::tiled::TILE_SECTION)
            .and_then(|s| serde_json::from_slice(&s.bytes).ok())
            .ok_or_else(|| {
                BuildError::Invalid(format!("{}: not a tile package", path.display()))
            })?;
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
        let mut metadata = metadata_of(&sections)?;
        if metadata.terrain.len() != tile.terrain_indices.len() {
            return Err(BuildError::Invalid(format!(
                "{}: {} terrain tiles listed, {} indexed",
                path.display(),
                metadata.terrain.len(),
                tile.terrain_indices.len()
            )));
        }
        terrain.extend(
            tile.terrain_indices
                .into_iter()
                .zip(metadata.terrain.drain(..)),
        );
        match &whole {
            None => whole = Some(metadata),
            Some(first) if *first != metadata => {
                return Err(BuildError::Invalid(format!(
                    "{}: built from another manifest or sources than tile 0",
                    path.display()
                )))
            }
            Some(_) => {}
        }
        tiles.push(vanspr_world::tiled::TileFile {
            file: path
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
            crc32: crc32fast::hash(&bytes),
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
                        let n = owners(&|s| s.owns_terrain(per_side, row, col));
                        assert_eq!(n, 1, "grid {grid}, level of {per_side}: ({row}, {col})");
                    }
                }
            }
            for tiles in [[1, 1], [3, 2], [16, 16], [5, 9]] {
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
            .filter(|&(r, c)| share.owns_terrain(4, r, c))
            .collect();
        assert_eq!(owned, [(1, 2)]);
        assert!(Share::new(4, 16).is_err() && Share::new(0, 0).is_err());
    }
}
