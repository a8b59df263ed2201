//! A world's imagery on the device, within a memory budget.
//!
//! A layer that fits the adapter's largest texture and its share of the budget is uploaded
//! whole: its tiles packed side by side into one texture, each tile's level k at k's offsets
//! (tiles are aligned powers of two, so the packed level k is the layer's level k, and
//! filtering is seamless across tile borders).
//!
//! A larger layer is held as two textures the shader nests like two layers, the finer first:
//! a window of W x H whole tiles with all their levels around the views' ground point, moved
//! (its tiles read from the world and uploaded) when the views move off its middle, and the
//! whole layer from a coarser level down, which shows where the window does not reach. The
//! window shows only inside a margin as wide as half the texel of its coarsest level, so every
//! fragment it shows filters the texels the whole layer has there, and its texture coordinates
//! are the whole layer's scaled and shifted: where the layer's and the window's tiles a side
//! are powers of two (a 16 x 16 layer in a 2 x 2 or 4 x 4 window) that is exact in f32 and its
//! pixels are those of the layer uploaded whole; otherwise within rounding (a gray level). A
//! texture array of resident tiles would need the neighbours' texels copied into each tile's
//! border for seamless filtering, and Mesa's software rasterizer samples arrays at half the
//! speed (measured: 32 against 23 ms a view).

use vanspr_world::metadata::{ImageryLayer, MAX_IMAGERY_LAYERS};
use vanspr_world::{Imagery, TileLevels};

use crate::RenderError;

/// A shader layer's georeference and where it shows: (north_m, west_m, width_m, height_m) of
/// its texture's finest level, and the fraction of its width and height inside each edge
/// where it does not show. A window's texture coordinates are its coarse whole's (the next
/// layer's) scaled and shifted, `uv x [su, sv] - [ou, ov]` in `from_next`: where the layer's
/// and the window's tiles a side are powers of two, both are exact in f32, so the window's
/// texels are sampled at exactly the whole layer's positions, and its pixels are the same.
///
/// A layer whose tiles lie on the origin's lattice (a world built with `[grid] anchor =
/// "origin"`) is looked up through coordinates exact in f32 instead (`exact_texel_m`, and no
/// `from_next`): each draw gives an integer texel of the texture near it and the offset of its
/// centre from that texel, the shader adds its fragments' offsets quantized to 1/256 texel, so
/// every texture of the layer, whole, windowed or coarse, of a world of any extent, is
/// sampled at the same texel positions, and the same ground renders the same pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct ShaderLayer {
    pub frame: (f64, f64, f64, f64),
    pub inset: [f32; 2],
    pub from_next: Option<[f32; 4]>,
    pub exact_texel_m: Option<f64>,
}

/// How a layer goes on the device.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Plan {
    /// Whole, in one texture.
    Whole,
    /// A window of `tiles` [columns, rows] with every level, and the whole layer from
    /// `coarse_level` down.
    Windowed {
        tiles: [usize; 2],
        coarse_level: usize,
    },
}

/// Bytes of a square RG8 texture of side `side` with its mip chain (four thirds of level 0).
fn rg8_bytes(width: usize, height: usize) -> usize {
    width * height * 2 * 4 / 3
}

/// Each layer's plan, within `budget_bytes` in all and textures of at most `max_side` texels.
/// Every layer gets an equal share; a layer whole within its share stays whole.
pub(crate) fn plan(
    layers: &[ImageryLayer],
    max_side: usize,
    budget_bytes: usize,
) -> Result<Vec<Plan>, RenderError> {
    let share = budget_bytes / layers.len().max(1);
    let mut plans = Vec::with_capacity(layers.len());
    for (k, layer) in layers.iter().enumerate() {
        let side = layer.tile_texels;
        let [columns, rows] = layer.tiles;
        let whole = [columns * side, rows * side];
        if whole[0].max(whole[1]) <= max_side && rg8_bytes(whole[0], whole[1]) <= share {
            plans.push(Plan::Whole);
            continue;
        }
        // The window: 2 x 2 tiles (fewer where the layer has fewer), which hold the ground
        // at least half a tile around the views' ground point wherever it is; the coarse whole:
        // the first level no wider than the window. Both as the views need them, not as the
        // budget allows, so that the device holds the same for a world of any size; each
        // within half the layer's share.
        let window = [columns.min(2), rows.min(2)];
        let window_bytes = window[0] * window[1] * rg8_bytes(side, side);
        let window_side = window[0].max(window[1]) * side;
        if window_bytes > share / 2 || window_side > max_side {
            return Err(RenderError::Size(format!(
                "imagery layer {k}: a window of {} x {} tiles of {side} texels needs {} MiB, more than a layer's share of the memory budget ({} MiB); raise --world-memory-mb",
                window[0],
                window[1],
                window_bytes >> 20,
                share >> 20
            )));
        }
        let levels = layer.levels.len();
        let coarse_level = (1..levels)
            .find(|&l| {
                let [w, h] = [whole[0] >> l, whole[1] >> l];
                w.max(h) <= max_side.min(window_side) && rg8_bytes(w, h) <= share / 2
            })
            .unwrap_or(levels - 1);
        plans.push(Plan::Windowed {
            tiles: window,
            coarse_level,
        });
    }
    let shader_layers: usize = plans
        .iter()
        .map(|p| if *p == Plan::Whole { 1 } else { 2 })
        .sum();
    if shader_layers > MAX_IMAGERY_LAYERS {
        return Err(RenderError::Size(format!(
            "{} imagery layers, {} of them windowed, need {shader_layers} textures; the renderer nests at most {MAX_IMAGERY_LAYERS}: raise --world-memory-mb so that more stay whole",
            layers.len(),
            shader_layers - layers.len()
        )));
    }
    Ok(plans)
}

/// A windowed layer's window on the device.
struct Window {
    layer: usize,
    texture: wgpu::Texture,
    tiles: [usize; 2],
    /// The tile at its north-west corner, once placed.
    origin: Option<[usize; 2]>,
    /// How far inside its edges it shows, texels of level 0.
    margin_texels: f64,
}

/// The world's imagery on the device: the textures in the shader's order, their bind group
/// entries, and the windows to move.
pub(crate) struct DeviceImagery {
    imagery: Imagery,
    layers: Vec<ImageryLayer>,
    plans: Vec<Plan>,
    pub views: Vec<wgpu::TextureView>,
    windows: Vec<Window>,
    /// Tiles uploaded into windows since the start.
    pub window_uploads: usize,
    /// Bytes of imagery textures on the device.
    pub device_bytes: usize,
}

/// Write `tile`'s levels from `first_level` on into `texture`'s mips from 0, at tile place
/// (`column`, `row`) of each (a tile's level j is `side >> j` a side).
fn write_tile(
    queue: &wgpu::Queue,
    texture: &wgpu::Texture,
    tile: &TileLevels,
    side: u32,
    [column, row]: [u32; 2],
    first_level: usize,
) {
    for (j, (luma, coverage)) in tile.iter().enumerate().skip(first_level) {
        let n = (side >> j).max(1);
        let texels: Vec<u8> = luma
            .iter()
            .zip(coverage)
            .flat_map(|(&l, &c)| [l, c])
            .collect();
        queue.write_texture(
            wgpu::TexelCopyTextureInfo {
                texture,
                mip_level: (j - first_level) as u32,
                origin: wgpu::Origin3d {
                    x: column * n,
                    y: row * n,
                    z: 0,
                },
                aspect: wgpu::TextureAspect::All,
            },
            &texels,
            wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(2 * n),
                rows_per_image: Some(n),
            },
            wgpu::Extent3d {
                width: n,
                height: n,
                depth_or_array_layers: 1,
            },
        );
    }
}

/// Submit the uploads written so far and wait for them: each tile's staging copy is freed
/// before the next tile's is made, so uploading a layer takes one tile of host memory beyond
/// the textures, not a layer's (which a software device would hold twice at its peak).
fn flush_uploads(device: &wgpu::Device, queue: &wgpu::Queue) -> Result<(), RenderError> {
    queue.submit([]);
    device
        .poll(wgpu::PollType::wait_indefinitely())
        .map(|_| ())
        .map_err(|e| RenderError::Device(format!("uploading imagery: {e}")))
}

fn rg8_texture(
    device: &wgpu::Device,
    label: &str,
    width: u32,
    height: u32,
    mips: u32,
) -> wgpu::Texture {
    device.create_texture(&wgpu::TextureDescriptor {
        label: Some(label),
        size: wgpu::Extent3d {
            width,
            height,
            depth_or_array_layers: 1,
        },
        mip_level_count: mips,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format: wgpu::TextureFormat::Rg8Unorm,
        usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
        view_formats: &[],
    })
}

/// Layer `k`'s tile `index` from level `first_level` on, read for the upload (not kept in the
/// world's memory), checked to halve as a mip chain of the layer's levels does.
fn checked_tile(
    imagery: &Imagery,
    layer: &ImageryLayer,
    k: usize,
    index: usize,
    first_level: usize,
) -> Result<std::sync::Arc<TileLevels>, RenderError> {
    let (side, levels) = (layer.tile_texels, layer.levels.len());
    imagery
        .read_levels(k, index, first_level)?
        .filter(|tile| {
            tile.len() == levels
                && tile
                    .iter()
                    .enumerate()
                    .skip(first_level)
                    .all(|(level, (g, c))| {
                        let n = (side >> level).max(1);
                        g.len() == n * n && c.len() == n * n
                    })
        })
        .ok_or_else(|| {
            RenderError::Size(format!(
                "imagery layer {k}: tile {index}'s levels do not halve as a mip chain does"
            ))
        })
}

impl DeviceImagery {
    /// Upload `imagery` (of `layers`) as `plans` say: whole layers and coarse wholes now, tile
    /// by tile (a paged world holds one tile at a time here); windows when first placed.
    pub fn new(
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        layers: &[ImageryLayer],
        imagery: &Imagery,
        plans: &[Plan],
    ) -> Result<Self, RenderError> {
        let mut views = Vec::new();
        let mut windows = Vec::new();
        let mut device_bytes = 0;
        for (k, (layer, plan)) in layers.iter().zip(plans).enumerate() {
            let [columns, rows] = layer.tiles;
            if imagery.tile_count(k) != columns * rows || columns * rows == 0 {
                return Err(RenderError::Size(format!(
                    "imagery layer {k}: {} tiles for a {columns} x {rows} grid",
                    imagery.tile_count(k)
                )));
            }
            let side = layer.tile_texels as u32;
            let levels = layer.levels.len();
            let first_level = match *plan {
                Plan::Whole => 0,
                Plan::Windowed {
                    tiles,
                    coarse_level,
                } => {
                    let texture = rg8_texture(
                        device,
                        "imagery window",
                        tiles[0] as u32 * side,
                        tiles[1] as u32 * side,
                        levels as u32,
                    );
                    device_bytes += rg8_bytes(tiles[0] * side as usize, tiles[1] * side as usize);
                    views.push(texture.create_view(&Default::default()));
                    windows.push(Window {
                        layer: k,
                        texture,
                        tiles,
                        origin: None,
                        // Half a texel of the coarsest level, and one of level 0 to spare.
                        margin_texels: f64::from((1u32 << (levels - 1)) / 2 + 1),
                    });
                    coarse_level
                }
            };
            let (width, height) = (
                (columns as u32 * side) >> first_level,
                (rows as u32 * side) >> first_level,
            );
            let texture = rg8_texture(
                device,
                "imagery layer",
                width.max(1),
                height.max(1),
                (levels - first_level) as u32,
            );
            device_bytes += rg8_bytes(width as usize, height as usize);
            for index in 0..columns * rows {
                let tile = checked_tile(imagery, layer, k, index, first_level)?;
                let place = [(index % columns) as u32, (index / columns) as u32];
                write_tile(queue, &texture, &tile, side, place, first_level);
                flush_uploads(device, queue)?;
            }
            views.push(texture.create_view(&Default::default()));
        }
        Ok(Self {
            imagery: imagery.clone(),
            layers: layers.to_vec(),
            plans: plans.to_vec(),
            views,
            windows,
            window_uploads: 0,
            device_bytes,
        })
    }

    /// How many layers are windowed.
    pub fn windowed_layers(&self) -> usize {
        self.windows.len()
    }

    /// Centre each window on the ground point `centre_ne_m` (local north and east, metres),
    /// uploading its tiles where it moves.
    pub fn place_windows(
        &mut self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        centre_ne_m: [f64; 2],
    ) -> Result<(), RenderError> {
        for window in &mut self.windows {
            let layer = &self.layers[window.layer];
            let extent_m = layer.tile_texels as f64 * layer.texel_m;
            let at = [
                (centre_ne_m[1] - layer.west_m) / extent_m,
                (layer.north_m - centre_ne_m[0]) / extent_m,
            ];
            let origin: [usize; 2] = [0, 1].map(|a| {
                let first = (at[a] - window.tiles[a] as f64 / 2.0).round();
                first.clamp(0.0, (layer.tiles[a] - window.tiles[a]) as f64) as usize
            });
            if window.origin == Some(origin) {
                continue;
            }
            let side = layer.tile_texels as u32;
            for row in 0..window.tiles[1] {
                for column in 0..window.tiles[0] {
                    let index = (origin[1] + row) * layer.tiles[0] + origin[0] + column;
                    let tile = checked_tile(&self.imagery, layer, window.layer, index, 0)?;
                    write_tile(
                        queue,
                        &window.texture,
                        &tile,
                        side,
                        [column as u32, row as u32],
                        0,
                    );
                    flush_uploads(device, queue)?;
                    self.window_uploads += 1;
                }
            }
            window.origin = Some(origin);
        }
        Ok(())
    }

    /// The shader's layers, finest first: a whole layer as itself; a windowed one as its
    /// window (shown inside its margin) then its coarse whole.
    pub fn shader_layers(&self) -> Vec<ShaderLayer> {
        let mut windows = self.windows.iter();
        let mut out = Vec::new();
        for (layer, plan) in self.layers.iter().zip(&self.plans) {
            let extent_m = layer.tile_texels as f64 * layer.texel_m;
            let exact_texel_m = layer.on_origin_lattice().then_some(layer.texel_m);
            let whole = ShaderLayer {
                frame: (
                    layer.north_m,
                    layer.west_m,
                    layer.tiles[0] as f64 * extent_m,
                    layer.tiles[1] as f64 * extent_m,
                ),
                inset: [0.0, 0.0],
                from_next: None,
                exact_texel_m,
            };
            if let Plan::Windowed { tiles, .. } = plan {
                let Some(window) = windows.next() else { break };
                let [c0, r0] = window.origin.unwrap_or([0, 0]);
                let texels = [0, 1].map(|a| (tiles[a] * layer.tile_texels) as f64);
                out.push(ShaderLayer {
                    frame: (
                        layer.north_m - r0 as f64 * extent_m,
                        layer.west_m + c0 as f64 * extent_m,
                        tiles[0] as f64 * extent_m,
                        tiles[1] as f64 * extent_m,
                    ),
                    // A window never placed shows nothing.
                    inset: match window.origin {
                        Some(_) => texels.map(|t| (window.margin_texels / t) as f32),
                        None => [1.0, 1.0],
                    },
                    from_next: exact_texel_m.is_none().then(|| {
                        [
                            (layer.tiles[0] as f64 / tiles[0] as f64) as f32,
                            (layer.tiles[1] as f64 / tiles[1] as f64) as f32,
                            (c0 as f64 / tiles[0] as f64) as f32,
                            (r0 as f64 / tiles[1] as f64) as f32,
                        ]
                    }),
                    exact_texel_m,
                });
            }
            out.push(whole);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn layer(tile_texels: usize, tiles: [usize; 2]) -> ImageryLayer {
        ImageryLayer {
            north_m: 0.0,
            west_m: 0.0,
            texel_m: 1.0,
            size: [tiles[0] * tile_texels, tiles[1] * tile_texels],
            tile_texels,
            tiles,
            levels: vec![(1.0, 1.0); vanspr_world::imagery::levels_per_tile(tile_texels)],
            sources: vec![],
        }
    }

    /// A layer within its share and the adapter's side stays whole; a larger one is windowed
    /// with 2 x 2 tiles and the first coarse level no wider than the window, whatever the
    /// budget beyond it; one whose window does not fit is refused with the budget to raise, and
    /// so are more textures than the shader nests (three layers whole and one windowed, within
    /// 400 MiB: a share of 100 MiB each).
    #[test]
    fn layers_are_whole_or_windowed_as_the_budget_and_the_adapter_allow() {
        let mib = 1 << 20;
        // 16 x 16 tiles of 2,048: 1,365 MiB whole, wider than the adapter. A window of 2 x 2
        // (4,096 a side, 43 MiB) over level 3 (4,096 a side, 43 MiB), in a large budget or in
        // a share just over both.
        let big = layer(2048, [16, 16]);
        for budget in [4096, 512, 90] {
            assert_eq!(
                plan(std::slice::from_ref(&big), 16_384, budget * mib).expect("fits"),
                [Plan::Windowed {
                    tiles: [2, 2],
                    coarse_level: 3,
                }],
                "{budget} MiB"
            );
        }
        // 4 x 4 tiles (171 MiB whole) in a share of 100 MiB: the window over level 1, 4,096 a
        // side.
        assert_eq!(
            plan(&[layer(2048, [4, 4])], 16_384, 100 * mib).expect("fits"),
            [Plan::Windowed {
                tiles: [2, 2],
                coarse_level: 1,
            }]
        );
        // A corridor of 47 x 1 tiles, 96,256 texels long: a window of 2 x 1 over level 5
        // (3,008 texels long).
        assert_eq!(
            plan(&[layer(2048, [47, 1])], 16_384, 512 * mib).expect("fits"),
            [Plan::Windowed {
                tiles: [2, 1],
                coarse_level: 5,
            }]
        );
        let small = layer(2048, [1, 1]);
        assert_eq!(
            plan(std::slice::from_ref(&small), 16_384, 512 * mib).expect("fits"),
            [Plan::Whole]
        );
        let err = plan(&[big], 16_384, 20 * mib)
            .expect_err("too small")
            .to_string();
        assert!(err.contains("raise --world-memory-mb"), "{err}");
        let err = plan(
            &[
                small.clone(),
                small.clone(),
                small.clone(),
                layer(2048, [4, 4]),
            ],
            16_384,
            400 * mib,
        )
        .expect_err("five textures")
        .to_string();
        assert!(err.contains("nests at most 4"), "{err}");
    }
}
