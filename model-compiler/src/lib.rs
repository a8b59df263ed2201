//! The world compiler's library: source ingest and terrain meshing.
//!
//! - [`ingest`]: DTED (.dt0/.dt1/.dt2) and SRTM `.hgt` elevation grids into a [`Heightfield`],
//!   with voids filled by interpolation and counted.
//! - [`simplify`]: a heightfield into an error-bounded TIN by greedy insertion
//!   (Garland and Heckbert 1995, as Fogleman's hmm and Mapbox's Delatin do) on a half-edge
//!   Delaunay triangulation: the mesh's maximum vertical error at every grid post is at most
//!   the stated bound.
//! - [`build`]: a manifest into package sections, which `vanspr_world::package` writes as a
//!   `.vw` file (`docs/world-format.md`).
#![deny(missing_docs)]

pub mod build;
mod error;
pub mod gltf_export;
pub mod ground;
pub mod ingest;
pub mod lattice;
pub mod map_index;
pub mod mesh_import;
pub mod objects;
pub mod photo_texture;
pub mod share;
pub mod simplify;
pub mod tiles;

pub use error::BuildError;
pub use ingest::{Heightfield, IngestError, VerticalDatum};

#[cfg(test)]
mod tests;
