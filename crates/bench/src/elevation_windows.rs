//! `make bench-scale`, the elevation read by window: the worlds by area again with their relief
//! as a 10 m GeoTIFF (the DTED tile resampled bilinearly by `gdalwarp`, with exact
//! transformations so that every world's relief holds the same values where they overlap,
//! onto the imagery's UTM 32N grid, 1 km beyond the imagery on every side: 16 times the
//! 1,024 km^2 world's DTED posts, a stand-in by size and CRS for the lidar grids users bring).
//! - A few tile jobs of the 64 and 1,024 km^2 worlds, side by side in one run: the job of the
//!   north-west corner (which builds the coarse terrain tiles there), the origin's and the
//!   south-east corner's; what each reads of the grid, its peak memory and its time. A job's
//!   reads and memory follow its tile, not the world.
//! - The footprint run flown over the 4 km^2 world built whole and over the 1,024 km^2 world
//!   built as all its tile jobs, each job reading its windows of the relief: whether the two
//!   `nav.csv` are the same bytes. (The run was simulated over the DTED, so over this relief
//!   its map is not the truth: the comparison is of the two worlds, not of the filter.)

use anyhow::{Context, Result};
use serde_json::json;

use std::path::Path;

use crate::area_worlds::{build_as_tiles, AreaWorld};
use crate::live::{fly, summary};
use crate::scale::{timed_vworld, timed_vworld_output, DIR};

/// The relief's posts, metres.
const POST_M: f64 = 10.0;
/// The finest terrain tiles, post intervals a side (1.28 km at 10 m).
const TERRAIN_TILE_INTERVALS: usize = 128;

/// `world`'s manifest with its relief as a GeoTIFF of `POST_M` posts over `box_utm_m`
/// [west, south, east, north] (UTM 32N metres); the manifest's path.
fn dem_world(world: &AreaWorld, box_utm_m: [f64; 4]) -> Result<AreaWorld> {
    let name = format!("{}-dem{}m", world.name, POST_M as usize);
    let dem = format!("{name}.tif");
    let [west, south, east, north] = box_utm_m;
    let status = std::process::Command::new("gdalwarp")
        .args(["-q", "-overwrite", "-et", "0", "-t_srs", "EPSG:32632"])
        .args(["-r", "bilinear"])
        .args(["-tr", &POST_M.to_string(), &POST_M.to_string()])
        .args(["-te", &west.to_string(), &south.to_string()])
        .args([&east.to_string(), &north.to_string()])
        .args(["-ot", "Float32", "-dstnodata", "-32767"])
        .args(["-co", "COMPRESS=DEFLATE", "-co", "TILED=YES"])
        .arg("tiles/dted1-n00e006/n00_e006_3arc_v2.dt1")
        .arg(format!("{DIR}/{dem}"))
        .status()
        .context("gdalwarp (GDAL's gdal-bin)")?;
    anyhow::ensure!(status.success(), "gdalwarp of the DTED tile failed");
    let text = std::fs::read_to_string(&world.manifest)?;
    let crop = text
        .lines()
        .find(|l| l.starts_with("crop = ["))
        .map(|l| format!("{l}\n"))
        .unwrap_or_default();
    let changed = text
        .replacen(
            &format!("name = \"{}\"", world.name),
            &format!("name = \"{name}\""),
            1,
        )
        .replacen(
            "path = \"../../tiles/dted1-n00e006/n00_e006_3arc_v2.dt1\"\nkind = \"dted\"",
            &format!("path = \"{dem}\"\nkind = \"geotiff\""),
            1,
        )
        .replacen(&crop, "", 1)
        .replacen(
            "terrain_tile_intervals = 16",
            &format!("terrain_tile_intervals = {TERRAIN_TILE_INTERVALS}"),
            1,
        );
    anyhow::ensure!(
        changed.contains(&format!("path = \"{dem}\"\nkind = \"geotiff\""))
            && !crop.is_empty()
            && !changed.contains("crop = [")
            && changed.contains(&format!(
                "terrain_tile_intervals = {TERRAIN_TILE_INTERVALS}"
            )),
        "{} is not the manifest this bench rewrites",
        world.manifest
    );
    let manifest = format!("{DIR}/{name}.toml");
    std::fs::write(&manifest, changed)?;
    Ok(world.with_manifest(name, manifest))
}

/// The worlds' 10 m variants (`worlds`: the 4, 64 and 1,024 km^2 worlds with their boxes in UTM
/// 32N metres): three tile jobs of the larger two, then `log` flown over the smallest built
/// whole and the largest built as tile jobs; the tables, printed and returned.
pub fn run(worlds: &[(&AreaWorld, [f64; 4]); 3], log: &str) -> Result<serde_json::Value> {
    let dem: Vec<AreaWorld> = worlds
        .iter()
        .map(|(w, b)| dem_world(w, *b))
        .collect::<Result<_>>()?;
    let jobs = sampled_jobs(&dem[1..])?;
    let flights = same_flight(&dem[0], &dem[2], log)?;
    Ok(json!({ "tile_jobs": jobs, "flights": flights }))
}

/// `log` flown over `small` built whole and `large` built as tile jobs: the table, printed
/// and returned.
fn same_flight(small: &AreaWorld, large: &AreaWorld, log: &str) -> Result<serde_json::Value> {
    let whole = format!("{DIR}/{}.vw", small.name);
    let (whole_mib, whole_s) = timed_vworld(&["build", &small.manifest, "-o", &whole, "--quiet"])?;
    let tiles = format!("{DIR}/{}-tiles", large.name);
    let _ = std::fs::remove_dir_all(&tiles);
    let (job_peak, jobs_s, _, index_s) = build_as_tiles(large, &tiles)?;
    let index = format!("{tiles}/{}.vwi", large.name);
    let mut rows = Vec::new();
    println!();
    println!("The footprint run over the {POST_M} m relief: the 4 km^2 world built whole ({whole_mib:.0} MiB, {whole_s:.1} s), the 1,024 km^2 world as {} tile jobs (largest {job_peak:.0} MiB, {:.0} s of jobs, index {index_s:.1} s)", large.jobs_a_side * large.jobs_a_side, jobs_s);
    println!(
        "  {:<24} {:>9} {:>6} {:>11} {:>11} {:>6} {:>6}",
        "world", "peak MiB", "RTF", "endgame h m", "endgame v m", "frames", "nav=4"
    );
    let out = |k: usize| format!("{DIR}/dem-flown-{k}");
    for (k, (name, world)) in [(&small.name, &whole), (&large.name, &index)]
        .into_iter()
        .enumerate()
    {
        let _ = std::fs::remove_dir_all(out(k));
        fly(log, world, &out(k), &["--world-memory-mb", "512"])?;
        let s = summary(Path::new(&out(k)))?;
        let same = std::fs::read(format!("{}/nav.csv", out(0)))?
            == std::fs::read(format!("{}/nav.csv", out(k)))?;
        let number = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN);
        println!(
            "  {name:<24} {:>9.0} {:>6.2} {:>11.3} {:>11.3} {:>6} {:>6}",
            number(&s["peak_memory_mib"]),
            number(&s["real_time_factor"]),
            number(&s["endgame"]["horizontal_m"]),
            number(&s["endgame"]["vertical_m"]),
            format!("{}/{}", s["frames_used"], s["frames_offered"]),
            if same { "yes" } else { "no" }
        );
        rows.push(json!({
            "world": name, "package": world, "peak_memory_mib": s["peak_memory_mib"],
            "real_time_factor": s["real_time_factor"], "endgame": s["endgame"],
            "frames_used": s["frames_used"], "same_nav_as_4km2": same,
        }));
    }
    Ok(json!(rows))
}

/// Three tile jobs of each of `worlds`: the table, printed and returned.
fn sampled_jobs(worlds: &[AreaWorld]) -> Result<serde_json::Value> {
    let mut rows = Vec::new();
    println!();
    println!(
        "Tile jobs over a {POST_M} m GeoTIFF relief, read by window (GNU time's peak resident memory and wall time)"
    );
    println!(
        "  {:<24} {:>11} {:>6} {:>11} {:>8} {:>9} {:>7}",
        "world", "grid posts", "job", "posts read", "of grid", "peak MiB", "time s"
    );
    for world in worlds {
        let (name, manifest) = (&world.name, &world.manifest);
        let grid = world.jobs_a_side;
        let out = format!("{DIR}/{name}-tiles");
        let _ = std::fs::remove_dir_all(&out);
        let middle = (grid / 2) * grid + grid / 2;
        for job in [0, middle, grid * grid - 1] {
            let (grid_s, job_s) = (grid.to_string(), job.to_string());
            let (mib, seconds, stdout) = timed_vworld_output(&[
                "build", manifest, "--tiles", &grid_s, "--tile", &job_s, "-o", &out,
            ])?;
            // "built tile K of N: PATH (read R posts of the P-post elevation grid's source)"
            let numbers: Vec<f64> = stdout
                .rsplit("(read ")
                .next()
                .unwrap_or("")
                .split(|c: char| !c.is_ascii_digit())
                .filter_map(|w| w.parse().ok())
                .collect();
            let [read, posts] = numbers[..] else {
                anyhow::bail!("vworld's tile job said {stdout:?}, not the posts it read");
            };
            println!(
                "  {name:<24} {posts:>11.0} {job:>6} {read:>11.0} {:>7.1}% {mib:>9.0} {seconds:>7.1}",
                100.0 * read / posts
            );
            rows.push(json!({
                "world": name, "grid_posts": posts, "tile_jobs": grid * grid, "job": job,
                "posts_read": read, "peak_mib": mib, "seconds": seconds,
            }));
        }
    }
    Ok(json!(rows))
}
