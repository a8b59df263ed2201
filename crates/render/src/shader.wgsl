// One draw: a terrain tile or an object, its vertices f32 offsets from an f64 centre that the
// CPU has already made camera-relative (so precision holds far from the origin).
struct Draw {
    clip_from_mesh: mat4x4<f32>,
    // Row 2 of [R | t]: camera-frame z of a mesh point, metres.
    cam_z_from_mesh: vec4<f32>,
    // Imagery texture coordinates: u = x + east * z, v = y - north * w (mesh offsets).
    uv: vec4<f32>,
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
@group(1) @binding(0) var luma_texture: texture_2d<f32>;
@group(1) @binding(1) var coverage_texture: texture_2d<f32>;
@group(1) @binding(2) var trilinear: sampler;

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

@fragment
fn fs_main(in: VertexOut) -> FragmentOut {
    let uv = draw.uv.xy + vec2<f32>(in.mesh_m.y * draw.uv.z, -in.mesh_m.x * draw.uv.w);
    // Sampled unconditionally: derivatives must be taken in uniform control flow.
    let luma = textureSample(luma_texture, trilinear, uv).r;
    let covered = textureSample(coverage_texture, trilinear, uv).r;
    var normal = normalize(cross(dpdx(in.mesh_m), dpdy(in.mesh_m)));
    if (dot(normal, draw.eye.xyz - in.mesh_m) < 0.0) {
        normal = -normal;
    }
    var out: FragmentOut;
    out.z_cam_m = vec4<f32>(in.z_cam_m, 0.0, 0.0, 0.0);
    if (draw.appearance.y > 0.5) {
        let inside = all(uv >= vec2<f32>(0.0)) && all(uv <= vec2<f32>(1.0)) && covered > 0.5;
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
