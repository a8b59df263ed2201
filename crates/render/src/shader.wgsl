// One draw: a terrain tile or an object, its vertices f32 offsets from an f64 centre that the
// CPU has already made camera-relative (so precision holds far from the origin).
struct Draw {
    clip_from_mesh: mat4x4<f32>,
    // Row 2 of [R | t]: camera-frame z of a mesh point, metres.
    cam_z_from_mesh: vec4<f32>,
    // Each imagery layer's texture coordinates, finest layer first:
    // u = x + east * z, v = y - north * w (mesh offsets); outside [0, 1] where it has none.
    uv: array<vec4<f32>, 4>,
    // x: object gray 0..1; y: 1 for textured terrain, 0 for an object; z: 1 to shade
    // terrain toward the sun (the simulator's truth frames), w: flat ground's shade.
    appearance: vec4<f32>,
    // Toward the sun, local frame.
    sun: vec4<f32>,
    label: vec4<u32>,
    // The eye in mesh coordinates (to turn normals toward it).
    eye: vec4<f32>,
};

@group(0) @binding(0) var<uniform> draw: Draw;
// Layer k's luma and coverage tiles (renderer.rs binds MAX_IMAGERY_LAYERS = 4 pairs of
// texture arrays, an array layer per tile, row-major over the layer's grid).
@group(1) @binding(0) var luma0: texture_2d_array<f32>;
@group(1) @binding(1) var coverage0: texture_2d_array<f32>;
@group(1) @binding(2) var luma1: texture_2d_array<f32>;
@group(1) @binding(3) var coverage1: texture_2d_array<f32>;
@group(1) @binding(4) var luma2: texture_2d_array<f32>;
@group(1) @binding(5) var coverage2: texture_2d_array<f32>;
@group(1) @binding(6) var luma3: texture_2d_array<f32>;
@group(1) @binding(7) var coverage3: texture_2d_array<f32>;
@group(1) @binding(8) var trilinear: sampler;
// Each layer's tile columns (x) and rows (y).
struct TileGrids {
    grid: array<vec4<f32>, 4>,
};
@group(1) @binding(9) var<uniform> tile_grids: TileGrids;

struct VertexOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) mesh_m: vec3<f32>,
    @location(1) z_cam_m: f32,
};

@vertex
fn vs_main(@location(0) p: vec3<f32>) -> VertexOut {
    var out: VertexOut;
    out.clip = draw.clip_from_mesh * vec4<f32>(p, 1.0);
    out.mesh_m = p;
    out.z_cam_m = dot(draw.cam_z_from_mesh, vec4<f32>(p, 1.0));
    return out;
}

struct FragmentOut {
    @location(0) gray: vec4<f32>,
    @location(1) z_cam_m: vec4<f32>,
    @location(2) label: vec4<u32>,
};

fn layer_uv(k: u32, mesh_m: vec3<f32>) -> vec2<f32> {
    let f = draw.uv[k];
    return f.xy + vec2<f32>(mesh_m.y * f.z, -mesh_m.x * f.w);
}

fn shows(uv: vec2<f32>, covered: f32) -> bool {
    return all(uv >= vec2<f32>(0.0)) && all(uv <= vec2<f32>(1.0)) && covered > 0.5;
}

// A layer's texel at `uv` (0-1 across its whole tile grid): the tile it falls in, sampled at
// the gradients of the grid's coordinates, so the mip level does not jump at tile borders.
fn sample_tiles(tiles: texture_2d_array<f32>, uv: vec2<f32>, grid: vec2<f32>, ddx: vec2<f32>, ddy: vec2<f32>) -> f32 {
    let g = uv * grid;
    let cell = clamp(floor(g), vec2<f32>(0.0), max(grid - 1.0, vec2<f32>(0.0)));
    let index = i32(cell.y * grid.x + cell.x);
    return textureSampleGrad(tiles, trilinear, g - cell, index, ddx, ddy).r;
}

@fragment
fn fs_main(in: VertexOut) -> FragmentOut {
    let uv0 = layer_uv(0u, in.mesh_m);
    let uv1 = layer_uv(1u, in.mesh_m);
    let uv2 = layer_uv(2u, in.mesh_m);
    let uv3 = layer_uv(3u, in.mesh_m);
    let g0 = tile_grids.grid[0].xy;
    let g1 = tile_grids.grid[1].xy;
    let g2 = tile_grids.grid[2].xy;
    let g3 = tile_grids.grid[3].xy;
    // Derivatives are taken here, in uniform control flow, for every layer.
    let dx0 = dpdx(uv0 * g0);
    let dy0 = dpdy(uv0 * g0);
    let dx1 = dpdx(uv1 * g1);
    let dy1 = dpdy(uv1 * g1);
    let dx2 = dpdx(uv2 * g2);
    let dy2 = dpdy(uv2 * g2);
    let dx3 = dpdx(uv3 * g3);
    let dy3 = dpdy(uv3 * g3);
    var normal = normalize(cross(dpdx(in.mesh_m), dpdy(in.mesh_m)));
    if (dot(normal, draw.eye.xyz - in.mesh_m) < 0.0) {
        normal = -normal;
    }
    // The finest layer that covers the point shows; coarser layers fill around it. Explicit
    // gradients let the lookups stop at the first covering layer: a covered point samples
    // one layer's coverage and luma, as an untextured object samples none.
    var luma = 0.0;
    var inside = false;
    if (draw.appearance.y > 0.5) {
        if (g0.x > 0.0 && shows(uv0, sample_tiles(coverage0, uv0, g0, dx0, dy0))) {
            luma = sample_tiles(luma0, uv0, g0, dx0, dy0);
            inside = true;
        } else if (g1.x > 0.0 && shows(uv1, sample_tiles(coverage1, uv1, g1, dx1, dy1))) {
            luma = sample_tiles(luma1, uv1, g1, dx1, dy1);
            inside = true;
        } else if (g2.x > 0.0 && shows(uv2, sample_tiles(coverage2, uv2, g2, dx2, dy2))) {
            luma = sample_tiles(luma2, uv2, g2, dx2, dy2);
            inside = true;
        } else if (g3.x > 0.0 && shows(uv3, sample_tiles(coverage3, uv3, g3, dx3, dy3))) {
            luma = sample_tiles(luma3, uv3, g3, dx3, dy3);
            inside = true;
        }
    }
    var out: FragmentOut;
    out.z_cam_m = vec4<f32>(in.z_cam_m, 0.0, 0.0, 0.0);
    if (draw.appearance.y > 0.5) {
        var shade = 1.0;
        if (draw.appearance.z > 0.5) {
            shade = (0.45 + 0.55 * max(dot(normal, draw.sun.xyz), 0.0)) / draw.appearance.w;
        }
        out.gray = vec4<f32>(select(0.0, min(luma * shade, 1.0), inside), 0.0, 0.0, 1.0);
        out.label = vec4<u32>(select(2u, 1u, inside), 0u, 0u, 0u);
    } else {
        let lambert = max(dot(normal, draw.sun.xyz), 0.0);
        out.gray = vec4<f32>(draw.appearance.x * (0.55 + 0.45 * lambert), 0.0, 0.0, 1.0);
        out.label = draw.label;
    }
    return out;
}

// A textured object: its photo texture (group 2) instead of a constant gray, lit alike.
@group(2) @binding(0) var object_texture: texture_2d<f32>;

struct TexturedOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) mesh_m: vec3<f32>,
    @location(1) z_cam_m: f32,
    @location(2) uv: vec2<f32>,
};

@vertex
fn vs_textured(@location(0) p: vec3<f32>, @location(1) uv: vec2<f32>) -> TexturedOut {
    var out: TexturedOut;
    out.clip = draw.clip_from_mesh * vec4<f32>(p, 1.0);
    out.mesh_m = p;
    out.z_cam_m = dot(draw.cam_z_from_mesh, vec4<f32>(p, 1.0));
    out.uv = uv;
    return out;
}

@fragment
fn fs_textured(in: TexturedOut) -> FragmentOut {
    let texel = textureSample(object_texture, trilinear, in.uv).r;
    var normal = normalize(cross(dpdx(in.mesh_m), dpdy(in.mesh_m)));
    if (dot(normal, draw.eye.xyz - in.mesh_m) < 0.0) {
        normal = -normal;
    }
    let lambert = max(dot(normal, draw.sun.xyz), 0.0);
    var out: FragmentOut;
    out.z_cam_m = vec4<f32>(in.z_cam_m, 0.0, 0.0, 0.0);
    out.gray = vec4<f32>(texel * (0.55 + 0.45 * lambert), 0.0, 0.0, 1.0);
    out.label = draw.label;
    return out;
}
