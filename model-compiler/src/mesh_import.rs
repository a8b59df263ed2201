//! Measured object meshes from OBJ (tobj) and glTF 2.0 (`.gltf`/`.glb`, the gltf crate) into
//! the object frame (x forward along the heading, y right, z down, metres, origin at the
//! base point the manifest places).
//!
//! Both files are taken in glTF's convention: metres, +Y up, +Z forward, -X right (OBJ
//! states none; this is what Blender and most tools export). So object x = Z, y = -X,
//! z = -Y, a proper rotation: winding and handedness are kept. A glTF scene's node
//! transforms are applied. Triangles that face inward overall (negative signed volume) are
//! turned around, since the package promises counter-clockwise seen from outside.

use std::path::Path;

use crate::BuildError;

use nalgebra::{Matrix4, Point3};

use crate::objects::signed_volume;

/// A mesh: object-frame vertices (metres) and triangles.
pub type ObjectMesh = (Vec<[f64; 3]>, Vec<[u32; 3]>);

/// A measured mesh as read: the mesh, and its texture coordinates when every vertex has one
/// (u right, v down from the image's top-left, as glTF states them; OBJ's v, up from the
/// bottom, is turned over).
pub struct ImportedMesh {
    /// Vertices and triangles in the object frame.
    pub mesh: ObjectMesh,
    /// One (u, v) per vertex.
    pub uv: Option<Vec<[f32; 2]>>,
}

/// Positions in the file's frame, triangles, texture coordinates.
type FileMesh = (Vec<[f64; 3]>, Vec<[u32; 3]>, Option<Vec<[f32; 2]>>);

/// Read the mesh at `path` (`.obj`, `.gltf` or `.glb`) into the object frame, or say what is
/// wrong with it, naming the file.
pub fn import_mesh(path: &Path) -> Result<ImportedMesh, BuildError> {
    let bytes = vanspr_files::read_regular(path).map_err(BuildError::read(path))?;
    import_mesh_bytes(path, &bytes)
}

/// [`import_mesh`] on the bytes of the file at `path`, already read (a glTF's external
/// buffers are still looked for beside `path`).
pub fn import_mesh_bytes(path: &Path, bytes: &[u8]) -> Result<ImportedMesh, BuildError> {
    let named = |m: String| BuildError::source(path, m);
    let extension = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    let (gltf_vertices, triangles, uv) = match extension.as_deref() {
        Some("obj") => read_obj(bytes).map_err(named)?,
        Some("gltf") | Some("glb") => read_gltf(path, bytes).map_err(named)?,
        _ => return Err(named("a mesh must be .obj, .gltf or .glb".into())),
    };
    if triangles.is_empty() {
        return Err(named("no triangles".into()));
    }
    if let Some(bad) = triangles
        .iter()
        .flatten()
        .find(|i| **i as usize >= gltf_vertices.len())
    {
        return Err(named(format!(
            "triangle index {bad} beyond {} vertices",
            gltf_vertices.len()
        )));
    }
    if gltf_vertices.iter().flatten().any(|x| !x.is_finite()) {
        return Err(named("a vertex is not finite".into()));
    }
    let vertices: Vec<[f64; 3]> = gltf_vertices
        .iter()
        .map(|[x, y, z]| [*z, -*x, -*y])
        .collect();
    let extent = (0..3).map(|k| {
        let (lo, hi) = vertices
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                (lo.min(v[k]), hi.max(v[k]))
            });
        hi - lo
    });
    if extent.clone().any(|e| e < 0.01) {
        return Err(named(format!(
            "the mesh spans {:?} m: under 1 cm on an axis is degenerate (metres expected)",
            extent.collect::<Vec<_>>()
        )));
    }
    let triangles = if signed_volume(&vertices, &triangles) < 0.0 {
        triangles.iter().map(|[a, b, c]| [*a, *c, *b]).collect()
    } else {
        triangles
    };
    if uv
        .as_ref()
        .is_some_and(|uv| uv.iter().flatten().any(|x| !x.is_finite()))
    {
        return Err(named("a texture coordinate is not finite".into()));
    }
    Ok(ImportedMesh {
        mesh: (vertices, triangles),
        uv,
    })
}

fn read_obj(bytes: &[u8]) -> Result<FileMesh, String> {
    let options = tobj::LoadOptions {
        triangulate: true,
        single_index: true,
        ..Default::default()
    };
    // Materials are not used (a texture comes from the manifest's photo), so a `mtllib` line
    // opens nothing: a mesh brings in no file it was not named with.
    let (models, _) = tobj::load_obj_buf(&mut &bytes[..], &options, |_| {
        Err(tobj::LoadError::OpenFileFailed)
    })
    .map_err(|e| format!("not a readable OBJ: {e}"))?;
    let mut vertices = Vec::new();
    let mut triangles = Vec::new();
    let mut uv = Some(Vec::new());
    for model in models {
        let first = vertices.len() as u32;
        let n = model.mesh.positions.len() / 3;
        uv = match (uv, model.mesh.texcoords.len() == 2 * n) {
            (Some(mut all), true) => {
                all.extend(
                    model
                        .mesh
                        .texcoords
                        .chunks_exact(2)
                        .map(|t| [t[0], 1.0 - t[1]]),
                );
                Some(all)
            }
            _ => None,
        };
        vertices.extend(
            model
                .mesh
                .positions
                .chunks_exact(3)
                .map(|p| [p[0] as f64, p[1] as f64, p[2] as f64]),
        );
        triangles.extend(
            model
                .mesh
                .indices
                .chunks_exact(3)
                .map(|t| [first + t[0], first + t[1], first + t[2]]),
        );
    }
    let uv = uv.filter(|uv| !uv.is_empty());
    Ok((vertices, triangles, uv))
}

fn read_gltf(path: &Path, bytes: &[u8]) -> Result<FileMesh, String> {
    check_primitive_references(bytes)?;
    let gltf::Gltf { document, blob } =
        gltf::Gltf::from_slice(bytes).map_err(|e| format!("not a readable glTF: {e}"))?;
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    for buffer in document.buffers() {
        if let gltf::buffer::Source::Uri(uri) = buffer.source() {
            contained_buffer(dir, uri).map_err(|why| {
                format!("buffer {} ({}): {why}", buffer.index(), vanspr_files::report::quoted(uri))
            })?;
        }
    }
    // Images are not read: a texture comes from the manifest's photo.
    let buffers = gltf::import_buffers(&document, Some(dir), blob)
        .map_err(|e| format!("not a readable glTF: {e}"))?;
    let scene = document
        .default_scene()
        .or_else(|| document.scenes().next())
        .ok_or("no scene")?;
    let mut mesh = (Vec::new(), Vec::new(), Some(Vec::new()));
    for node in scene.nodes() {
        gather(&node, Matrix4::identity(), &buffers, &mut mesh)?;
    }
    Ok(mesh)
}

/// Every accessor a mesh primitive names exists: the gltf crate's own validation indexes the
/// POSITION accessor before it checks the index, and panics on one that is not there.
fn check_primitive_references(bytes: &[u8]) -> Result<(), String> {
    // A GLB holds its JSON in its first chunk, after a 12-byte header and the chunk's 8.
    let json = match bytes.get(..4) {
        Some(b"glTF") => {
            let word = |at: usize| {
                bytes
                    .get(at..at + 4)
                    .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize)
                    .ok_or("a GLB shorter than its header")
            };
            // The gltf crate subtracts the header's size from the stated length unchecked.
            let stated = word(8)?;
            if !(20..=bytes.len()).contains(&stated) {
                return Err(format!(
                    "a GLB whose header states {stated} bytes, of the {} it has (at least 20)",
                    bytes.len()
                ));
            }
            let length = word(12)?;
            bytes
                .get(20..20usize.saturating_add(length))
                .ok_or("a GLB whose JSON chunk runs past its end")?
        }
        _ => bytes,
    };
    // Read as the gltf crate reads it, which skips keys it ignores unchecked (not UTF-8
    // there still parses); not JSON at all, its parser says what is wrong.
    let Ok(root) = serde_json::from_str::<serde_json::Value>(&String::from_utf8_lossy(json))
    else {
        return Ok(());
    };
    let accessors = root["accessors"].as_array().map_or(0, Vec::len);
    let meshes = root["meshes"].as_array().map(Vec::as_slice).unwrap_or_default();
    for (m, mesh) in meshes.iter().enumerate() {
        let primitives = mesh["primitives"].as_array().map(Vec::as_slice).unwrap_or_default();
        for (p, primitive) in primitives.iter().enumerate() {
            let attributes = primitive["attributes"].as_object().into_iter().flat_map(|a| a.values());
            let targets = primitive["targets"]
                .as_array()
                .into_iter()
                .flatten()
                .filter_map(|t| t.as_object())
                .flat_map(|t| t.values());
            let named = attributes.chain(targets).chain(Some(&primitive["indices"]));
            if let Some(missing) = named
                .filter_map(serde_json::Value::as_u64)
                .find(|k| *k as usize >= accessors)
            {
                return Err(format!(
                    "mesh {m}, primitive {p}: accessor {missing} does not exist ({accessors} accessors)"
                ));
            }
        }
    }
    Ok(())
}

/// A primitive's accessors are of the types the glTF specification allows for what they
/// hold (positions: three floats; indices: one unsigned integer; texture coordinates: two
/// floats or normalized unsigned integers), dense, and lie inside their buffer views: the
/// gltf crate's reader takes these on trust and panics or misreads where they do not hold.
fn check_accessors(primitive: &gltf::Primitive) -> Result<(), String> {
    use gltf::accessor::{DataType, Dimensions};
    let position = primitive
        .get(&gltf::Semantic::Positions)
        .ok_or("a primitive without positions")?;
    let mut checked = vec![(position, "POSITION", Dimensions::Vec3, &[DataType::F32][..])];
    if let Some(indices) = primitive.indices() {
        let unsigned = &[DataType::U8, DataType::U16, DataType::U32][..];
        checked.push((indices, "indices", Dimensions::Scalar, unsigned));
    }
    if let Some(uv) = primitive.get(&gltf::Semantic::TexCoords(0)) {
        let kinds = &[DataType::F32, DataType::U8, DataType::U16][..];
        checked.push((uv, "TEXCOORD_0", Dimensions::Vec2, kinds));
    }
    for (accessor, what, dimensions, data_types) in checked {
        if accessor.dimensions() != dimensions || !data_types.contains(&accessor.data_type()) {
            return Err(format!(
                "accessor {} ({what}) holds {:?} of {:?}, not {dimensions:?} of {data_types:?}",
                accessor.index(),
                accessor.dimensions(),
                accessor.data_type()
            ));
        }
        if accessor.sparse().is_some() {
            return Err(format!(
                "accessor {} ({what}) is sparse; measured meshes are dense",
                accessor.index()
            ));
        }
        let view = accessor
            .view()
            .ok_or_else(|| format!("accessor {} ({what}) has no buffer view", accessor.index()))?;
        let stride = view.stride().unwrap_or(accessor.size());
        let needed = accessor
            .count()
            .checked_sub(1)
            .and_then(|n| n.checked_mul(stride))
            .and_then(|n| n.checked_add(accessor.offset()))
            .and_then(|n| n.checked_add(accessor.size()))
            .unwrap_or(0);
        if stride < accessor.size() || needed > view.length() {
            return Err(format!(
                "accessor {} ({what}): {} items of {} bytes, stride {stride}, from byte {}, do not fit buffer view {} of {} bytes",
                accessor.index(),
                accessor.count(),
                accessor.size(),
                accessor.offset(),
                view.index(),
                view.length()
            ));
        }
    }
    Ok(())
}

/// A buffer's `uri` that [`gltf::import_buffers`] may read: embedded (`data:`), or a relative
/// path to a regular file inside the glTF's folder, no link leading out of it. A glTF from
/// elsewhere cannot make a build read, and embed in a package, a file it was not given with.
fn contained_buffer(dir: &Path, uri: &str) -> Result<(), String> {
    if uri.starts_with("data:") {
        return Ok(());
    }
    if uri.contains(':') {
        return Err("not a file beside the glTF: a buffer is embedded (data: or .glb) or a relative path inside the glTF's folder".into());
    }
    let relative = percent_decoded(uri).ok_or("a malformed %-escape in the path")?;
    let relative = Path::new(&relative);
    if !relative
        .components()
        .all(|c| matches!(c, std::path::Component::Normal(_)))
    {
        return Err("the path leaves the glTF's folder (absolute, or through ..): a buffer lies inside it".into());
    }
    let file = dir.join(relative);
    vanspr_files::require_regular(&file).map_err(|e| format!("{}: {e}", file.display()))?;
    let inside = match (file.canonicalize(), dir.canonicalize()) {
        (Ok(file), Ok(dir)) => file.starts_with(dir),
        _ => false,
    };
    if !inside {
        return Err(format!(
            "{} is a link out of the glTF's folder: a buffer lies inside it",
            file.display()
        ));
    }
    Ok(())
}

/// `text` with its %-escapes decoded, or None where one is malformed or the result is not
/// UTF-8.
fn percent_decoded(text: &str) -> Option<String> {
    let bytes = text.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut k = 0;
    while k < bytes.len() {
        if bytes[k] == b'%' {
            let hex = std::str::from_utf8(bytes.get(k + 1..k + 3)?).ok()?;
            out.push(u8::from_str_radix(hex, 16).ok()?);
            k += 3;
        } else {
            out.push(bytes[k]);
            k += 1;
        }
    }
    String::from_utf8(out).ok()
}

/// A node's triangles, and its children's, with the transform from the scene root applied.
fn gather(
    node: &gltf::Node,
    parent: Matrix4<f64>,
    buffers: &[gltf::buffer::Data],
    out: &mut FileMesh,
) -> Result<(), String> {
    let local = Matrix4::from(node.transform().matrix()).cast::<f64>();
    let transform = parent * local;
    if let Some(mesh) = node.mesh() {
        for primitive in mesh.primitives() {
            if primitive.mode() != gltf::mesh::Mode::Triangles {
                return Err(format!(
                    "mesh {:?}: {:?} primitives; only triangles are objects",
                    mesh.name().unwrap_or(""),
                    primitive.mode()
                ));
            }
            check_accessors(&primitive)
                .map_err(|why| format!("mesh {:?}: {why}", mesh.name().unwrap_or("")))?;
            let reader = primitive.reader(|b| buffers.get(b.index()).map(|d| d.0.as_slice()));
            let positions: Vec<[f64; 3]> = reader
                .read_positions()
                .ok_or("a primitive without positions")?
                .map(|p| {
                    let q = transform.transform_point(&Point3::new(
                        p[0] as f64,
                        p[1] as f64,
                        p[2] as f64,
                    ));
                    [q.x, q.y, q.z]
                })
                .collect();
            let first = out.0.len() as u32;
            let indices: Vec<u32> = match reader.read_indices() {
                Some(i) => i.into_u32().collect(),
                None => (0..positions.len() as u32).collect(),
            };
            out.1.extend(
                indices
                    .chunks_exact(3)
                    .map(|t| [first + t[0], first + t[1], first + t[2]]),
            );
            let coordinates: Option<Vec<[f32; 2]>> =
                reader.read_tex_coords(0).map(|t| t.into_f32().collect());
            out.2 = match (out.2.take(), coordinates) {
                (Some(mut all), Some(these)) if these.len() == positions.len() => {
                    all.extend(these);
                    Some(all)
                }
                _ => None,
            };
            out.0.extend(positions);
        }
    }
    for child in node.children() {
        gather(&child, transform, buffers, out)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A box in glTF's frame: 2 m across (X), 3 m up (Y from 0), 1 m deep (Z), its base
    /// centred on the origin; triangles counter-clockwise seen from outside.
    fn box_gltf_frame() -> ObjectMesh {
        let v: Vec<[f64; 3]> = (0..8)
            .map(|i| {
                [
                    if i & 1 == 0 { -1.0 } else { 1.0 },
                    if i & 2 == 0 { 0.0 } else { 3.0 },
                    if i & 4 == 0 { -0.5 } else { 0.5 },
                ]
            })
            .collect();
        let quads = [
            [0, 2, 3, 1],
            [4, 5, 7, 6],
            [0, 1, 5, 4],
            [2, 6, 7, 3],
            [0, 4, 6, 2],
            [1, 3, 7, 5],
        ];
        let t = quads
            .iter()
            .flat_map(|[a, b, c, d]| [[*a, *b, *c], [*a, *c, *d]])
            .collect();
        (v, t)
    }

    fn obj_text((v, t): &ObjectMesh) -> String {
        let mut text = String::from("# a test box\n");
        for p in v {
            text += &format!("v {} {} {}\n", p[0], p[1], p[2]);
        }
        for f in t {
            text += &format!("f {} {} {}\n", f[0] + 1, f[1] + 1, f[2] + 1);
        }
        text
    }

    fn extents((v, _): &ObjectMesh) -> [(f64, f64); 3] {
        [0, 1, 2].map(|k| {
            v.iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                    (lo.min(p[k]), hi.max(p[k]))
                })
        })
    }

    /// In the object frame the box is 1 m forward (glTF Z), 2 m right (X), from the base up
    /// 3 m (z down to -3), of volume 6 m^3 facing out; the same box wound inside out reads
    /// the same after its triangles are turned.
    #[test]
    fn an_obj_box_lands_in_the_object_frame_facing_out() {
        let dir = tempfile::tempdir().expect("dir");
        let path = dir.path().join("box.obj");
        let gltf_box = box_gltf_frame();
        assert!(
            signed_volume(&gltf_box.0, &gltf_box.1) > 0.0,
            "the fixture faces out"
        );
        std::fs::write(&path, obj_text(&gltf_box)).expect("write");
        let mesh = import_mesh(&path).expect("reads").mesh;
        assert_eq!(extents(&mesh), [(-0.5, 0.5), (-1.0, 1.0), (-3.0, 0.0)]);
        assert!((signed_volume(&mesh.0, &mesh.1) - 6.0).abs() < 1e-9);

        let inside_out = (
            gltf_box.0.clone(),
            gltf_box.1.iter().map(|[a, b, c]| [*a, *c, *b]).collect(),
        );
        std::fs::write(&path, obj_text(&inside_out)).expect("write");
        let turned = import_mesh(&path).expect("reads").mesh;
        assert!((signed_volume(&turned.0, &turned.1) - 6.0).abs() < 1e-9);
    }

    /// The box's buffer (positions, then indices), and a glTF of it under a node that lifts
    /// it 1 m and a child node that doubles it, its buffer at `uri`.
    fn box_gltf(uri: &str) -> (Vec<u8>, String) {
        let (v, t) = box_gltf_frame();
        let mut bin: Vec<u8> = v
            .iter()
            .flatten()
            .flat_map(|x| (*x as f32).to_le_bytes())
            .collect();
        let index_offset = bin.len();
        bin.extend(t.iter().flatten().flat_map(|i| i.to_le_bytes()));
        let json = format!(
            r#"{{"asset":{{"version":"2.0"}},"scene":0,"scenes":[{{"nodes":[0]}}],
            "nodes":[{{"translation":[0,1,0],"children":[1]}},{{"scale":[2,2,2],"mesh":0}}],
            "meshes":[{{"primitives":[{{"attributes":{{"POSITION":0}},"indices":1}}]}}],
            "buffers":[{{"uri":{uri:?},"byteLength":{}}}],
            "bufferViews":[{{"buffer":0,"byteOffset":0,"byteLength":{index_offset}}},
                           {{"buffer":0,"byteOffset":{index_offset},"byteLength":{}}}],
            "accessors":[{{"bufferView":0,"componentType":5126,"count":8,"type":"VEC3","min":[-1,0,-0.5],"max":[1,3,0.5]}},
                         {{"bufferView":1,"componentType":5125,"count":36,"type":"SCALAR"}}]}}"#,
            bin.len(),
            bin.len() - index_offset
        );
        (bin, json)
    }

    /// The box as a glTF with an external buffer: the node transforms compose (base at 1 m
    /// up, top at 7 m).
    #[test]
    fn a_gltf_box_keeps_its_node_transforms() {
        let dir = tempfile::tempdir().expect("dir");
        let (bin, json) = box_gltf("box.bin");
        std::fs::write(dir.path().join("box.bin"), &bin).expect("bin");
        let path = dir.path().join("box.gltf");
        std::fs::write(&path, json).expect("gltf");
        let mesh = import_mesh(&path).expect("reads").mesh;
        assert_eq!(extents(&mesh), [(-1.0, 1.0), (-2.0, 2.0), (-7.0, -1.0)]);
        assert!((signed_volume(&mesh.0, &mesh.1) - 48.0).abs() < 1e-6);
    }

    /// A glTF's buffer is read only from inside the glTF's folder: an absolute path, a path
    /// through `..` (%-escaped or not), a `file:` address, a link out and a FIFO are refused
    /// by name, and nothing of the file outside is read into the mesh or quoted.
    #[test]
    fn a_gltf_reads_no_buffer_outside_its_folder() {
        let outside = tempfile::tempdir().expect("dir");
        let (bin, _) = box_gltf("");
        let secret = outside.path().join("secret.bin");
        std::fs::write(&secret, &bin).expect("a valid buffer outside");
        let dir = outside.path().join("mesh");
        std::fs::create_dir(&dir).expect("dir");
        std::os::unix::fs::symlink(&secret, dir.join("link.bin")).expect("link");
        let made = std::process::Command::new("mkfifo")
            .arg(dir.join("fifo.bin"))
            .status();
        assert!(made.is_ok_and(|s| s.success()), "mkfifo");
        let absolute = secret.display().to_string();
        let file_uri = format!("file://{absolute}");
        let cases = [
            (absolute.as_str(), "leaves the glTF's folder"),
            (concat!("..", "/secret.bin"), "leaves the glTF's folder"),
            ("%2e%2e/secret.bin", "leaves the glTF's folder"),
            (file_uri.as_str(), "not a file beside the glTF"),
            ("https://example.com/box.bin", "not a file beside the glTF"),
            ("%FF%FE", "malformed %-escape"),
            ("%zz", "malformed %-escape"),
            ("link.bin", "a link out of the glTF's folder"),
            ("fifo.bin", "a FIFO"),
        ];
        for (uri, expected) in cases {
            let (_, json) = box_gltf(uri);
            let path = dir.join("box.gltf");
            std::fs::write(&path, json).expect("gltf");
            let err = import_mesh(&path).err().expect("refused").to_string();
            assert!(err.contains(expected) && err.contains("buffer 0"), "{uri}: {err}");
        }
        let embedded = format!(
            "data:application/octet-stream;base64,{}",
            base64_of(&bin)
        );
        let (_, json) = box_gltf(&embedded);
        std::fs::write(dir.join("box.gltf"), json).expect("gltf");
        let mesh = import_mesh(&dir.join("box.gltf")).expect("an embedded buffer").mesh;
        assert_eq!(mesh.0.len(), 8);
    }

    /// Accessors whose type, sparseness or extent the glTF crate's reader would take on
    /// trust (and panic on) are refused by name.
    #[test]
    fn a_gltf_accessor_of_the_wrong_kind_is_named() {
        let dir = tempfile::tempdir().expect("dir");
        let (bin, json) = box_gltf("box.bin");
        std::fs::write(dir.path().join("box.bin"), &bin).expect("bin");
        let path = dir.path().join("box.gltf");
        let cases = [
            (r#""type":"VEC3""#, r#""type":"SCALAR""#, "holds Scalar of F32, not Vec3"),
            (r#""count":8"#, r#""count":80"#, "do not fit buffer view 0"),
            (r#""componentType":5125"#, r#""componentType":5126"#, "(indices) holds Scalar of F32"),
            (r#""indices":1"#, r#""indices":7"#, "accessor 7 does not exist (2 accessors)"),
            (r#""POSITION":0"#, r#""POSITION":9"#, "accessor 9 does not exist"),
        ];
        for (from, to, expected) in cases {
            std::fs::write(&path, json.replacen(from, to, 1)).expect("gltf");
            let err = import_mesh(&path).err().expect("refused").to_string();
            assert!(err.contains(expected), "{to}: {err}");
        }
    }

    fn base64_of(bytes: &[u8]) -> String {
        const ALPHABET: &[u8; 64] =
            b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
        let mut out = String::new();
        for chunk in bytes.chunks(3) {
            let n = chunk
                .iter()
                .enumerate()
                .fold(0u32, |n, (k, b)| n | (u32::from(*b) << (16 - 8 * k)));
            for k in 0..4 {
                out.push(match k <= chunk.len() {
                    true => ALPHABET[(n >> (18 - 6 * k)) as usize & 63] as char,
                    false => '=',
                });
            }
        }
        out
    }

    /// An OBJ's material library is never opened: materials are not used.
    #[test]
    fn an_obj_opens_no_material_library() {
        let dir = tempfile::tempdir().expect("dir");
        let made = std::process::Command::new("mkfifo")
            .arg(dir.path().join("trap.mtl"))
            .status();
        assert!(made.is_ok_and(|s| s.success()), "mkfifo");
        let path = dir.path().join("box.obj");
        let text = format!("mtllib trap.mtl\nusemtl a\n{}", obj_text(&box_gltf_frame()));
        std::fs::write(&path, text).expect("obj");
        // Opening the FIFO would block this test forever.
        let mesh = import_mesh(&path).expect("reads").mesh;
        assert_eq!(mesh.0.len(), 8);
    }

    #[test]
    fn unreadable_empty_and_degenerate_meshes_are_named() {
        let dir = tempfile::tempdir().expect("dir");
        let write = |name: &str, text: &str| {
            let path = dir.path().join(name);
            std::fs::write(&path, text).expect("write");
            path
        };
        let cases = [
            (
                write("none.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\n"),
                "no triangles",
            ),
            (
                write("flat.obj", "v 0 0 0\nv 1 0 0\nv 0 0 1\nf 1 2 3\n"),
                "degenerate",
            ),
            (
                write("far.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n"),
                "OBJ",
            ),
            (write("box.stl", "solid"), ".obj, .gltf or .glb"),
            (write("bad.gltf", "{ not json"), "not a readable glTF"),
            (dir.path().join("missing.obj"), "missing.obj"),
        ];
        for (path, expected) in cases {
            let err = import_mesh(&path).err().expect("refused").to_string();
            assert!(
                err.contains(expected)
                    && err.contains(
                        &path
                            .file_name()
                            .expect("name")
                            .to_string_lossy()
                            .to_string()
                    ),
                "{err}"
            );
        }
    }
}
