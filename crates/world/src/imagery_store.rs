//! A world's imagery tiles, where most of a large world's bytes are: in memory (a world built
//! or changed in memory, a version-1 package), or paged in from the package's files as they
//! are needed and kept within a memory budget, the least recently used tile out first.
//! A paged tile's sections are checked against their CRC-32s when it is read.

use std::sync::Arc;

use crate::imagery::LayerTiles;
use crate::metadata::ImageryLayer;
use crate::package::PackageError;
pub use crate::page_cache::PagingStats;
use crate::page_cache::{PageCache, PageKey};
use crate::section_files::{SectionAt, SectionFiles};

/// One imagery tile's levels, finest first, as (luma, coverage).
pub type TileLevels = Vec<(Vec<u8>, Vec<u8>)>;

/// A world's imagery tiles, by layer and tile (row-major over the layer's grid).
#[derive(Clone, Debug)]
pub struct Imagery {
    tiles_per_layer: Vec<usize>,
    backing: Backing,
}

#[derive(Clone, Debug)]
enum Backing {
    Resident(Vec<Vec<Arc<TileLevels>>>),
    Paged(Arc<Pager>),
}

/// Paged tiles: where each tile's sections are, and the world's page cache.
#[derive(Debug)]
struct Pager {
    files: Arc<SectionFiles>,
    /// Each layer's tiles' sections, gray then coverage for each level finest first.
    sections: Vec<Vec<Vec<SectionAt>>>,
    cache: Arc<PageCache>,
}

fn tile_bytes(tile: &TileLevels) -> usize {
    tile.iter().map(|(g, c)| g.len() + c.len()).sum()
}

impl Imagery {
    /// Layers held in memory.
    pub fn resident(layers: Vec<LayerTiles>) -> Self {
        Self {
            tiles_per_layer: layers.iter().map(Vec::len).collect(),
            backing: Backing::Resident(
                layers
                    .into_iter()
                    .map(|tiles| tiles.into_iter().map(Arc::new).collect())
                    .collect(),
            ),
        }
    }

    /// The tiles of `layers` paged from `files` into `cache`. Refuses, naming `files`'
    /// package, a tile section missing or of a size its layer does not state; `find` gives a
    /// paged section's place by name.
    pub(crate) fn paged(
        files: Arc<SectionFiles>,
        layers: &[ImageryLayer],
        cache: Arc<PageCache>,
        find: &dyn Fn(&str) -> Option<SectionAt>,
        corrupt: impl Fn(String) -> PackageError,
    ) -> Result<Self, PackageError> {
        let mut sections = Vec::with_capacity(layers.len());
        for (index, layer) in layers.iter().enumerate() {
            let side = layer.tile_texels;
            let count = layer.tiles[0] * layer.tiles[1];
            let mut tiles = Vec::with_capacity(count);
            for tile in 0..count {
                let mut parts = Vec::with_capacity(2 * layer.levels.len());
                for k in 0..layer.levels.len() {
                    let prefix = format!("imagery/{index}/{tile}/{k}");
                    let texels = ((side >> k) * (side >> k)) as u64;
                    for part in ["gray", "coverage"] {
                        let at = find(&format!("{prefix}/{part}"))
                            .ok_or_else(|| corrupt(format!("{prefix} has no {part} section")))?;
                        if files.len_of(at) != texels {
                            return Err(corrupt(format!(
                                "{prefix}/{part}: {} bytes for {texels} texels",
                                files.len_of(at)
                            )));
                        }
                        parts.push(at);
                    }
                }
                tiles.push(parts);
            }
            sections.push(tiles);
        }
        Ok(Self {
            tiles_per_layer: sections.iter().map(Vec::len).collect(),
            backing: Backing::Paged(Arc::new(Pager {
                files,
                sections,
                cache,
            })),
        })
    }

    /// How many layers.
    pub fn len(&self) -> usize {
        self.tiles_per_layer.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.tiles_per_layer.is_empty()
    }

    /// How many tiles layer `layer` has (0 beyond the last layer).
    pub fn tile_count(&self, layer: usize) -> usize {
        self.tiles_per_layer.get(layer).copied().unwrap_or(0)
    }

    /// Tile `tile` of layer `layer`, read from the files if it is not held (and a tile least
    /// recently used dropped where the budget needs it). None where there is no such tile; an
    /// error, naming the file, where its bytes are damaged.
    pub fn tile(&self, layer: usize, tile: usize) -> Result<Option<Arc<TileLevels>>, PackageError> {
        match &self.backing {
            Backing::Resident(layers) => Ok(layers.get(layer).and_then(|t| t.get(tile)).cloned()),
            Backing::Paged(pager) => pager.tile(layer, tile),
        }
    }

    /// Tile `tile` of layer `layer` from level `first_level` on (the levels before it empty),
    /// for a copy made elsewhere (the renderer's, on the device): the held tile where it is
    /// held, else read from the files (only those levels' sections) and not kept, so that
    /// uploading a world does not fill the memory budget with tiles the device already holds.
    pub fn read_levels(
        &self,
        layer: usize,
        tile: usize,
        first_level: usize,
    ) -> Result<Option<Arc<TileLevels>>, PackageError> {
        match &self.backing {
            Backing::Resident(layers) => Ok(layers.get(layer).and_then(|t| t.get(tile)).cloned()),
            Backing::Paged(pager) => pager.read_levels(layer, tile, first_level),
        }
    }

    /// Every tile of layer `layer`, read (for the simulator and tools that change or export a
    /// whole layer; a flight reads tiles one at a time).
    pub fn layer(&self, layer: usize) -> Result<LayerTiles, PackageError> {
        (0..self.tile_count(layer))
            .map(|t| {
                Ok(self
                    .tile(layer, t)?
                    .map(|t| (*t).clone())
                    .unwrap_or_default())
            })
            .collect()
    }

    /// Every layer, read.
    pub fn layers(&self) -> Result<Vec<LayerTiles>, PackageError> {
        (0..self.len()).map(|k| self.layer(k)).collect()
    }

    /// The memory budget paged tiles are kept within, bytes (None for imagery in memory).
    pub fn budget_bytes(&self) -> Option<usize> {
        match &self.backing {
            Backing::Resident(_) => None,
            Backing::Paged(pager) => Some(pager.cache.budget_bytes()),
        }
    }

    /// What paging has done, for the imagery and the map index that share the world's
    /// page cache (all zero for imagery in memory).
    pub fn paging_stats(&self) -> PagingStats {
        match &self.backing {
            Backing::Resident(_) => PagingStats::default(),
            Backing::Paged(pager) => pager.cache.stats(),
        }
    }
}

impl PartialEq for Imagery {
    /// The same tiles, texel for texel (paged tiles read to compare; unreadable ones differ).
    fn eq(&self, other: &Self) -> bool {
        self.tiles_per_layer == other.tiles_per_layer
            && matches!((self.layers(), other.layers()), (Ok(a), Ok(b)) if a == b)
    }
}

impl Pager {
    fn read_levels(
        &self,
        layer: usize,
        tile: usize,
        first_level: usize,
    ) -> Result<Option<Arc<TileLevels>>, PackageError> {
        let Some(places) = self.sections.get(layer).and_then(|t| t.get(tile)) else {
            return Ok(None);
        };
        if let Some(held) = self
            .cache
            .held::<TileLevels>(PageKey::ImageryTile(layer, tile))
        {
            return Ok(Some(held));
        }
        let skipped = (2 * first_level).min(places.len());
        let bytes = self.files.read(&places[skipped..])?;
        let levels: TileLevels = (0..skipped / 2)
            .map(|_| (Vec::new(), Vec::new()))
            .chain(
                (0..bytes.len() / 2)
                    .map(|k| (bytes.get(2 * k).to_vec(), bytes.get(2 * k + 1).to_vec())),
            )
            .collect();
        Ok(Some(Arc::new(levels)))
    }

    fn tile(&self, layer: usize, tile: usize) -> Result<Option<Arc<TileLevels>>, PackageError> {
        let Some(places) = self.sections.get(layer).and_then(|t| t.get(tile)) else {
            return Ok(None);
        };
        self.cache
            .get(PageKey::ImageryTile(layer, tile), || {
                let bytes = self.files.read(places)?;
                let levels: TileLevels = (0..bytes.len() / 2)
                    .map(|k| (bytes.get(2 * k).to_vec(), bytes.get(2 * k + 1).to_vec()))
                    .collect();
                let size = tile_bytes(&levels);
                Ok((levels, size))
            })
            .map(Some)
    }
}
