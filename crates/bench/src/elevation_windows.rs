//! `make bench-scale`, the elevation read by window: the 64 and 1,024 km^2 worlds again with
//! their relief as a 10 m GeoTIFF (the DTED tile resampled bilinearly by `gdalwarp` onto the
//! imagery's UTM 32N grid, 1 km beyond the imagery on every side, so 16 times the 1,024 km^2
//! world's DTED posts: a stand-in, by size and CRS, for the lidar grids users bring), and a
//! few of each world's tile jobs: the job of the north-west corner (which builds the coarse
//! terrain tiles there), the origin's and the south-east corner's. What each reads of the
//! grid, its peak memory and its time, side by side in one run: a job's reads and memory
//! follow its tile, not the world.

use anyhow::{Context, Result};
use serde_json::json;

use crate::area_worlds::AreaWorld;
use crate::scale::{timed_vworld_output, DIR};

/// The relief's posts, metres.
const POST_M: f64 = 10.0;
/// The finest terrain tiles, post intervals a side (1.28 km at 10 m).
const TERRAIN_TILE_INTERVALS: usize = 128;

/// `world`'s manifest with its relief as a GeoTIFF of `POST_M` posts over `box_utm_m`
/// [west, south, east, north] (UTM 32N metres); the manifest's path.
fn dem_world(world: &AreaWorld, box_utm_m: [f64; 4]) -> Result<(String, String)> {
    let name = format!("{}-dem{}m", world.name, POST_M as usize);
    let dem = format!("{name}.tif");
    let [west, south, east, north] = box_utm_m;
    let status = std::process::Command::new("gdalwarp")
        .args(["-q", "-overwrite", "-t_srs", "EPSG:32632", "-r", "bilinear"])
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
    Ok((name, manifest))
}

/// The worlds' 10 m variants and three tile jobs of each (`worlds` with their boxes in UTM
/// 32N metres); the table, printed and returned.
pub fn run(worlds: &[(&AreaWorld, [f64; 4])]) -> Result<serde_json::Value> {
    let mut rows = Vec::new();
    println!();
    println!(
        "Tile jobs over a {POST_M} m GeoTIFF relief, read by window (GNU time's peak resident memory and wall time)"
    );
    println!(
        "  {:<24} {:>11} {:>6} {:>11} {:>8} {:>9} {:>7}",
        "world", "grid posts", "job", "posts read", "of grid", "peak MiB", "time s"
    );
    for (world, box_utm_m) in worlds {
        let (name, manifest) = dem_world(world, *box_utm_m)?;
        let grid = world.jobs_a_side;
        let out = format!("{DIR}/{name}-tiles");
        let _ = std::fs::remove_dir_all(&out);
        let middle = (grid / 2) * grid + grid / 2;
        for job in [0, middle, grid * grid - 1] {
            let (grid_s, job_s) = (grid.to_string(), job.to_string());
            let (mib, seconds, stdout) = timed_vworld_output(&[
                "build", &manifest, "--tiles", &grid_s, "--tile", &job_s, "-o", &out,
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
