//! `make bench-scale`, its flights: the demo run (seed-replica's tower-00) flown side by side in
//! one session over the range world held whole, within a small memory budget, and built as 16
//! tile jobs; and over the range world with its inset at 0.25 m (4 x 4 tiles of 2,048 texels,
//! 179 MiB of device textures whole) held whole and as a window of 2 x 2 tiles over a coarser
//! whole. Peak resident memory, real-time factor and endgame of each, the median of three
//! interleaved rounds, and whether each `nav.csv` is the same bytes as its world's held whole.

use std::path::Path;

use anyhow::{Context, Result};
use serde_json::json;

use crate::live::{demo_run, fly, run, summary};

pub(crate) const VWORLD: &str = "target/release/vworld";
/// Two folders deep, as `worlds/range`, so that the range manifest's `../../tiles` paths hold
/// in the manifests the bench writes here.
pub(crate) const DIR: &str = "build/bench-scale";

/// The range world's manifest with its 1 m inset resampled at 0.25 m, written beside the
/// bench's outputs (two folders deep, as `worlds/range`, so its source paths hold).
fn fine_manifest() -> Result<String> {
    let text = std::fs::read_to_string("worlds/range/range.toml")?;
    let fine = text
        .replacen("name = \"range\"", "name = \"range-fine\"", 1)
        .replacen("gsd_m = 1.0", "gsd_m = 0.25", 1);
    anyhow::ensure!(
        fine != text,
        "worlds/range/range.toml has no 1 m layer to refine"
    );
    let path = format!("{DIR}/range-fine.toml");
    std::fs::write(&path, fine)?;
    Ok(path)
}

/// Peak memory (MiB) and wall time (s) of `vworld args`, through GNU time.
pub(crate) fn timed_vworld(args: &[&str]) -> Result<(f64, f64)> {
    timed_vworld_output(args).map(|(mib, s, _)| (mib, s))
}

/// Peak memory (MiB), wall time (s) and standard output of `vworld args`, through GNU time.
pub(crate) fn timed_vworld_output(args: &[&str]) -> Result<(f64, f64, String)> {
    let output = std::process::Command::new("/usr/bin/time")
        .args(["-f", "%M %e", VWORLD])
        .args(args)
        .output()
        .context("/usr/bin/time (Debian's time package)")?;
    anyhow::ensure!(
        output.status.success(),
        "vworld {args:?} failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let text = String::from_utf8_lossy(&output.stderr);
    let mut fields = text.lines().last().unwrap_or("").split_whitespace();
    let kib: f64 = fields.next().unwrap_or("").parse()?;
    let seconds: f64 = fields.next().unwrap_or("").parse()?;
    Ok((
        kib / 1024.0,
        seconds,
        String::from_utf8_lossy(&output.stdout).into_owned(),
    ))
}

/// Peak memory (MiB) and time (s) of one `vworld` tile job of 16; None where GNU time is not
/// installed.
fn tile_job(manifest: &str, tile: usize, out: &str) -> Result<Option<(f64, f64)>> {
    if !Path::new("/usr/bin/time").exists() {
        return Ok(None);
    }
    let tile = tile.to_string();
    let args = [
        "build", manifest, "--tiles", "4", "--tile", &tile, "-o", out, "--quiet",
    ];
    timed_vworld(&args).map(Some)
}

/// Tile jobs 0 (which also builds the map index, from each layer whole) and 5 of 16 of the
/// range world and of its 0.25 m variant (16 times the imagery texels).
fn tile_jobs(fine: &str) -> Result<serde_json::Value> {
    println!();
    println!("Tile jobs of 16 (GNU time's peak resident memory and wall time)");
    println!(
        "  {:<12} {:>5} {:>10} {:>8}",
        "world", "tile", "peak MiB", "time s"
    );
    let mut rows = Vec::new();
    for (name, manifest) in [("range", "worlds/range/range.toml"), ("range-fine", fine)] {
        for tile in [5, 0] {
            let Some((mib, seconds)) =
                tile_job(manifest, tile, &format!("{DIR}/tile-jobs-{name}"))?
            else {
                println!(
                    "  /usr/bin/time is not installed (Debian's time): tile jobs not measured"
                );
                return Ok(serde_json::Value::Null);
            };
            println!("  {name:<12} {tile:>5} {mib:>10.0} {seconds:>8.2}");
            rows.push(json!({ "world": name, "tile": tile, "peak_mib": mib, "time_s": seconds }));
        }
    }
    Ok(serde_json::Value::Array(rows))
}

/// Build the worlds and simulate the run, then fly every variant three times, interleaved.
pub fn run_scale() -> Result<serde_json::Value> {
    std::fs::create_dir_all(DIR)?;
    // The world the run is simulated over (seed-replica's `world`) and flown over, rebuilt,
    // and the run simulated afresh over it.
    let range = "build/range.vw".to_string();
    run(
        VWORLD,
        &["build", "worlds/range/range.toml", "-o", &range, "--quiet"],
    )?;
    let _ = std::fs::remove_dir_all(format!("{DIR}/tower-00"));

    let tiles = format!("{DIR}/range-tiles");
    run(
        VWORLD,
        &[
            "build",
            "worlds/range/range.toml",
            "--tiles",
            "4",
            "-o",
            &tiles,
            "--quiet",
        ],
    )?;
    let fine = format!("{DIR}/range-fine.vw");
    let fine_tiles = format!("{DIR}/range-fine-tiles");
    run(
        VWORLD,
        &[
            "build",
            &fine_manifest()?,
            "--tiles",
            "4",
            "-o",
            &fine_tiles,
            "--quiet",
        ],
    )?;
    run(
        VWORLD,
        &["build", &fine_manifest()?, "-o", &fine, "--quiet"],
    )?;
    let log = demo_run(DIR)?;
    let index = format!("{tiles}/range.vwi");
    let fine_index = format!("{fine_tiles}/range-fine.vwi");
    // (name, world, --world-memory-mb, the variant whose nav.csv it is compared with)
    let variants: [(&str, &str, &str, &str); 6] = [
        ("range whole", &range, "512", "range whole"),
        ("range in 24 MiB", &range, "24", "range whole"),
        ("range as 16 tiles", &index, "512", "range whole"),
        ("fine whole", &fine, "512", "fine whole"),
        ("fine windowed in 200 MiB", &fine, "200", "fine whole"),
        (
            "fine as 16 tiles, windowed",
            &fine_index,
            "200",
            "fine whole",
        ),
    ];
    let out = |k: usize, round: usize| format!("{DIR}/flown-{k}-{round}");
    let mut rows: Vec<Vec<serde_json::Value>> = vec![Vec::new(); variants.len()];
    for round in 0..3 {
        for (k, (_, world, mb, _)) in variants.iter().enumerate() {
            let dir = out(k, round);
            let _ = std::fs::remove_dir_all(&dir);
            fly(&log, world, &dir, &["--world-memory-mb", mb])?;
            rows[k].push(summary(Path::new(&dir))?);
        }
    }
    println!();
    println!("Flights over worlds held whole, within a budget, as tiles and windowed (tower-00, median of 3 interleaved)");
    println!(
        "  {:<26} {:>9} {:>10} {:>10} {:>12} {:>12} {:>10}",
        "world", "budget MB", "peak MiB", "RTF", "endgame h m", "endgame v m", "same nav"
    );
    let median = |v: Vec<f64>| crate::median(v);
    let mut results = Vec::new();
    for (k, (name, world, mb, reference)) in variants.iter().enumerate() {
        let field = |f: &dyn Fn(&serde_json::Value) -> Option<f64>| -> f64 {
            median(rows[k].iter().filter_map(f).collect())
        };
        let peak = field(&|s| s["peak_memory_mib"].as_f64());
        let rtf = field(&|s| s["real_time_factor"].as_f64());
        let horizontal = field(&|s| s["endgame"]["horizontal_m"].as_f64());
        let vertical = field(&|s| s["endgame"]["vertical_m"].as_f64());
        let base = variants.iter().position(|v| v.0 == *reference).unwrap_or(k);
        let nav = |k: usize| std::fs::read(format!("{}/nav.csv", out(k, 0)));
        let same = matches!((nav(k), nav(base)), (Ok(a), Ok(b)) if a == b);
        println!(
            "  {name:<26} {mb:>9} {peak:>10.1} {rtf:>10.2} {horizontal:>12.3} {vertical:>12.3} {:>10}",
            if same { "yes" } else { "no" }
        );
        results.push(json!({
            "world": name, "package": world, "world_memory_mb": mb, "peak_memory_mib": peak,
            "real_time_factor": rtf, "endgame_horizontal_m": horizontal, "endgame_vertical_m": vertical,
            "same_nav_as": reference, "same_nav": same,
        }));
    }
    let jobs = tile_jobs(&fine_manifest()?)?;
    Ok(json!({ "flights": results, "tile_jobs": jobs }))
}
