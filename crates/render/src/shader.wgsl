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
    // Each imagery layer shows only where u is in [inset_u[k], 1 - inset_u[k]] and v likewise:
    // 0 for a layer held whole, a window's margin for a window (renderer's imagery_gpu.rs).
    inset_u: vec4<f32>,
    inset_v: vec4<f32>,
    // For a layer looked up exactly (`exact_uv`): metres to texels, and texels to its
    // texture's coordinates across and down.
    uv_scale: array<vec4<f32>, 4>,
};

@group(0) @binding(0) var<uniform> draw: Draw;
// Layer k's luma and coverage (its tiles packed into one texture) at bindings 2k and 2k + 1:
// renderer.rs writes one pair for each layer the world has in place of this line.
//@IMAGERY_BINDINGS
@group(1) @binding(8) var trilinear: sampler;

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

// Layer k's coordinates exact in f32, for a layer on the origin's lattice (imagery_gpu.rs):
// draw.uv[k] is the draw centre's offset from an integer texel (xy) and that texel (zw); the
// fragment's offset, quantized to 1/256 texel, added to it is exact below 65,536 texels, and
// a power-of-two texture's scale keeps it exact, whatever the texture's place and size.
fn exact_uv(k: u32, mesh_m: vec3<f32>) -> vec2<f32> {
    let f = draw.uv[k];
    let s = draw.uv_scale[k];
    let texels = f.xy + vec2<f32>(mesh_m.y, -mesh_m.x) * s.x;
    return (f.zw + floor(texels * 256.0 + 0.5) / 256.0) * s.yz;
}

fn shows(k: u32, uv: vec2<f32>, covered: f32) -> bool {
    let inset = vec2<f32>(draw.inset_u[k], draw.inset_v[k]);
    return all(uv >= inset) && all(uv <= vec2<f32>(1.0) - inset) && covered > 0.5;
}

@fragment
fn fs_main(in: VertexOut) -> FragmentOut {
    var normal = normalize(cross(dpdx(in.mesh_m), dpdy(in.mesh_m)));
    if (dot(normal, draw.eye.xyz - in.mesh_m) < 0.0) {
        normal = -normal;
    }
    // The finest layer that covers the point shows; coarser layers fill around it.
    // renderer.rs writes the lookups of the world's layers, coarsest first, in place of the
    // line below: each samples its luma and coverage unconditionally (a branch around them
    // halves the speed of Mesa's software rasterizer, measured) and takes the luma where
    // covered, so the finest covering layer is the last to write.
    var luma = 0.0;
    var inside = false;
    //@IMAGERY_LOOKUPS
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
