//! The predictive renderer: what the camera should see of a `.vw` world from hypothesised
//! poses, with depth, on wgpu without a window.
//!
//! - [`pose`]: camera poses in the package's local frame, and from body poses in the run-log
//!   conventions.
//! - [`lod`]: frustum culling and screen-space-error level-of-detail selection.
//! - [`renderer`]: the world on the device as the views need it, N poses per call, read back.
//! - `imagery_gpu`: the imagery on the device within a memory budget, a large layer as a
//!   window around the views over a coarser whole.
//! - `terrain_gpu`: the terrain tiles the views draw on the device, within a budget.
//! - [`view`]: a view's gray, camera-frame depth, labels and pixel classes.
//!
//! It runs on a GPU's Vulkan driver when there is one and on Mesa lavapipe (Vulkan on the
//! CPU, installed by `scripts/setup.sh`) otherwise.
#![deny(missing_docs)]

mod imagery_gpu;
pub mod lod;
pub mod pose;
pub mod renderer;
mod terrain_gpu;
pub mod view;

pub use pose::{BodyPose, ViewPose};
pub use renderer::{ImageryOnDevice, RenderOptions, Renderer};
pub use terrain_gpu::TerrainOnDevice;
pub use view::{PixelClass, View};

/// Why a view could not be rendered.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// No Vulkan adapter: neither a GPU driver nor lavapipe.
    #[error("no Vulkan adapter ({0}); install Mesa's lavapipe with `make setup` (package mesa-vulkan-drivers)")]
    NoAdapter(String),
    /// The device refused or was lost.
    #[error("the render device failed: {0}")]
    Device(String),
    /// A view, batch or texture the adapter cannot take.
    #[error("{0}")]
    Size(String),
    /// A pose that cannot be drawn.
    #[error("{0}")]
    Pose(String),
    /// The world's files could not be read (a damaged imagery tile, say).
    #[error(transparent)]
    World(#[from] vanspr_world::PackageError),
}
