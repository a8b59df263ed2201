//! The wgpu renderer: the world resident on the device, N poses per call, read back as gray,
//! camera-frame depth and labels.
//!
//! Projection is the ideal pinhole of the camera (renders carry no distortion; real keypoints
//! are undistorted instead). OpenCV pixel centres are integers; a framebuffer pixel i covers
//! [i, i+1) with its centre at i + 0.5, so the projection adds half a pixel, and NDC y is up
//! while v is down. Depth is reversed-Z on an infinite far plane (depth = near / z) in a
//! Depth32Float buffer, compared with Greater; the camera z itself is written to an R32Float
//! target, so the depth read back is metric and exact to f32, not reconstructed.

use std::sync::mpsc;

use glam::{DMat3, DMat4, DVec3, DVec4};
use nalgebra::Vector3;
use vanspr_camera::Camera;
use vanspr_world::metadata::MAX_IMAGERY_LAYERS;
use vanspr_world::World;
use wgpu::util::DeviceExt;

use crate::imagery_gpu::{DeviceImagery, ShaderLayer};
use crate::lod::TileTree;
use crate::pose::ViewPose;
use crate::terrain_gpu::{DeviceTerrain, GpuMesh, TerrainOnDevice};
use crate::view::{View, LABEL_FIRST_OBJECT};
use crate::RenderError;

/// How views are drawn.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RenderOptions {
    /// A tile is refined while its geometric error would span more pixels than this.
    pub max_error_px: f64,
    /// Near plane, metres: nothing closer than this is drawn.
    pub near_m: f64,
    /// Toward the sun (local NED, unit). Objects are always lit by it; terrain only when
    /// `shade_terrain` is set (the orthoimage already carries its own sun).
    pub sun_toward_ned: [f64; 3],
    /// Lambert-shade the terrain toward the sun, normalised so that flat ground keeps its
    /// texture's brightness: the simulator's truth frames, whose sun differs from the ortho's.
    pub shade_terrain: bool,
    /// The most device memory the imagery textures take, bytes: a layer larger than its
    /// share, or than the adapter's largest texture, is held as a window around the views
    /// and a coarser whole (`crate::imagery_gpu`).
    pub imagery_budget_bytes: usize,
    /// The most device memory the terrain's meshes take, bytes, beyond those of the views
    /// being drawn: tiles are uploaded as views first draw them and the least recently drawn
    /// dropped (`crate::terrain_gpu`).
    pub terrain_budget_bytes: usize,
}

/// The renderer's default terrain budget on the device: 64 MiB, an eighth of the world's
/// default memory budget (`vanspr_world::page_cache::DEFAULT_WORLD_MEMORY_BYTES`), as a flight
/// sizes it from its own.
pub const DEFAULT_TERRAIN_BUDGET_BYTES: usize = 64 << 20;

impl Default for RenderOptions {
    fn default() -> Self {
        Self {
            max_error_px: 1.0,
            near_m: 0.5,
            sun_toward_ned: SUN_TOWARD_NED,
            shade_terrain: false,
            imagery_budget_bytes: vanspr_world::page_cache::DEFAULT_WORLD_MEMORY_BYTES,
            terrain_budget_bytes: DEFAULT_TERRAIN_BUDGET_BYTES,
        }
    }
}

/// An object on the device: its mesh, its constant gray, and for a textured object its
/// texture coordinates and texture.
struct GpuObject {
    mesh: GpuMesh,
    gray: f32,
    texture: Option<(wgpu::Buffer, wgpu::BindGroup)>,
}

/// The uniform block of one draw (`shader.wgsl`'s `Draw`), padded to a 512-byte slot.
#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct DrawUniform {
    clip_from_mesh: [[f32; 4]; 4],
    cam_z_from_mesh: [f32; 4],
    uv: [[f32; 4]; MAX_IMAGERY_LAYERS],
    appearance: [f32; 4],
    sun: [f32; 4],
    label: [u32; 4],
    eye: [f32; 4],
    inset_u: [f32; MAX_IMAGERY_LAYERS],
    inset_v: [f32; MAX_IMAGERY_LAYERS],
    uv_scale: [[f32; 4]; MAX_IMAGERY_LAYERS],
    _pad: [[f32; 4]; 13],
}

const SLOT_BYTES: u64 = 512;
const GRAY_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::R8Unorm;
const Z_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::R32Float;
const LABEL_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::R32Uint;
const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;
/// The default sun: toward the south-east, 45 degrees up (NED).
const SUN_TOWARD_NED: [f64; 3] = [-0.5, 0.5, -std::f64::consts::FRAC_1_SQRT_2];

struct Targets {
    layers: u32,
    gray: wgpu::Texture,
    z: wgpu::Texture,
    label: wgpu::Texture,
    depth: wgpu::Texture,
    readback: wgpu::Buffer,
}

/// What of the world's imagery the device holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ImageryOnDevice {
    /// Bytes of imagery textures.
    pub bytes: usize,
    /// Tiles uploaded into windows since the renderer was made.
    pub window_uploads: usize,
    /// Layers held as a window and a coarser whole.
    pub windowed_layers: usize,
}

/// A world resident on a device, ready to render views of it.
pub struct Renderer {
    device: wgpu::Device,
    queue: wgpu::Queue,
    adapter: String,
    pipeline: wgpu::RenderPipeline,
    draw_layout: wgpu::BindGroupLayout,
    uniforms: wgpu::Buffer,
    uniform_group: wgpu::BindGroup,
    imagery_group: wgpu::BindGroup,
    imagery: DeviceImagery,
    terrain: DeviceTerrain,
    objects: Vec<GpuObject>,
    textured_pipeline: wgpu::RenderPipeline,
    tree: TileTree,
    /// The shader's imagery layers as placed for the views being drawn, finest first.
    shader_layers: Vec<ShaderLayer>,
    /// The terrain's mean local down, metres: the ground the imagery windows are placed on.
    ground_down_m: f64,
    camera: Camera,
    options: RenderOptions,
    targets: Option<Targets>,
}

/// The first Vulkan adapter (a GPU when present, else Mesa lavapipe) as a device with its
/// own limits; its name for reports.
fn open_device() -> Result<(wgpu::Device, wgpu::Queue, String, wgpu::Limits), RenderError> {
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor {
        backends: wgpu::Backends::VULKAN,
        ..wgpu::InstanceDescriptor::new_without_display_handle()
    });
    let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
        power_preference: wgpu::PowerPreference::HighPerformance,
        ..Default::default()
    }))
    .map_err(|e| RenderError::NoAdapter(e.to_string()))?;
    let info = adapter.get_info();
    let adapter_name = format!(
        "{} ({:?}, {})",
        info.name, info.device_type, info.driver_info
    );
    let limits = adapter.limits();
    let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
        label: Some("vanspr-render"),
        required_features: wgpu::Features::empty(),
        required_limits: limits.clone(),
        ..Default::default()
    }))
    .map_err(|e| RenderError::Device(e.to_string()))?;
    Ok((device, queue, adapter_name, limits))
}

/// The shader for the world's number of imagery layers, its bind group layouts and the two
/// pipelines: untextured (terrain, plain objects) and textured objects.
struct Pipelines {
    plain: wgpu::RenderPipeline,
    textured: wgpu::RenderPipeline,
    draw_layout: wgpu::BindGroupLayout,
    imagery_layout: wgpu::BindGroupLayout,
    object_texture_layout: wgpu::BindGroupLayout,
}

/// The bind group layouts: each draw's uniforms (a dynamic offset into one buffer); the
/// imagery (layer k's luma and coverage at binding k, the sampler at binding 8);
/// a textured object's texture.
fn bind_group_layouts(device: &wgpu::Device, imagery_layers: usize) -> [wgpu::BindGroupLayout; 3] {
    let draw_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("draw"),
        entries: &[wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: true,
                min_binding_size: wgpu::BufferSize::new(std::mem::size_of::<DrawUniform>() as u64),
            },
            count: None,
        }],
    });
    let texture_entry = |binding, view_dimension| wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::FRAGMENT,
        ty: wgpu::BindingType::Texture {
            sample_type: wgpu::TextureSampleType::Float { filterable: true },
            view_dimension,
            multisampled: false,
        },
        count: None,
    };
    // Layer k's luma and coverage at binding k (its tiles packed into one texture), the
    // sampler at binding 8.
    let mut imagery_entries: Vec<_> = (0..imagery_layers.min(MAX_IMAGERY_LAYERS) as u32)
        .map(|binding| texture_entry(binding, wgpu::TextureViewDimension::D2))
        .collect();
    imagery_entries.push(wgpu::BindGroupLayoutEntry {
        binding: 2 * MAX_IMAGERY_LAYERS as u32,
        visibility: wgpu::ShaderStages::FRAGMENT,
        ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Filtering),
        count: None,
    });
    let imagery_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("imagery"),
        entries: &imagery_entries,
    });
    let object_texture_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("object texture"),
        entries: &[texture_entry(0, wgpu::TextureViewDimension::D2)],
    });
    [draw_layout, imagery_layout, object_texture_layout]
}

impl Pipelines {
    fn new(device: &wgpu::Device, layers: &[ShaderLayer]) -> Self {
        let imagery_layers = layers.len();
        let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("vanspr-render"),
            source: wgpu::ShaderSource::Wgsl(shader_source(layers).into()),
        });
        let [draw_layout, imagery_layout, object_texture_layout] =
            bind_group_layouts(device, imagery_layers);
        let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("vanspr-render"),
            bind_group_layouts: &[Some(&draw_layout), Some(&imagery_layout)],
            immediate_size: 0,
        });
        let textured_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("vanspr-render textured"),
            bind_group_layouts: &[
                Some(&draw_layout),
                Some(&imagery_layout),
                Some(&object_texture_layout),
            ],
            immediate_size: 0,
        });
        let position = [Some(wgpu::VertexBufferLayout {
            array_stride: 12,
            step_mode: wgpu::VertexStepMode::Vertex,
            attributes: &wgpu::vertex_attr_array![0 => Float32x3],
        })];
        let position_and_uv = [
            position[0].clone(),
            Some(wgpu::VertexBufferLayout {
                array_stride: 8,
                step_mode: wgpu::VertexStepMode::Vertex,
                attributes: &wgpu::vertex_attr_array![1 => Float32x2],
            }),
        ];
        let plain = pipeline(device, &shader, &layout, &position, "vs_main", "fs_main");
        let textured = pipeline(
            device,
            &shader,
            &textured_layout,
            &position_and_uv,
            "vs_textured",
            "fs_textured",
        );
        Self {
            plain,
            textured,
            draw_layout,
            imagery_layout,
            object_texture_layout,
        }
    }
}

/// A triangle pipeline drawing into the gray, z and label targets with a reversed depth test.
fn pipeline(
    device: &wgpu::Device,
    shader: &wgpu::ShaderModule,
    layout: &wgpu::PipelineLayout,
    buffers: &[Option<wgpu::VertexBufferLayout>],
    vertex_entry: &str,
    fragment_entry: &str,
) -> wgpu::RenderPipeline {
    let target = |format| {
        Some(wgpu::ColorTargetState {
            format,
            blend: None,
            write_mask: wgpu::ColorWrites::ALL,
        })
    };
    device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some(fragment_entry),
        layout: Some(layout),
        vertex: wgpu::VertexState {
            module: shader,
            entry_point: Some(vertex_entry),
            compilation_options: Default::default(),
            buffers,
        },
        primitive: wgpu::PrimitiveState {
            topology: wgpu::PrimitiveTopology::TriangleList,
            cull_mode: None,
            ..Default::default()
        },
        depth_stencil: Some(wgpu::DepthStencilState {
            format: DEPTH_FORMAT,
            depth_write_enabled: Some(true),
            depth_compare: Some(wgpu::CompareFunction::Greater),
            stencil: Default::default(),
            bias: Default::default(),
        }),
        multisample: Default::default(),
        fragment: Some(wgpu::FragmentState {
            module: shader,
            entry_point: Some(fragment_entry),
            compilation_options: Default::default(),
            targets: &[target(GRAY_FORMAT), target(Z_FORMAT), target(LABEL_FORMAT)],
        }),
        multiview_mask: None,
        cache: None,
    })
}

/// The world's objects as vertex and index buffers, with each textured object's uv buffer
/// and texture.
fn upload_objects(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    object_texture_layout: &wgpu::BindGroupLayout,
    world: &World,
    max_texture_side: u32,
) -> Result<Vec<GpuObject>, RenderError> {
    let mut objects = Vec::new();
    for (k, (info, mesh)) in world
        .metadata
        .objects
        .iter()
        .zip(&world.objects)
        .enumerate()
    {
        let texture = match world.object_textures.get(k).and_then(Option::as_ref) {
            Some(t) => Some(upload_object_texture(
                device,
                queue,
                object_texture_layout,
                t,
                mesh.vertices.len(),
                max_texture_side,
            )?),
            None => None,
        };
        objects.push(GpuObject {
            mesh: GpuMesh::upload(device, "object", mesh, info.center_ned_m),
            gray: info.spec.gray.unwrap_or(128) as f32 / 255.0,
            texture,
        });
    }
    Ok(objects)
}

/// Copy every layer of the gray, z and label targets into the readback buffer.
fn encode_copy_out(
    encoder: &mut wgpu::CommandEncoder,
    targets: &Targets,
    layout: &ReadbackLayout,
    layers: u32,
    [width, height]: [u32; 2],
) {
    for layer in 0..layers {
        for (texture, offset, row) in [
            (&targets.gray, layout.gray_offset(layer), layout.gray_row),
            (&targets.z, layout.z_offset(layer), layout.word_row),
            (&targets.label, layout.label_offset(layer), layout.word_row),
        ] {
            encoder.copy_texture_to_buffer(
                wgpu::TexelCopyTextureInfo {
                    texture,
                    mip_level: 0,
                    origin: wgpu::Origin3d {
                        x: 0,
                        y: 0,
                        z: layer,
                    },
                    aspect: wgpu::TextureAspect::All,
                },
                wgpu::TexelCopyBufferInfo {
                    buffer: &targets.readback,
                    layout: wgpu::TexelCopyBufferLayout {
                        offset,
                        bytes_per_row: Some(row),
                        rows_per_image: Some(height),
                    },
                },
                wgpu::Extent3d {
                    width,
                    height,
                    depth_or_array_layers: 1,
                },
            );
        }
    }
}

fn padded_row_bytes(bytes: u32) -> u32 {
    bytes.div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT) * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT
}

impl Renderer {
    /// Put `world` on the first Vulkan adapter (a GPU when present, else Mesa lavapipe) for
    /// views through `camera`'s ideal pinhole at its resolution: the device, the pipelines,
    /// then the world's imagery, meshes and textures uploaded.
    pub fn new(
        world: &World,
        camera: &Camera,
        options: RenderOptions,
    ) -> Result<Self, RenderError> {
        let (device, queue, adapter_name, limits) = open_device()?;
        let [width, height] = camera.size;
        if width == 0
            || height == 0
            || width > limits.max_texture_dimension_2d
            || height > limits.max_texture_dimension_2d
        {
            return Err(RenderError::Size(format!(
                "a {width}x{height} view; this adapter renders at most {0}x{0}",
                limits.max_texture_dimension_2d
            )));
        }
        let layers = &world.metadata.imagery_layers;
        if layers.len() > MAX_IMAGERY_LAYERS || world.imagery.len() != layers.len() {
            return Err(RenderError::Size(format!(
                "{} imagery layers; this renderer nests at most {MAX_IMAGERY_LAYERS}",
                layers.len()
            )));
        }
        let plans = crate::imagery_gpu::plan(
            layers,
            limits.max_texture_dimension_2d as usize,
            options.imagery_budget_bytes,
        )?;
        let imagery = DeviceImagery::new(&device, &queue, layers, &world.imagery, &plans)?;
        let shader_layers = imagery.shader_layers();
        let pipelines = Pipelines::new(&device, &shader_layers);
        let imagery_group = imagery_bind_group(&device, &pipelines.imagery_layout, &imagery.views);
        let objects = upload_objects(
            &device,
            &queue,
            &pipelines.object_texture_layout,
            world,
            limits.max_texture_dimension_2d,
        )?;
        let tree = TileTree::new(&world.metadata.terrain);
        let terrain = DeviceTerrain::new(
            world.tiles.clone(),
            &world.metadata.terrain,
            options.terrain_budget_bytes,
        );
        let (uniforms, uniform_group) = uniform_buffer(&device, &pipelines.draw_layout, 64);
        Ok(Self {
            device,
            queue,
            adapter: adapter_name,
            pipeline: pipelines.plain,
            textured_pipeline: pipelines.textured,
            draw_layout: pipelines.draw_layout,
            uniforms,
            uniform_group,
            imagery_group,
            imagery,
            terrain,
            objects,
            tree,
            shader_layers,
            ground_down_m: world
                .metadata
                .terrain
                .iter()
                .map(|t| t.center_ned_m[2])
                .sum::<f64>()
                / world.metadata.terrain.len().max(1) as f64,
            camera: camera.ideal(),
            options,
            targets: None,
        })
    }

    /// The adapter in use, for reports.
    pub fn adapter(&self) -> &str {
        &self.adapter
    }

    /// The ideal camera the views are drawn through.
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// The imagery on the device: its bytes, and the tiles uploaded into windows so far.
    pub fn imagery_on_device(&self) -> ImageryOnDevice {
        ImageryOnDevice {
            bytes: self.imagery.device_bytes,
            window_uploads: self.imagery.window_uploads,
            windowed_layers: self.imagery.windowed_layers(),
        }
    }

    /// The terrain on the device: bytes held now and at most, and tiles uploaded.
    pub fn terrain_on_device(&self) -> TerrainOnDevice {
        self.terrain.on_device()
    }

    /// The tiles `pose` would draw (LOD selection and culling), for diagnostics.
    pub fn tiles_for(&self, pose: &ViewPose) -> Result<Vec<usize>, RenderError> {
        Ok(self.tree.select(
            pose,
            &self.camera,
            self.options.max_error_px,
            self.terrain.tiles(),
        )?)
    }

    /// Render every pose in one submission: each pose's tiles and draw uniforms, one pass a
    /// pose into its layer of the targets, the targets copied out, and read back as views.
    pub fn render(&mut self, poses: &[ViewPose]) -> Result<Vec<View>, RenderError> {
        if poses.is_empty() {
            return Ok(Vec::new());
        }
        if let Some(bad) = poses.iter().find(|p| {
            !(p.eye_local_m.iter().all(|x| x.is_finite())
                && p.rot_cam_to_local.iter().all(|x| x.is_finite()))
        }) {
            return Err(RenderError::Pose(format!("a pose is not finite: {bad:?}")));
        }
        let layers = poses.len() as u32;
        let max_layers = self.device.limits().max_texture_array_layers;
        if layers > max_layers {
            return Err(RenderError::Size(format!(
                "{layers} poses in one call; this adapter takes at most {max_layers}"
            )));
        }
        // Windows move to where the views' optical axes meet the ground (taken level at the
        // terrain's mean height): under the eye for a nadir view, ahead of it for an oblique
        // one, no further than ten heights.
        let centre = poses
            .iter()
            .map(|p| {
                let forward = p.rot_cam_to_local * Vector3::z();
                let height_m = (self.ground_down_m - p.eye_local_m.z).max(0.0);
                let reach_m = if forward.z > 0.1 {
                    (height_m / forward.z).min(10.0 * height_m)
                } else {
                    10.0 * height_m
                };
                let ground = p.eye_local_m + forward * reach_m;
                [ground.x, ground.y]
            })
            .fold([0.0, 0.0], |s, g| [s[0] + g[0], s[1] + g[1]])
            .map(|s| s / poses.len() as f64);
        self.imagery
            .place_windows(&self.device, &self.queue, centre)?;
        self.shader_layers = self.imagery.shader_layers();
        let [width, height] = self.camera.size;
        if self.targets.as_ref().is_none_or(|t| t.layers != layers) {
            self.targets = Some(make_targets(&self.device, width, height, layers));
        }
        let (selections, draws_per_pose) = self.upload_draws(poses)?;
        let targets = self.targets.as_ref().expect("targets were made above");
        let mut encoder = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("views"),
            });
        self.encode_passes(&mut encoder, targets, &selections, &draws_per_pose);
        let layout = ReadbackLayout::new(width, height);
        encode_copy_out(&mut encoder, targets, &layout, layers, [width, height]);
        self.queue.submit([encoder.finish()]);
        self.read_back(targets, &layout, poses)
    }

    /// Each pose's tiles, chosen once, and its draws' uniforms written to the uniform buffer
    /// (grown when too small); the draws follow the same list.
    /// The tiles are put on the device before the draws are composed.
    fn upload_draws(&mut self, poses: &[ViewPose]) -> Result<DrawsPerPose, RenderError> {
        let selections: Vec<Vec<usize>> = poses
            .iter()
            .map(|pose| {
                self.tree.select(
                    pose,
                    &self.camera,
                    self.options.max_error_px,
                    self.terrain.tiles(),
                )
            })
            .collect::<Result<_, _>>()?;
        let mut needed: Vec<usize> = selections.iter().flatten().copied().collect();
        needed.sort_unstable();
        needed.dedup();
        self.terrain.hold(&self.device, &needed)?;
        let draws_per_pose: Vec<Vec<DrawUniform>> = poses
            .iter()
            .zip(&selections)
            .map(|(pose, tiles)| self.draws(pose, tiles))
            .collect();
        let total: usize = draws_per_pose.iter().map(Vec::len).sum();
        if (self.uniforms.size() / SLOT_BYTES) < total as u64 {
            (self.uniforms, self.uniform_group) =
                uniform_buffer(&self.device, &self.draw_layout, total.next_power_of_two());
        }
        let all: Vec<DrawUniform> = draws_per_pose.iter().flatten().copied().collect();
        if !all.is_empty() {
            self.queue
                .write_buffer(&self.uniforms, 0, bytemuck::cast_slice(&all));
        }
        Ok((selections, draws_per_pose))
    }

    /// One render pass a pose, into its layer of the targets.
    fn encode_passes(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        targets: &Targets,
        selections: &[Vec<usize>],
        draws_per_pose: &[Vec<DrawUniform>],
    ) {
        let mut slot = 0u32;
        for (layer, draws) in draws_per_pose.iter().enumerate() {
            let view_of = |t: &wgpu::Texture| {
                t.create_view(&wgpu::TextureViewDescriptor {
                    dimension: Some(wgpu::TextureViewDimension::D2),
                    base_array_layer: layer as u32,
                    array_layer_count: Some(1),
                    ..Default::default()
                })
            };
            let (gray, z, label, depth) = (
                view_of(&targets.gray),
                view_of(&targets.z),
                view_of(&targets.label),
                view_of(&targets.depth),
            );
            let clear = |view| {
                Some(wgpu::RenderPassColorAttachment {
                    view,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT),
                        store: wgpu::StoreOp::Store,
                    },
                })
            };
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("view"),
                color_attachments: &[clear(&gray), clear(&z), clear(&label)],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &depth,
                    depth_ops: Some(wgpu::Operations {
                        load: wgpu::LoadOp::Clear(0.0),
                        store: wgpu::StoreOp::Discard,
                    }),
                    stencil_ops: None,
                }),
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            pass.set_bind_group(1, &self.imagery_group, &[]);
            let meshes = self.meshes_for(&selections[layer]);
            debug_assert_eq!(meshes.len(), draws.len());
            // The pipeline changes only between untextured and textured draws.
            let mut textured = None;
            for (mesh, texture) in meshes {
                if textured != Some(texture.is_some()) {
                    textured = Some(texture.is_some());
                    pass.set_pipeline(if texture.is_some() {
                        &self.textured_pipeline
                    } else {
                        &self.pipeline
                    });
                }
                if let Some((uv, group)) = texture {
                    pass.set_bind_group(2, group, &[]);
                    pass.set_vertex_buffer(1, uv.slice(..));
                }
                pass.set_bind_group(0, &self.uniform_group, &[slot * SLOT_BYTES as u32]);
                pass.set_vertex_buffer(0, mesh.vertices.slice(..));
                pass.set_index_buffer(mesh.indices.slice(..), wgpu::IndexFormat::Uint32);
                pass.draw_indexed(0..mesh.index_count, 0, 0..1);
                slot += 1;
            }
        }
    }

    /// Wait for the submission, map the readback buffer and unpack one view a pose.
    fn read_back(
        &self,
        targets: &Targets,
        layout: &ReadbackLayout,
        poses: &[ViewPose],
    ) -> Result<Vec<View>, RenderError> {
        let slice = targets.readback.slice(..);
        let (sender, receiver) = mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |result| {
            let _ = sender.send(result);
        });
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| RenderError::Device(e.to_string()))?;
        receiver
            .recv()
            .map_err(|e| RenderError::Device(e.to_string()))?
            .map_err(|e| RenderError::Device(e.to_string()))?;
        let bytes = slice
            .get_mapped_range()
            .map_err(|e| RenderError::Device(e.to_string()))?;
        let views = (0..poses.len() as u32)
            .map(|layer| layout.unpack(&bytes, layer, poses[layer as usize], &self.camera))
            .collect();
        drop(bytes);
        targets.readback.unmap();
        Ok(views)
    }

    /// Each draw's mesh, with a textured object's uv buffer and texture.
    fn meshes_for(
        &self,
        tiles: &[usize],
    ) -> Vec<(&GpuMesh, Option<&(wgpu::Buffer, wgpu::BindGroup)>)> {
        let tiles = tiles
            .iter()
            .filter_map(|&i| self.terrain.get(i))
            .map(|mesh| (mesh, None));
        tiles
            .chain(self.objects.iter().map(|o| (&o.mesh, o.texture.as_ref())))
            .collect()
    }

    /// Each draw's uniforms: composed in f64 (a mesh's centre and the eye are kilometres
    /// from the origin, and only their difference is small) and cast to f32 for the GPU.
    fn draws(&self, pose: &ViewPose, tiles: &[usize]) -> Vec<DrawUniform> {
        let projection = clip_from_camera(&self.camera, self.options.near_m);
        let rot_local_to_cam = DMat3::from_cols_slice(pose.rot_cam_to_local.transpose().as_slice());
        let eye_local = dvec3(&pose.eye_local_m);
        let sun_local = DVec3::from(self.options.sun_toward_ned).normalize();
        let flat_shade = 0.45 + 0.55 * (-sun_local.z).max(0.0);
        let shade_terrain = if self.options.shade_terrain { 1.0 } else { 0.0 };
        let (mut inset_u, mut inset_v) = ([0.0; MAX_IMAGERY_LAYERS], [0.0; MAX_IMAGERY_LAYERS]);
        for (k, layer) in self
            .shader_layers
            .iter()
            .enumerate()
            .take(MAX_IMAGERY_LAYERS)
        {
            [inset_u[k], inset_v[k]] = layer.inset;
        }
        let draw = |mesh: &GpuMesh, appearance: [f32; 4], (uv, uv_scale): UvFrames, label: u32| {
            let center = dvec3(&mesh.center_local_m);
            let eye = eye_local - center;
            let t = rot_local_to_cam * (center - eye_local);
            let cam_from_mesh = DMat4::from_cols(
                rot_local_to_cam.x_axis.extend(0.0),
                rot_local_to_cam.y_axis.extend(0.0),
                rot_local_to_cam.z_axis.extend(0.0),
                t.extend(1.0),
            );
            DrawUniform {
                clip_from_mesh: (projection * cam_from_mesh).as_mat4().to_cols_array_2d(),
                cam_z_from_mesh: cam_from_mesh.row(2).as_vec4().to_array(),
                uv,
                appearance,
                sun: sun_local.as_vec3().extend(0.0).to_array(),
                label: [label, 0, 0, 0],
                eye: eye.as_vec3().extend(0.0).to_array(),
                inset_u,
                inset_v,
                uv_scale,
                _pad: [[0.0; 4]; 13],
            }
        };
        let tiles = tiles
            .iter()
            .filter_map(|&i| self.terrain.get(i))
            .map(|mesh| {
                // A missing layer's coordinates stay outside [0, 1]: nothing of it shows.
                let mut frames: UvFrames = (
                    [[-1.0, -1.0, 0.0, 0.0]; MAX_IMAGERY_LAYERS],
                    [[0.0; 4]; MAX_IMAGERY_LAYERS],
                );
                for (k, layer) in self
                    .shader_layers
                    .iter()
                    .enumerate()
                    .take(MAX_IMAGERY_LAYERS)
                {
                    (frames.0[k], frames.1[k]) = layer_uv_frame(layer, &mesh.center_local_m);
                }
                draw(
                    mesh,
                    [0.0, 1.0, shade_terrain, flat_shade as f32],
                    frames,
                    0,
                )
            });
        let objects = self.objects.iter().enumerate().map(|(k, object)| {
            draw(
                &object.mesh,
                [object.gray, 0.0, 0.0, 0.0],
                (
                    [[-1.0; 4]; MAX_IMAGERY_LAYERS],
                    [[0.0; 4]; MAX_IMAGERY_LAYERS],
                ),
                LABEL_FIRST_OBJECT + k as u32,
            )
        });
        tiles.chain(objects).collect()
    }
}

/// Each pose's tiles, and its draws' uniforms.
type DrawsPerPose = (Vec<Vec<usize>>, Vec<Vec<DrawUniform>>);

/// A draw's texture-coordinate frames, one a layer (`shader.wgsl`'s `Draw.uv`, `uv_scale`).
type UvFrames = (
    [[f32; 4]; MAX_IMAGERY_LAYERS],
    [[f32; 4]; MAX_IMAGERY_LAYERS],
);

/// A layer's texture-coordinate frame for a mesh centred at `center_local_m` (local NED), and
/// its scales (used by the exact lookup only): exact for a layer on the origin's lattice, its
/// coarse whole's scaled and shifted for a window, else the texture's own frame.
fn layer_uv_frame(layer: &ShaderLayer, center_local_m: &Vector3<f64>) -> ([f32; 4], [f32; 4]) {
    if let Some(texel_m) = layer.exact_texel_m {
        return exact_uv_frame(layer, texel_m, center_local_m);
    }
    if let Some(scale_shift) = layer.from_next {
        return (scale_shift, [0.0; 4]);
    }
    let (north_m, west_m, width_m, height_m) = layer.frame;
    (
        [
            ((center_local_m.y - west_m) / width_m) as f32,
            ((north_m - center_local_m.x) / height_m) as f32,
            (1.0 / width_m) as f32,
            (1.0 / height_m) as f32,
        ],
        [0.0; 4],
    )
}

/// An exactly looked-up layer's frame for a mesh centred at `center_local_m` (local NED):
/// the centre's offset from the integer texel below it (quantized to 1/65,536 texel, so that
/// textures of one lattice give it the same bits), that texel, and the scales from metres to
/// texels and from texels to the texture's coordinates.
fn exact_uv_frame(
    layer: &ShaderLayer,
    texel_m: f64,
    center_local_m: &Vector3<f64>,
) -> ([f32; 4], [f32; 4]) {
    let (north_m, west_m, width_m, height_m) = layer.frame;
    let split = |texels: f64| {
        let quantized = (texels * 65_536.0).round() / 65_536.0;
        let whole = quantized.floor();
        (quantized - whole, whole)
    };
    let (fu, iu) = split((center_local_m.y - west_m) / texel_m);
    let (fv, iv) = split((north_m - center_local_m.x) / texel_m);
    (
        [fu as f32, fv as f32, iu as f32, iv as f32],
        [
            (1.0 / texel_m) as f32,
            (texel_m / width_m) as f32,
            (texel_m / height_m) as f32,
            0.0,
        ],
    )
}

/// The clip-space projection of camera-frame points (module docs): ideal pinhole, half-pixel
/// shift to framebuffer centres, y flipped to NDC, reversed-Z with an infinite far plane.
pub fn clip_from_camera(camera: &Camera, near_m: f64) -> DMat4 {
    let [w, h] = [camera.size[0] as f64, camera.size[1] as f64];
    DMat4::from_cols(
        DVec4::new(2.0 * camera.fu / w, 0.0, 0.0, 0.0),
        DVec4::new(0.0, -2.0 * camera.fv / h, 0.0, 0.0),
        DVec4::new(
            2.0 * (camera.cu + 0.5) / w - 1.0,
            1.0 - 2.0 * (camera.cv + 0.5) / h,
            0.0,
            1.0,
        ),
        DVec4::new(0.0, 0.0, near_m, 0.0),
    )
}

/// A local-frame point of the estimators' nalgebra as glam's.
fn dvec3(v: &Vector3<f64>) -> DVec3 {
    DVec3::new(v.x, v.y, v.z)
}

fn uniform_buffer(
    device: &wgpu::Device,
    layout: &wgpu::BindGroupLayout,
    slots: usize,
) -> (wgpu::Buffer, wgpu::BindGroup) {
    let buffer = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("draws"),
        size: slots.max(1) as u64 * SLOT_BYTES,
        usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let group = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("draws"),
        layout,
        entries: &[wgpu::BindGroupEntry {
            binding: 0,
            resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                buffer: &buffer,
                offset: 0,
                size: wgpu::BufferSize::new(std::mem::size_of::<DrawUniform>() as u64),
            }),
        }],
    });
    (buffer, group)
}

fn make_targets(device: &wgpu::Device, width: u32, height: u32, layers: u32) -> Targets {
    let texture = |format, usage| {
        device.create_texture(&wgpu::TextureDescriptor {
            label: Some("view"),
            size: wgpu::Extent3d {
                width,
                height,
                depth_or_array_layers: layers,
            },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format,
            usage,
            view_formats: &[],
        })
    };
    let color = wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC;
    let layout = ReadbackLayout::new(width, height);
    Targets {
        layers,
        gray: texture(GRAY_FORMAT, color),
        z: texture(Z_FORMAT, color),
        label: texture(LABEL_FORMAT, color),
        depth: texture(DEPTH_FORMAT, wgpu::TextureUsages::RENDER_ATTACHMENT),
        readback: device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: layout.per_layer * layers as u64,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        }),
    }
}

/// Where each layer's gray, z and label rows sit in the readback buffer (rows padded to 256 bytes).
struct ReadbackLayout {
    width: u32,
    height: u32,
    gray_row: u32,
    word_row: u32,
    per_layer: u64,
}

impl ReadbackLayout {
    fn new(width: u32, height: u32) -> Self {
        let (gray_row, word_row) = (padded_row_bytes(width), padded_row_bytes(width * 4));
        let per_layer = (gray_row as u64 + 2 * word_row as u64) * height as u64;
        Self {
            width,
            height,
            gray_row,
            word_row,
            per_layer,
        }
    }
    fn gray_offset(&self, layer: u32) -> u64 {
        self.per_layer * layer as u64
    }
    fn z_offset(&self, layer: u32) -> u64 {
        self.gray_offset(layer) + self.gray_row as u64 * self.height as u64
    }
    fn label_offset(&self, layer: u32) -> u64 {
        self.z_offset(layer) + self.word_row as u64 * self.height as u64
    }
    fn unpack(&self, bytes: &[u8], layer: u32, pose: ViewPose, camera: &Camera) -> View {
        let (w, h) = (self.width as usize, self.height as usize);
        // Each row's texels, without the row's padding.
        let rows = |offset: u64, row: u32, texel: usize| {
            (0..h).map(move |r| {
                let start = offset as usize + r * row as usize;
                &bytes[start..start + w * texel]
            })
        };
        let mut gray = Vec::with_capacity(w * h);
        for row in rows(self.gray_offset(layer), self.gray_row, 1) {
            gray.extend_from_slice(row);
        }
        let words = |offset| {
            rows(offset, self.word_row, 4)
                .flat_map(|row| row.chunks_exact(4))
                .map(|c| [c[0], c[1], c[2], c[3]])
        };
        let label: Vec<u32> = words(self.label_offset(layer))
            .map(u32::from_le_bytes)
            .collect();
        let depth_m = words(self.z_offset(layer))
            .zip(&label)
            .map(|(z, l)| {
                if *l == 0 {
                    f32::NAN
                } else {
                    f32::from_le_bytes(z)
                }
            })
            .collect();
        View::new(pose, *camera, gray, depth_m, label)
    }
}

/// A textured object's uv buffer and its texture (with a box-filtered mip chain made here)
/// in a bind group.
fn upload_object_texture(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    layout: &wgpu::BindGroupLayout,
    texture: &vanspr_world::ObjectTexture,
    vertices: usize,
    max_side: u32,
) -> Result<(wgpu::Buffer, wgpu::BindGroup), RenderError> {
    let (w, h) = (texture.width as u32, texture.height as u32);
    if texture.uv.len() != vertices || texture.gray.len() != texture.width * texture.height {
        return Err(RenderError::Size(format!(
            "an object texture of {w}x{h} with {} texture coordinates for {vertices} vertices",
            texture.uv.len()
        )));
    }
    // The package's own 2 x 2 box filter (its coverage is unused here).
    let mut levels = vec![vanspr_world::imagery::Raster {
        width: texture.width,
        height: texture.height,
        gray: texture.gray.clone(),
        coverage: vec![255; texture.gray.len()],
    }];
    while let Some(last) = levels.last().filter(|l| l.width > 1 || l.height > 1) {
        let next = vanspr_world::imagery::downsample(last);
        levels.push(next);
    }
    if w > max_side || h > max_side {
        return Err(RenderError::Size(format!(
            "an object texture of {w}x{h} texels; this adapter takes at most {max_side} a side"
        )));
    }
    let mips: Vec<(u32, u32, &[u8])> = levels
        .iter()
        .map(|l| (l.width as u32, l.height as u32, l.gray.as_slice()))
        .collect();
    let view = mip_texture(device, queue, "object texture", &mips);
    let uv = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some("object uv"),
        contents: bytemuck::cast_slice(&texture.uv),
        usage: wgpu::BufferUsages::VERTEX,
    });
    let group = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("object texture"),
        layout,
        entries: &[wgpu::BindGroupEntry {
            binding: 0,
            resource: wgpu::BindingResource::TextureView(&view),
        }],
    });
    Ok((uv, group))
}

/// The shader for imagery layers, `windows` saying which are windows: a binding and a lookup
/// for each, written into `shader.wgsl` at its two marked lines. One sample gives a layer's
/// luma (r) and coverage (g): Mesa's software rasterizer pays per sample, and two R8 samples a
/// layer cost measurably more than one RG8 sample. A window's coordinates are its coarse
/// whole's, the next layer's (looked up before it), scaled and shifted (`imagery_gpu.rs`).
fn shader_source(shader_layers: &[ShaderLayer]) -> String {
    let layers = shader_layers.len().min(MAX_IMAGERY_LAYERS);
    let bindings: String = (0..layers)
        .map(|k| format!("@group(1) @binding({k}) var layer{k}: texture_2d<f32>;\n"))
        .collect();
    let lookups: String = (0..layers)
        .rev()
        .map(|k| {
            let layer = &shader_layers[k];
            let uv = if layer.exact_texel_m.is_some() {
                format!("exact_uv({k}u, in.mesh_m)")
            } else if layer.from_next.is_some() && k + 1 < layers {
                format!("uv{} * draw.uv[{k}].xy - draw.uv[{k}].zw", k + 1)
            } else {
                format!("layer_uv({k}u, in.mesh_m)")
            };
            format!(
                "        let uv{k} = {uv};\n        let texel{k} = textureSample(layer{k}, trilinear, uv{k});\n        if (shows({k}u, uv{k}, texel{k}.g)) {{ luma = texel{k}.r; inside = true; }}\n"
            )
        })
        .collect();
    include_str!("shader.wgsl")
        .replace("//@IMAGERY_BINDINGS\n", &bindings)
        .replace(
            "    //@IMAGERY_LOOKUPS\n",
            &format!("    if (draw.appearance.y > 0.5) {{\n{lookups}    }}\n"),
        )
}

/// The imagery bind group: the shader layers' textures at bindings 0.., the trilinear sampler
/// at binding 8.
fn imagery_bind_group(
    device: &wgpu::Device,
    layout: &wgpu::BindGroupLayout,
    views: &[wgpu::TextureView],
) -> wgpu::BindGroup {
    let sampler = device.create_sampler(&wgpu::SamplerDescriptor {
        label: Some("trilinear"),
        mag_filter: wgpu::FilterMode::Linear,
        min_filter: wgpu::FilterMode::Linear,
        mipmap_filter: wgpu::MipmapFilterMode::Linear,
        ..Default::default()
    });
    let mut entries: Vec<wgpu::BindGroupEntry> = views
        .iter()
        .enumerate()
        .map(|(binding, view)| wgpu::BindGroupEntry {
            binding: binding as u32,
            resource: wgpu::BindingResource::TextureView(view),
        })
        .collect();
    entries.push(wgpu::BindGroupEntry {
        binding: 2 * MAX_IMAGERY_LAYERS as u32,
        resource: wgpu::BindingResource::Sampler(&sampler),
    });
    device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("imagery"),
        layout,
        entries: &entries,
    })
}

/// An R8 texture whose mips are `levels` (width, height, texels), finest first.
fn mip_texture(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    label: &str,
    levels: &[(u32, u32, &[u8])],
) -> wgpu::TextureView {
    let texture = device.create_texture(&wgpu::TextureDescriptor {
        label: Some(label),
        size: wgpu::Extent3d {
            width: levels[0].0,
            height: levels[0].1,
            depth_or_array_layers: 1,
        },
        mip_level_count: levels.len() as u32,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format: wgpu::TextureFormat::R8Unorm,
        usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
        view_formats: &[],
    });
    for (k, (w, h, texels)) in levels.iter().enumerate() {
        queue.write_texture(
            wgpu::TexelCopyTextureInfo {
                texture: &texture,
                mip_level: k as u32,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            texels,
            wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(*w),
                rows_per_image: Some(*h),
            },
            wgpu::Extent3d {
                width: *w,
                height: *h,
                depth_or_array_layers: 1,
            },
        );
    }
    texture.create_view(&Default::default())
}
