//! The `.vw` world package: the contract between `vworld`, which writes it, and the `vanspr`
//! runtime, which reads it (`docs/world-format.md`). Kept apart from the compiler so that the
//! runtime reads packages without linking GDAL or the meshing code.
//!
//! - [`package`]: the file format (header, sections, index, checksums), written atomically.
//! - [`imagery`]: imagery layers cut into tiles, each with its own pyramid.
//! - [`imagery_store`]: a world's imagery tiles, in memory or paged from its files within a
//!   memory budget.
//! - [`page_cache`]: what a world pages in (imagery tiles, map-index chunks), held within one
//!   memory budget.
//! - [`section_files`]: a package's or a tiled world's sections read by random access, each
//!   checked as it is read.
//! - [`terrain_store`]: a world's terrain meshes, in memory or paged from its files within
//!   the same budget.
//! - [`metadata`]: the metadata section's types.
//! - [`world`]: a package read back and validated as meshes, imagery and objects.
//! - [`tiled`]: an index over tile packages, opened as the one world they make.
#![deny(missing_docs)]

pub mod imagery;
pub mod imagery_store;
pub mod map_index;
mod meaning;
pub mod metadata;
pub mod package;
pub mod page_cache;
pub mod section_files;
pub mod terrain_store;
pub mod tiled;
pub mod world;

pub use imagery_store::{Imagery, TileLevels};
pub use metadata::Metadata;
pub use package::PackageError;
pub use terrain_store::TerrainTiles;
pub use world::{barycentric_ne, ObjectTexture, OpenOptions, TerrainMesh, World};
