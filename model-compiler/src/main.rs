//! `vworld`: compile world manifests into `.vw` packages and report what a package holds.
//! Parses, wires, reports; one error print with its causes; exit status 2 on error.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};

mod render_cli;

/// Compile georeferenced worlds for VANSPR.
#[derive(Parser, Debug)]
#[command(name = "vworld", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Compile a manifest (TOML, docs/manifest.md) into a package.
    Build {
        /// The manifest.
        manifest: PathBuf,
        /// Output package; default build/<name>.vw. With --tiles: the folder of the tile
        /// packages and their index, default build/<name>-tiles.
        #[arg(short, long)]
        out: Option<PathBuf>,
        /// Build the world as a TILES x TILES grid of tile packages and an index
        /// (<name>.vwi) that vanspr fly and vworld render open as the world
        /// (docs/world-format.md, "Tiled worlds"): all of them, one after the other, or
        /// with --tile one tile job, or with --index the index of tiles built.
        #[arg(long, value_name = "TILES")]
        tiles: Option<usize>,
        /// With --tiles: build only this tile (0 to TILES^2 - 1, row-major from the
        /// north-west), as one job of many (a Slurm array task).
        #[arg(long, requires = "tiles", conflicts_with = "index")]
        tile: Option<usize>,
        /// With --tiles: write only the index, once every tile is built.
        #[arg(long, requires = "tiles")]
        index: bool,
        /// With --tiles: build the tiles here one after another (local), or as a Slurm job
        /// array of one tile a task with the index after them (slurm; the folder must be on
        /// a file system the nodes share).
        #[arg(long, requires = "tiles", value_enum, default_value_t = Engine::Local)]
        engine: Engine,
        /// Slurm: tile jobs running at once.
        #[arg(long, default_value_t = 8)]
        slurm_limit: usize,
        /// Slurm: CPUs per tile job (its terrain meshing uses them all).
        #[arg(long, default_value_t = 2)]
        slurm_cpus: u32,
        /// Slurm: memory per tile job, as sbatch --mem takes it.
        #[arg(long, default_value = "8G")]
        slurm_mem: String,
        /// Slurm: time limit per tile job, as sbatch --time takes it.
        #[arg(long, default_value = "2:00:00")]
        slurm_time: String,
        /// Slurm: wait until the tiles and the index are built.
        #[arg(long)]
        wait: bool,
        /// Print nothing but errors.
        #[arg(long)]
        quiet: bool,
    },
    /// Export one terrain level as binary glTF (for Blender or a glTF viewer).
    Export {
        /// The package.
        package: PathBuf,
        /// Output .glb file.
        #[arg(long)]
        gltf: PathBuf,
        /// Level of detail (0 is the coarsest).
        #[arg(long, default_value_t = 0)]
        lod: usize,
    },
    /// Render the view of a camera on a body pose, through the runtime's renderer.
    Render {
        /// The package.
        package: PathBuf,
        /// The camera: a run log's cam0/sensor.yaml (intrinsics, distortion ignored, T_BS).
        #[arg(long)]
        camera: PathBuf,
        /// Body pose: latitude and longitude (degrees), WGS-84 ellipsoidal height (m), and
        /// roll, pitch, yaw (degrees, body in NED).
        #[arg(
            long,
            value_name = "LAT,LON,H,ROLL,PITCH,YAW",
            allow_hyphen_values = true
        )]
        pose: String,
        /// Output gray PNG.
        #[arg(short, long)]
        out: PathBuf,
        /// Also write depth (camera z, metres, NaN where nothing is) as a one-channel EXR.
        #[arg(long)]
        depth: Option<PathBuf>,
        /// Also write the pixel classes as a PNG: sky 0, off-world 64, no imagery 128,
        /// object 192, imagery 255.
        #[arg(long)]
        mask: Option<PathBuf>,
    },
    /// Report a package's version, origin, levels, sources and checksum status.
    Info {
        /// The package.
        package: PathBuf,
        /// Print the metadata as JSON.
        #[arg(long)]
        json: bool,
    },
}

/// Which engine builds a tiled world's tile jobs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum Engine {
    Local,
    Slurm,
}

/// The manifest's world name, and the folder its tiles go to (default build/<name>-tiles).
fn tiles_folder(manifest: &Path, out: Option<&PathBuf>) -> Result<(String, PathBuf)> {
    let text = vanspr_files::read_regular_to_string(manifest)
        .with_context(|| format!("cannot read {}", manifest.display()))?;
    let name = vworld::build::checked_manifest(&text)
        .with_context(|| format!("cannot build {}", manifest.display()))?
        .name;
    let dir = out
        .cloned()
        .unwrap_or_else(|| PathBuf::from("build").join(format!("{name}-tiles")));
    Ok((name, dir))
}

/// `vworld build --tiles G --engine slurm`: a job array of the G^2 tile jobs and the index
/// job after them (`afterok`: an index only over tiles that all built).
fn submit_tiles(
    manifest: &Path,
    grid: usize,
    out: Option<&PathBuf>,
    options: &vanspr_slurm::SlurmOptions,
) -> Result<()> {
    use vanspr_slurm::{sh_quote, submit_array, ArraySpec};
    vworld::share::Share::new(grid, 0)?;
    let (name, dir) = tiles_folder(manifest, out)?;
    std::fs::create_dir_all(&dir).with_context(|| dir.display().to_string())?;
    let quoted = |p: &Path| -> Result<String> {
        Ok(sh_quote(
            &p.canonicalize()
                .with_context(|| p.display().to_string())?
                .display()
                .to_string(),
        ))
    };
    let vworld = quoted(&std::env::current_exe()?)?;
    let (manifest_q, dir_q) = (quoted(manifest)?, quoted(&dir)?);
    let tasks: Vec<usize> = (0..grid * grid).collect();
    let submission = submit_array(
        &ArraySpec {
            name: &format!("vworld-{name}"),
            folder: &dir.join("slurm"),
            task_line: format!("exec {vworld} build {manifest_q} --tiles {grid} --tile \"$VANSPR_TASK\" -o {dir_q} --quiet"),
            tasks: &tasks,
            then_line: format!("exec {vworld} build {manifest_q} --tiles {grid} --index -o {dir_q} --quiet"),
            then_after_success: true,
        },
        options,
    )?;
    println!(
        "{name}: submitted tile array {} and index job {}{}",
        submission.arrays.join(", "),
        submission.collect,
        if options.wait { ", all ended" } else { "" }
    );
    if options.wait {
        let index = dir.join(format!("{name}.vwi"));
        if !index.is_file() {
            anyhow::bail!(
                "the index {} was not written: see {}/slurm/logs",
                index.display(),
                dir.display()
            );
        }
    }
    Ok(())
}

/// `vworld build --tiles G [--tile K | --index]`: tile jobs and their index.
fn build_tiled(
    manifest: &Path,
    grid: usize,
    tile: Option<usize>,
    index_only: bool,
    out: Option<&PathBuf>,
    quiet: bool,
) -> Result<()> {
    let started = std::time::Instant::now();
    let (name, dir) = tiles_folder(manifest, out)?;
    let tiles: Vec<usize> = match (tile, index_only) {
        (Some(k), _) => vec![k],
        (None, true) => vec![],
        (None, false) => (0..grid * grid).collect(),
    };
    for k in &tiles {
        let share = vworld::share::Share::new(grid, *k)?;
        let (path, report) = vworld::tiles::build_tile(manifest, share, &dir, &mut |_| {})
            .with_context(|| format!("cannot build tile {k} of {}", manifest.display()))?;
        if !quiet {
            let [posts, read] = report.elevation_posts;
            println!(
                "built tile {k} of {}: {} (read {read} posts of the {posts}-post elevation grid's source)",
                grid * grid,
                path.display()
            );
        }
    }
    if tile.is_none() {
        let index = vworld::tiles::write_index(&dir, &name, grid)
            .with_context(|| format!("cannot index the tiles in {}", dir.display()))?;
        if !quiet {
            println!(
                "indexed {} tiles of {name:?} in {:.2} s: {}",
                grid * grid,
                started.elapsed().as_secs_f64(),
                index.display()
            );
        }
    }
    Ok(())
}

fn build(manifest: &Path, out: Option<&PathBuf>, quiet: bool) -> Result<()> {
    let started = std::time::Instant::now();
    // A spinner on stderr, drawn only on a terminal and never with --quiet.
    let spinner = if quiet {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new_spinner()
    };
    spinner.enable_steady_tick(std::time::Duration::from_millis(120));
    let result = vworld::build::build(manifest, &mut |step| spinner.set_message(step.to_string()));
    spinner.finish_and_clear();
    let (sections, report) =
        result.with_context(|| format!("cannot build {}", manifest.display()))?;
    let name = sections
        .first()
        .and_then(|s| serde_json::from_slice::<serde_json::Value>(&s.bytes).ok())
        .and_then(|m| m["name"].as_str().map(String::from))
        .unwrap_or_else(|| "world".into());
    let out = out
        .cloned()
        .unwrap_or_else(|| PathBuf::from("build").join(format!("{name}.vw")));
    vanspr_world::package::write(&out, &sections)?;
    if !quiet {
        let mut stdout = std::io::stdout().lock();
        writeln!(
            stdout,
            "built {name:?} in {:.2} s ({} voids filled in the elevation source)",
            started.elapsed().as_secs_f64(),
            report.voids_filled
        )?;
        for (level, (t, e)) in report.triangles.iter().zip(&report.max_error_m).enumerate() {
            writeln!(
                stdout,
                "  terrain level {level}: {t} triangles, max error {e:.3} m at any post"
            )?;
        }
        writeln!(stdout, "package written to {}", out.display())?;
    }
    Ok(())
}

/// ", to WGS-84 by <operation> (accuracy N m)" for a source that took one.
fn operation(op: &Option<vanspr_world::metadata::DatumOperation>) -> String {
    match op {
        Some(op) => format!(
            ", from {} to WGS-84 by {} ({})",
            op.crs,
            op.name,
            op.accuracy_m
                .map_or("accuracy not stated".into(), |a| format!("accuracy {a} m"))
        ),
        None => String::new(),
    }
}

/// The package's metadata for `vworld info --json`, its origin with named fields (the package
/// stores it as [lat, lon, h]).
fn info_json(m: &vanspr_world::metadata::Metadata) -> Result<serde_json::Value> {
    let mut value = serde_json::to_value(m)?;
    value["origin"] = serde_json::json!({
        "lat_deg": m.origin[0],
        "lon_deg": m.origin[1],
        "h_m": m.origin[2],
        "height_datum": "WGS-84 ellipsoid",
    });
    Ok(value)
}

fn info(package: &Path, json: bool) -> Result<()> {
    let world = vanspr_world::World::open(package)?;
    // What a flight pages in as it needs it, info reads whole: it vouches for every checksum.
    world.check_every_page()?;
    let m = &world.metadata;
    let mut stdout = std::io::stdout().lock();
    if json {
        serde_json::to_writer_pretty(&mut stdout, &info_json(m)?)?;
        writeln!(stdout)?;
        return Ok(());
    }
    writeln!(
        stdout,
        "{}: world {:?}, package format {}, checksums ok",
        package.display(),
        m.name,
        m.format_version
    )?;
    writeln!(stdout, "  origin      {:.7} N {:.7} E, {:.2} m (WGS-84 ellipsoidal); local frame NED at the origin", m.origin[0], m.origin[1], m.origin[2])?;
    write_terrain(&mut stdout, m)?;
    write_imagery(&mut stdout, m)?;
    for o in &m.objects {
        let c = o.center_ned_m;
        let texture = o
            .texture_size
            .map(|[w, h]| format!(", texture {w}x{h}"))
            .unwrap_or_default();
        writeln!(stdout, "  object      {} ({}, heading {} deg): base {:.2} m at N {:.1} E {:.1} m, {} triangles{texture}", o.spec.name, o.spec.shape, o.spec.heading_deg, o.base_h_m, c[0], c[1], o.triangles)?;
    }
    for (k, level) in m.map_index.iter().enumerate() {
        writeln!(
            stdout,
            "  map index   level {k}: layer {} at {} m texels, {} features in {} x {} cells of {} m{}; points 1-sigma {:.1} m horizontal, {:.1} m vertical",
            level.layer,
            level.texel_m,
            level.features,
            level.cells[0],
            level.cells[1],
            level.cell_m,
            if level.chunk_count() > 1 {
                format!(" ({} x {} chunks, one an imagery tile)", level.chunks[0], level.chunks[1])
            } else {
                String::new()
            },
            level.sigma_h_m,
            level.sigma_v_m
        )?;
    }
    if m.map_index.is_empty() {
        writeln!(
            stdout,
            "  map index   none (no imagery, or [map_index] levels = 0): no global capture"
        )?;
    }
    if let Some((grid, crc)) = &m.geoid {
        writeln!(
            stdout,
            "  geoid       {grid} (crc32 {crc:08x}); heights converted to the ellipsoid"
        )?;
    }
    Ok(())
}

/// The terrain's extent, each level of detail and the elevation sources.
fn write_terrain(out: &mut impl Write, m: &vanspr_world::metadata::Metadata) -> Result<()> {
    let extent = vanspr_world::metadata::level_0_extent_ne_m(&m.terrain);
    if extent.iter().all(|x| x.is_finite()) {
        writeln!(
            out,
            "  extent      N {:.0} to {:.0} m, E {:.0} to {:.0} m ({:.2} x {:.2} km)",
            extent[0],
            extent[2],
            extent[1],
            extent[3],
            (extent[2] - extent[0]) / 1e3,
            (extent[3] - extent[1]) / 1e3
        )?;
    }
    let levels = m.terrain.iter().map(|t| t.level + 1).max().unwrap_or(0);
    for level in 0..levels {
        let tiles: Vec<_> = m.terrain.iter().filter(|t| t.level == level).collect();
        let surface: usize = tiles.iter().map(|t| t.triangles - t.skirt_triangles).sum();
        let skirts: usize = tiles.iter().map(|t| t.skirt_triangles).sum();
        let measured = tiles.iter().map(|t| t.measured_error_m).fold(0.0, f64::max);
        writeln!(out, "  terrain {level}   bound {:.2} m (measured {measured:.3}), {} tiles, {surface} triangles + {skirts} skirt, skirts {:.1} m deep", tiles[0].max_error_m, tiles.len(), tiles[0].skirt_depth_m)?;
    }
    for s in &m.sources {
        writeln!(out, "  source      {} ({}, {} heights, {}x{} posts, {} voids filled, LE90 {} m, CE90 {} m, crc32 {:08x}){}", s.path, s.kind, s.vertical_datum, s.posts[0], s.posts[1], s.voids_filled, s.le90_m, s.ce90_m, s.crc32, operation(&s.to_wgs84))?;
    }
    Ok(())
}

/// Each imagery layer with its tiles, levels and sources.
fn write_imagery(out: &mut impl Write, m: &vanspr_world::metadata::Metadata) -> Result<()> {
    for (k, layer) in m.imagery_layers.iter().enumerate() {
        let levels: Vec<String> = layer
            .levels
            .iter()
            .map(|(gsd, covered)| format!("{gsd} m ({:.0} % covered)", covered * 100.0))
            .collect();
        let [w, h] = layer.size;
        let [columns, rows] = layer.tiles;
        let side = layer.tile_texels;
        let lattice = if layer.on_origin_lattice() {
            " on the origin's lattice"
        } else {
            ""
        };
        writeln!(
            out,
            "  imagery {k}   {w}x{h} texels in {columns}x{rows} tiles of {side}{lattice}; {}",
            levels.join(", ")
        )?;
        for s in &layer.sources {
            writeln!(
                out,
                "              {} (CE90 {} m{}, crc32 {:08x}): {} texels{}",
                s.source.path.display(),
                s.source.ce90_m.unwrap_or(5.0),
                s.source
                    .acquired
                    .as_ref()
                    .map(|a| format!(", acquired {a}"))
                    .unwrap_or_default(),
                s.crc32,
                s.texels,
                operation(&s.to_wgs84)
            )?;
        }
    }
    Ok(())
}

fn export(package: &Path, gltf: &Path, lod: usize) -> Result<()> {
    vanspr_files::refuse_replacing_inputs(gltf, &[package])?;
    let world = vanspr_world::World::open(package)?;
    let bytes = vworld::gltf_export::export_glb(&world, lod)
        .with_context(|| format!("cannot export {}", package.display()))?;
    vanspr_files::write_atomically(gltf, &bytes)?;
    let triangles: usize = world
        .metadata
        .terrain
        .iter()
        .filter(|t| t.level == lod)
        .map(|t| t.triangles)
        .sum();
    println!(
        "level {lod} written to {} ({triangles} triangles, skirts included)",
        gltf.display()
    );
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Build {
            manifest,
            out,
            tiles: Some(grid),
            tile: None,
            index: false,
            engine: Engine::Slurm,
            slurm_limit,
            slurm_cpus,
            slurm_mem,
            slurm_time,
            wait,
            ..
        } => submit_tiles(
            manifest,
            *grid,
            out.as_ref(),
            &vanspr_slurm::SlurmOptions {
                limit: *slurm_limit,
                cpus_per_task: *slurm_cpus,
                jobs_per_task: 1,
                mem: slurm_mem.clone(),
                time: slurm_time.clone(),
                partition: None,
                extra: vec![],
                wait: *wait,
            },
        ),
        Command::Build {
            manifest,
            out,
            tiles: Some(grid),
            tile,
            index,
            quiet,
            ..
        } => build_tiled(manifest, *grid, *tile, *index, out.as_ref(), *quiet),
        Command::Build {
            manifest,
            out,
            quiet,
            ..
        } => build(manifest, out.as_ref(), *quiet),
        Command::Info { package, json } => info(package, *json),
        Command::Export { package, gltf, lod } => export(package, gltf, *lod),
        Command::Render {
            package,
            camera,
            pose,
            out,
            depth,
            mask,
        } => render_cli::render(
            package,
            camera,
            pose,
            out,
            depth.as_deref(),
            mask.as_deref(),
        ),
    };
    vanspr_files::report::exit_status("vworld", result)
}
