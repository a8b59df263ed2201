//! `make bench-scale`, its worlds by area: the range world's relief, inset and objects over
//! squares of 2, 8 and 32 km (4, 64 and 1,024 km^2) of 1 m imagery and a corridor 96 km long
//! and 2 km wide (48 x 1 tiles, three times as long as a layer could be before), each built as
//! tile jobs (and whole where it fits), then the demo run flown over each with its footprint at
//! the same place. Beyond the inset, the 1 m imagery is the range world's 5 m North Dakota base repeated
//! edge to edge (a GDAL VRT of copies of `tiles/nd-naip-5m/base.tif`, its own copy where the
//! range world places it), resampled to 1 m: real texture, mosaicked to size, with seams where
//! the copies meet; written out by `gdal_translate` as a GeoTIFF. The relief is the real DTED crop around the same centre, 1 km beyond the
//! imagery on every side.

use std::path::Path;

use anyhow::{Context, Result};
use serde_json::json;

use crate::live::{fly, summary};
use crate::scale::{timed_vworld, DIR};

/// The base image's size (pixels), pixel (m) and north-west corner (UTM 32N), as GDAL reads
/// `tiles/nd-naip-5m/base.tif`; checked against the file before it is used.
const BASE_PX: [i64; 2] = [934, 723];
const BASE_PIXEL_M: f64 = 5.0;
const BASE_NORTH_WEST: [f64; 2] = [243_337.75, 36_099.02];
/// The DTED tile's post at 0.31 N 6.715 E, the range world's origin (rows from the north
/// edge, columns from the west), and its post spacing there, metres.
const CENTRE_POST: [i64; 2] = [828, 858];
const POST_M: f64 = 92.6;

/// A world of 1 m imagery over a box of the range's relief: its name, manifest, area and tile
/// jobs a side.
#[derive(Clone)]
pub(crate) struct AreaWorld {
    pub(crate) name: String,
    pub(crate) manifest: String,
    area_km2: f64,
    pub(crate) jobs_a_side: usize,
    /// Whether a whole build fits this machine (the resampler holds about 34 bytes a texel).
    whole_fits: bool,
    area: BoxKm,
}

impl AreaWorld {
    /// The same world built from another manifest, `name` in it.
    pub(crate) fn with_manifest(&self, name: String, manifest: String) -> Self {
        Self {
            name,
            manifest,
            ..self.clone()
        }
    }

    /// The box [west, south, east, north] in UTM 32N metres of its imagery and 1 km beyond.
    fn relief_box_utm_m(&self) -> [f64; 4] {
        let [west_km, east_km, south_km, north_km] = self.area.0;
        let centre = [
            BASE_NORTH_WEST[0] + (BASE_PX[0] / 2) as f64 * BASE_PIXEL_M,
            BASE_NORTH_WEST[1] - (BASE_PX[1] / 2) as f64 * BASE_PIXEL_M,
        ];
        let km = |k: i64| k as f64 * 1000.0;
        [
            centre[0] + km(west_km - 1),
            centre[1] + km(south_km - 1),
            centre[0] + km(east_km + 1),
            centre[1] + km(north_km + 1),
        ]
    }
}

/// A box of whole kilometres around the base image's centre: west, east, south, north.
#[derive(Clone, Copy)]
struct BoxKm([i64; 4]);

impl BoxKm {
    fn square(side_km: i64) -> Self {
        let half = side_km / 2;
        Self([-half, side_km - half, -half, side_km - half])
    }

    fn size_km(&self) -> [i64; 2] {
        let [w, e, s, n] = self.0;
        [e - w, n - s]
    }
}

/// The VRT of copies of the base image over `area` (around the base's own centre), the
/// original copy at its own place: a copy every 934 x 723 pixels, each clipped to the box.
fn mosaic_vrt(area: BoxKm) -> String {
    let px_per_km = 1000 / BASE_PIXEL_M as i64;
    let [west_km, _, _, north_km] = area.0;
    let [width_px, height_px] = area.size_km().map(|k| k * px_per_km);
    // The box's north-west pixel, on the base's own pixel grid.
    let (x0, y0) = (
        BASE_PX[0] / 2 + west_km * px_per_km,
        BASE_PX[1] / 2 - north_km * px_per_km,
    );
    let west = BASE_NORTH_WEST[0] + x0 as f64 * BASE_PIXEL_M;
    let north = BASE_NORTH_WEST[1] - y0 as f64 * BASE_PIXEL_M;
    let first = |p: i64, n: i64| p.div_euclid(n);
    let mut bands = String::new();
    for band in 1..=3 {
        bands.push_str(&format!(
            "  <VRTRasterBand dataType=\"Byte\" band=\"{band}\">\n"
        ));
        // Copy (i, j) of the base starts at base pixel (i * w, j * h) of the box's grid.
        for j in first(y0, BASE_PX[1])..=first(y0 + height_px - 1, BASE_PX[1]) {
            for i in first(x0, BASE_PX[0])..=first(x0 + width_px - 1, BASE_PX[0]) {
                let (cx, cy) = (i * BASE_PX[0], j * BASE_PX[1]);
                // The copy's part inside the box, in the copy's pixels and the box's.
                let (sx0, sy0) = ((x0 - cx).max(0), (y0 - cy).max(0));
                let sx1 = (x0 + width_px - cx).min(BASE_PX[0]);
                let sy1 = (y0 + height_px - cy).min(BASE_PX[1]);
                let (w, h) = (sx1 - sx0, sy1 - sy0);
                if w <= 0 || h <= 0 {
                    continue;
                }
                bands.push_str(&format!(
                    "    <SimpleSource><SourceFilename relativeToVRT=\"1\">../../tiles/nd-naip-5m/base.tif</SourceFilename><SourceBand>{band}</SourceBand><SrcRect xOff=\"{sx0}\" yOff=\"{sy0}\" xSize=\"{w}\" ySize=\"{h}\"/><DstRect xOff=\"{}\" yOff=\"{}\" xSize=\"{w}\" ySize=\"{h}\"/></SimpleSource>\n",
                    cx + sx0 - x0,
                    cy + sy0 - y0
                ));
            }
        }
        bands.push_str("  </VRTRasterBand>\n");
    }
    format!(
        "<VRTDataset rasterXSize=\"{width_px}\" rasterYSize=\"{height_px}\">\n  <SRS>EPSG:32632</SRS>\n  <GeoTransform>{west}, {BASE_PIXEL_M}, 0, {north}, 0, -{BASE_PIXEL_M}</GeoTransform>\n{bands}</VRTDataset>\n"
    )
}

/// The range manifest over `area` as `name`: the DTED crop 1 km beyond it, the range world's
/// origin, and the base replaced by the mosaic at 1 m.
fn area_world(name: &str, area: BoxKm) -> Result<AreaWorld> {
    let text = std::fs::read_to_string("worlds/range/range.toml")?;
    let name = name.to_string();
    // Posts from the centre post to 1 km beyond each edge (rows grow southward).
    let posts = |km: i64| ((km.abs() + 1) as f64 * 1000.0 / POST_M).ceil() as i64;
    let [west, east, south, north] = area.0;
    let (row0, col0) = (CENTRE_POST[0] - posts(north), CENTRE_POST[1] - posts(west));
    let (rows, columns) = (
        posts(north) + posts(south) + 1,
        posts(west) + posts(east) + 1,
    );
    anyhow::ensure!(
        row0 >= 0 && col0 >= 0 && row0 + rows <= 1201 && col0 + columns <= 1201,
        "{name} reaches beyond the DTED tile"
    );
    let crop = format!("crop = [{row0}, {col0}, {rows}, {columns}]");
    // A manifest's source holds its own pixels (vworld refuses a VRT, which names other
    // files): the mosaic is written out as a GeoTIFF.
    let vrt = format!("{DIR}/{name}-base.vrt");
    std::fs::write(&vrt, mosaic_vrt(area))?;
    let tif = format!("{name}-base.tif");
    let status = std::process::Command::new("gdal_translate")
        .args([
            "-q",
            "-of",
            "GTiff",
            "-co",
            "COMPRESS=DEFLATE",
            "-co",
            "TILED=YES",
        ])
        .arg(&vrt)
        .arg(format!("{DIR}/{tif}"))
        .status()
        .context("gdal_translate (GDAL's gdal-bin)")?;
    anyhow::ensure!(status.success(), "gdal_translate {vrt} failed");
    // Texels, imagery tiles and terrain tiles on the origin's lattices, so that every world
    // holds the same ones where it has them; terrain tiles of 16 posts (1.5 km), so that even
    // the 2 km world's crop holds the four around the origin whole.
    let changed = text
        .replacen("name = \"range\"", &format!("name = \"{name}\"\n\n[origin]\nlat_deg = 0.31\nlon_deg = 6.715\nh_m = 98.26220703125\n\n[grid]\nanchor = \"origin\"\nterrain_tile_intervals = 16"), 1)
        .replacen("crop = [753, 783, 151, 151]", &crop, 1)
        .replacen("path = \"../../tiles/nd-naip-5m/base.tif\"\ngsd_m = 5.0", &format!("path = \"{tif}\"\ngsd_m = 1.0"), 1);
    anyhow::ensure!(
        changed.contains(&format!("name = \"{name}\""))
            && changed.contains(&crop)
            && changed.contains(&tif),
        "worlds/range/range.toml is not the manifest this bench rewrites"
    );
    let manifest = format!("{DIR}/{name}.toml");
    std::fs::write(&manifest, changed)?;
    // One tile job an imagery tile (of 2,048 texels of 1 m, whole tiles from the origin),
    // rounded up to a square grid.
    let [w_km, h_km] = area.size_km();
    let tiles_between = |from_km: i64, to_km: i64| {
        ((to_km * 1000) as f64 / 2048.0).ceil() as i64
            - ((from_km * 1000) as f64 / 2048.0).floor() as i64
    };
    let tiles = (tiles_between(west, east) * tiles_between(south, north)) as usize;
    Ok(AreaWorld {
        name,
        manifest,
        area_km2: (w_km * h_km) as f64,
        jobs_a_side: (tiles as f64).sqrt().ceil() as usize,
        whole_fits: w_km.max(h_km) <= 8,
        area,
    })
}

/// Every tile job of `world`, two at a time (the machine's two cores), then its index: the
/// jobs' largest peak memory and their total time, and the index's time.
pub(crate) fn build_as_tiles(world: &AreaWorld, out: &str) -> Result<(f64, f64, f64, f64)> {
    let grid = world.jobs_a_side.to_string();
    let jobs = world.jobs_a_side * world.jobs_a_side;
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results = std::sync::Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for _ in 0..2 {
            scope.spawn(|| loop {
                let k = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                if k >= jobs {
                    break;
                }
                let tile = k.to_string();
                let r = timed_vworld(&[
                    "build",
                    &world.manifest,
                    "--tiles",
                    &grid,
                    "--tile",
                    &tile,
                    "-o",
                    out,
                    "--quiet",
                ]);
                results.lock().unwrap_or_else(|p| p.into_inner()).push(r);
            });
        }
    });
    let mut peak = 0f64;
    let mut total = 0f64;
    let mut largest_time = 0f64;
    for r in results.into_inner().unwrap_or_else(|p| p.into_inner()) {
        let (mib, s) = r?;
        peak = peak.max(mib);
        total += s;
        largest_time = largest_time.max(s);
    }
    let (_, index_s) = timed_vworld(&[
        "build",
        &world.manifest,
        "--tiles",
        &grid,
        "--index",
        "-o",
        out,
        "--quiet",
    ])?;
    Ok((peak, total, largest_time, index_s))
}

/// Build the worlds, fly each of `logs` over each (median of three interleaved rounds), and
/// print and return the tables.
pub fn run_areas(logs: &[&str]) -> Result<serde_json::Value> {
    let base = std::process::Command::new("gdalinfo")
        .arg("tiles/nd-naip-5m/base.tif")
        .output()
        .context("gdalinfo (GDAL's gdal-bin)")?;
    let info = String::from_utf8_lossy(&base.stdout);
    anyhow::ensure!(
        info.contains("Size is 934, 723") && info.contains("Origin = (243337.75"),
        "tiles/nd-naip-5m/base.tif is not the base image this bench mosaics"
    );
    let mut worlds: Vec<AreaWorld> = [2, 8, 32]
        .into_iter()
        .map(|side| area_world(&format!("area-{side}km"), BoxKm::square(side)))
        .collect::<Result<_>>()?;
    // The corridor: 67 km west of the run and 29 east (the DTED tile reaches 31 km east of it).
    worlds.push(area_world("corridor-96km", BoxKm([-67, 29, -1, 1]))?);
    let mut built = Vec::new();
    for world in &worlds {
        let tiles = format!("{DIR}/{}-tiles", world.name);
        let _ = std::fs::remove_dir_all(&tiles);
        let (job_peak, jobs_s, slowest_s, index_s) = build_as_tiles(world, &tiles)?;
        // Whole where the whole layer's resampling fits the machine (about 34 bytes a texel).
        let whole = world
            .whole_fits
            .then(|| {
                let path = format!("{DIR}/{}.vw", world.name);
                timed_vworld(&["build", &world.manifest, "-o", &path, "--quiet"]).map(|t| (path, t))
            })
            .transpose()?;
        let km2 = world.area_km2;
        println!(
            "  built {}: {} tile jobs, largest peak {job_peak:.0} MiB, {:.2} s/km^2 of jobs (slowest job {slowest_s:.1} s, index {index_s:.1} s){}",
            world.name,
            world.jobs_a_side * world.jobs_a_side,
            (jobs_s + index_s) / km2,
            whole
                .as_ref()
                .map(|(_, (mib, s))| format!("; whole {mib:.0} MiB, {:.2} s/km^2", s / km2))
                .unwrap_or_default()
        );
        built.push(json!({
            "world": world.name, "area_km2": km2, "tile_jobs": world.jobs_a_side * world.jobs_a_side,
            "tile_job_peak_mib": job_peak, "tile_jobs_s": jobs_s, "slowest_tile_job_s": slowest_s,
            "index_s": index_s, "tile_build_s_per_km2": (jobs_s + index_s) / km2,
            "whole_peak_mib": whole.as_ref().map(|(_, (m, _))| *m),
            "whole_s_per_km2": whole.as_ref().map(|(_, (_, s))| s / km2),
        }));
    }
    let by_window = crate::elevation_windows::run(
        &[0, 1, 2].map(|k| (&worlds[k], worlds[k].relief_box_utm_m())),
        logs[0],
    )?;
    // (name, world, --world-memory-mb): each world as its tile jobs' index, and the 64 km^2
    // world in a budget that windows it, to compare with it whole.
    let index = |w: &AreaWorld| format!("{DIR}/{0}-tiles/{0}.vwi", w.name);
    let mut variants: Vec<(String, String, &str)> = worlds
        .iter()
        .map(|w| (w.name.clone(), index(w), "512"))
        .collect();
    variants.push((
        format!("{} in 100 MiB", worlds[1].name),
        index(&worlds[1]),
        "100",
    ));
    let mut flights = Vec::new();
    for (r, log) in logs.iter().enumerate() {
        flights.push(fly_areas(log, r, &variants)?);
    }
    Ok(json!({ "builds": built, "elevation_by_window": by_window, "flights": flights }))
}

/// Fly `log` (the bench's run `r`) over every variant (name, world, --world-memory-mb), three
/// interleaved rounds, and print and return the table: medians, and whether each flight's
/// `nav.csv` is byte for byte that over the 4 km^2 and the 64 km^2 world.
fn fly_areas(
    log: &str,
    r: usize,
    variants: &[(String, String, &str)],
) -> Result<serde_json::Value> {
    let out = |k: usize, round: usize| format!("{DIR}/area-flown-{r}-{k}-{round}");
    let mut rows: Vec<Vec<serde_json::Value>> = vec![Vec::new(); variants.len()];
    for round in 0..3 {
        for (k, (_, world, mb)) in variants.iter().enumerate() {
            let dir = out(k, round);
            let _ = std::fs::remove_dir_all(&dir);
            fly(log, world, &dir, &["--world-memory-mb", mb])?;
            rows[k].push(summary(Path::new(&dir))?);
        }
    }
    let run = Path::new(log)
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    println!();
    println!("Flights of {run} over worlds by area, each as its tile jobs' index (median of 3 interleaved; ratios to the 4 km^2 world)");
    println!(
        "  {:<22} {:>6} {:>9} {:>7} {:>9} {:>6} {:>7} {:>11} {:>11} {:>6} {:>6} {:>6}",
        "world",
        "budget",
        "peak MiB",
        "x 4km2",
        "dev MiB",
        "RTF",
        "x 4km2",
        "endgame h m",
        "endgame v m",
        "frames",
        "nav=4",
        "nav=64"
    );
    let mut flights = Vec::new();
    let field = |k: usize, f: &dyn Fn(&serde_json::Value) -> Option<f64>| -> f64 {
        crate::median(rows[k].iter().filter_map(f).collect())
    };
    let peak = |k: usize| field(k, &|s| s["peak_memory_mib"].as_f64());
    let rtf = |k: usize| field(k, &|s| s["real_time_factor"].as_f64());
    let nav = |k: usize| std::fs::read(format!("{}/nav.csv", out(k, 0)));
    let same = |a: usize, b: usize| matches!((nav(a), nav(b)), (Ok(x), Ok(y)) if x == y);
    for (k, (name, world, mb)) in variants.iter().enumerate() {
        let horizontal = field(k, &|s| s["endgame"]["horizontal_m"].as_f64());
        let vertical = field(k, &|s| s["endgame"]["vertical_m"].as_f64());
        let device = field(k, &|s| s["world_memory"]["device_imagery_mib"].as_f64());
        let paged = field(k, &|s| s["world_memory"]["peak_paged_mib"].as_f64());
        let used = field(k, &|s| s["frames_used"].as_f64());
        let offered = field(k, &|s| s["frames_offered"].as_f64());
        let yes = |b: bool| if b { "yes" } else { "no" };
        println!(
            "  {name:<22} {mb:>6} {:>9.0} {:>7.2} {device:>9.0} {:>6.2} {:>7.2} {horizontal:>11.3} {vertical:>11.3} {:>6} {:>6} {:>6}",
            peak(k),
            peak(k) / peak(0),
            rtf(k),
            rtf(0) / rtf(k),
            format!("{used:.0}/{offered:.0}"),
            yes(same(k, 0)),
            yes(same(k, 1))
        );
        flights.push(json!({
            "run": run, "world": name, "package": world, "world_memory_mb": mb,
            "peak_memory_mib": peak(k), "peak_memory_vs_4km2": peak(k) / peak(0),
            "device_imagery_mib": device, "peak_paged_mib": paged,
            "real_time_factor": rtf(k), "time_vs_4km2": rtf(0) / rtf(k),
            "endgame_horizontal_m": horizontal, "endgame_vertical_m": vertical,
            "frames_used": used, "frames_offered": offered,
            "same_nav_as_4km2": same(k, 0), "same_nav_as_64km2": same(k, 1),
        }));
    }
    Ok(json!(flights))
}
