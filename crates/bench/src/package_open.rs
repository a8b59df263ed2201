//! How long a world package of very many objects takes to open: the sample range world with
//! its first untextured object repeated until the package holds `objects` of them (two
//! sections each, so a million objects is two million sections), written, then opened with
//! `World::open` as `vanspr fly` does.

use std::time::Instant;

use anyhow::{Context, Result};
use serde_json::{json, Value};
use vanspr_world::package::Section;

const SAMPLE: &str = "worlds/range/range.toml";

/// The range world's sections with its objects replaced by `objects` copies of its first
/// untextured one.
fn crowded_sections(objects: usize) -> Result<Vec<Section>> {
    let (mut sections, _) = vworld::build::build(std::path::Path::new(SAMPLE), &mut |_| {})
        .with_context(|| format!("cannot build {SAMPLE}"))?;
    let mut metadata: Value = serde_json::from_slice(&sections[0].bytes)?;
    let listed = metadata["objects"].as_array().cloned().unwrap_or_default();
    let (k, template) = listed
        .iter()
        .enumerate()
        .find(|(_, o)| o.get("texture_size").is_none())
        .context("the sample world has no untextured object")?;
    let part = |what: &str| -> Result<Vec<u8>> {
        let name = format!("object/{k}/{what}");
        Ok(sections
            .iter()
            .find(|s| s.name == name)
            .with_context(|| format!("no section {name}"))?
            .bytes
            .clone())
    };
    let (vertices, triangles) = (part("vertices")?, part("triangles")?);
    sections.retain(|s| !s.name.starts_with("object/"));
    metadata["objects"] = Value::Array(vec![template.clone(); objects]);
    sections[0].bytes = serde_json::to_vec(&metadata)?;
    for k in 0..objects {
        for (what, bytes) in [("vertices", &vertices), ("triangles", &triangles)] {
            sections.push(Section {
                name: format!("object/{k}/{what}"),
                bytes: bytes.clone(),
            });
        }
    }
    Ok(sections)
}

/// Open times (median of three) of packages of each size in `counts`.
pub fn run(counts: &[usize]) -> Result<Value> {
    let dir = std::env::temp_dir().join(format!("vanspr-bench-open-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let mut rows = Vec::new();
    for &objects in counts {
        let path = dir.join(format!("crowded-{objects}.vw"));
        vanspr_world::package::write(&path, &crowded_sections(objects)?)?;
        let bytes = std::fs::metadata(&path)?.len();
        let mut times = Vec::new();
        for _ in 0..3 {
            let started = Instant::now();
            let world = vanspr_world::World::open(&path)?;
            times.push(started.elapsed().as_secs_f64());
            anyhow::ensure!(world.objects.len() == objects, "objects lost on opening");
        }
        std::fs::remove_file(&path)?;
        let open_s = crate::median(times);
        println!(
            "package of {objects:>9} objects ({:>6.1} MB): opens in {open_s:.2} s",
            bytes as f64 / 1e6
        );
        rows.push(json!({ "objects": objects, "bytes": bytes, "open_s": open_s }));
    }
    std::fs::remove_dir_all(&dir)?;
    Ok(Value::Array(rows))
}
