//! Tiled worlds (`docs/world-format.md`, "Tiled worlds"): an index (`<name>.vwi`, JSON) over
//! tile packages that `vworld build --tiles G --tile K` wrote one job each. Opened through
//! [`crate::World::open`], an index reads as the one world its tiles make: the index's
//! metadata (the whole world's) over every tile's sections, validated as one package would be,
//! each tile read (and checked against the CRC-32 the index holds) when first needed.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::metadata::Metadata;
use crate::package::PackageError;
use crate::section_files::SectionFiles;

/// The `format` of a tile index.
pub const INDEX_FORMAT: &str = "vanspr-world-tiles/1";
/// The section that marks a package as one tile of a tiled world.
pub const TILE_SECTION: &str = "tile";

/// A tile index as written.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TileIndex {
    /// Always [`INDEX_FORMAT`].
    pub format: String,
    /// Tiles a side.
    pub grid: usize,
    /// The whole world's metadata.
    pub metadata: Metadata,
    /// The tile packages, tile 0 first, beside the index.
    pub tiles: Vec<TileFile>,
}

/// One tile package of an index.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TileFile {
    /// Its file name, in the index's folder.
    pub file: String,
    /// CRC-32 of the whole file, as the index was written.
    pub crc32: u32,
    /// CRC-32 of its section index, as its header states it: checked when the world opens,
    /// instead of reading the whole file when it is first read (absent in older indexes,
    /// whose tiles are read whole then).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub index_crc32: Option<u32>,
}

/// Whether `bytes` (a file's start) is a tile index rather than a package.
pub fn is_index(bytes: &[u8]) -> bool {
    bytes.iter().find(|b| !b.is_ascii_whitespace()) == Some(&b'{')
}

/// The world an index at `path` describes: its metadata, and the sections of every tile but
/// their own metadata and tile marks, opened for reading (each tile's index read, its
/// sections not yet). Refuses, naming the file, an index that is not one, a missing tile, and
/// two tiles holding one section; a tile whose bytes are not those the index was written with
/// is refused when it is first read.
pub fn open(path: &Path, text: &[u8]) -> Result<(Vec<u8>, SectionFiles), PackageError> {
    let corrupt = |path: &Path, message: String| PackageError::Corrupt {
        path: path.to_path_buf(),
        message,
    };
    let index: TileIndex = serde_json::from_slice(text)
        .map_err(|e| corrupt(path, format!("not a tile index: {e}")))?;
    if index.format != INDEX_FORMAT || index.tiles.len() != index.grid * index.grid {
        return Err(corrupt(
            path,
            format!(
                "format {:?} with {} tiles for a {} x {} grid; expected {INDEX_FORMAT:?}, grid^2 tiles",
                index.format,
                index.tiles.len(),
                index.grid,
                index.grid
            ),
        ));
    }
    let metadata =
        serde_json::to_vec(&index.metadata).map_err(|e| corrupt(path, format!("metadata: {e}")))?;
    let dir = path.parent().unwrap_or(Path::new("."));
    let mut tiles = Vec::with_capacity(index.tiles.len());
    for tile in &index.tiles {
        let plain_name = Path::new(&tile.file)
            .file_name()
            .is_some_and(|name| name == tile.file.as_str());
        if !plain_name {
            return Err(corrupt(
                path,
                format!(
                    "tile {:?} is not a file name: an index's tiles lie beside it, in its folder",
                    tile.file.chars().take(80).collect::<String>()
                ),
            ));
        }
        tiles.push((dir.join(&tile.file), tile.crc32, tile.index_crc32));
    }
    let files = SectionFiles::tiles(path, tiles, &["metadata", TILE_SECTION])?;
    Ok((metadata, files))
}
