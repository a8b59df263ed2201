//! `make bench-live`: the seed-replica demo run flown as a replay and with `--realtime`, side by
//! side in one session: wall time, endgame, frames used and dropped, frame latency against the
//! frame interval, output age, and whether the two `nav.csv` are the same bytes.

use std::path::Path;
use std::process::Command;

use anyhow::{bail, Context, Result};
use serde_json::json;

const VANSPR: &str = "target/release/vanspr";
const WORLD: &str = "build/range.vw";
const RUNS: &str = "build/bench-live";

pub(crate) fn run(program: &str, args: &[&str]) -> Result<()> {
    let out = Command::new(program)
        .args(args)
        .output()
        .with_context(|| format!("cannot start {program}"))?;
    if !out.status.success() {
        bail!(
            "{program} {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr)
        );
    }
    Ok(())
}

pub(crate) fn summary(dir: &Path) -> Result<serde_json::Value> {
    let path = dir.join("summary.json");
    let text = std::fs::read_to_string(&path).with_context(|| path.display().to_string())?;
    Ok(serde_json::from_str(&text)?)
}

/// `vanspr fly` of the log at `log` over `world` into `out`, quietly, with `extra` options.
pub(crate) fn fly(log: &str, world: &str, out: &str, extra: &[&str]) -> Result<()> {
    let mut args = vec![
        "fly", "--log", log, "--world", world, "--out", out, "--quiet",
    ];
    args.extend_from_slice(extra);
    run(VANSPR, &args)
}

/// The demo's run (seed-replica's tower-00) simulated into `dir` where it is missing: its log.
pub(crate) fn demo_run(dir: &str) -> Result<String> {
    suite_run("scenarios/seed-replica.toml", "tower-00", dir)
}

/// Run `name` of the suite `scenario` simulated into `dir` where it is missing: its log.
pub(crate) fn suite_run(scenario: &str, name: &str, dir: &str) -> Result<String> {
    let log = format!("{dir}/{name}");
    if !Path::new(&log).join("run.toml").exists() {
        run(
            VANSPR,
            &["sim", scenario, "--run", name, "--out", dir, "--quiet"],
        )?;
    }
    Ok(log)
}

/// Build the range world and simulate the demo's run where they are missing, then fly both.
pub fn run_live() -> Result<serde_json::Value> {
    if !Path::new(WORLD).exists() {
        run(
            "target/release/vworld",
            &["build", "worlds/range/range.toml", "-o", WORLD],
        )?;
    }
    let log = demo_run(RUNS)?;
    let (replay, live) = (format!("{RUNS}/replay"), format!("{RUNS}/live"));
    fly(&log, WORLD, &replay, &[])?;
    fly(&log, WORLD, &live, &["--realtime"])?;
    let (r, l) = (summary(Path::new(&replay))?, summary(Path::new(&live))?);
    let same = std::fs::read(Path::new(&replay).join("nav.csv"))?
        == std::fs::read(Path::new(&live).join("nav.csv"))?;
    let served = &l["live"];
    let ms = |v: &serde_json::Value| v.as_f64().map_or("-".to_string(), |x| format!("{x:.1}"));
    println!("the demo run (tower-00), replay beside --realtime, this machine:");
    println!(
        "  wall time            {:>8.2} s   {:>8.2} s",
        r["wall_time_s"].as_f64().unwrap_or(f64::NAN),
        l["wall_time_s"].as_f64().unwrap_or(f64::NAN)
    );
    println!(
        "  endgame (spherical)  {:>8.2} m   {:>8.2} m   nav.csv {}",
        r["endgame"]["spherical_m"].as_f64().unwrap_or(f64::NAN),
        l["endgame"]["spherical_m"].as_f64().unwrap_or(f64::NAN),
        if same { "the same bytes" } else { "differs" }
    );
    println!(
        "  frames used          {:>8}     {:>8}     {} dropped",
        r["frames_used"], l["frames_used"], served["frames_dropped"]
    );
    println!(
        "  frame latency        p50 {} / p95 {} / p99 {} / max {} ms (frame interval {} ms)",
        ms(&served["frame_latency_ms"]["p50"]),
        ms(&served["frame_latency_ms"]["p95"]),
        ms(&served["frame_latency_ms"]["p99"]),
        ms(&served["frame_latency_ms"]["max"]),
        ms(&served["frame_interval_ms"])
    );
    println!(
        "  output age           p50 {} / p99 {} / max {} ms over {} outputs",
        ms(&served["output_age_ms"]["p50"]),
        ms(&served["output_age_ms"]["p99"]),
        ms(&served["output_age_ms"]["max"]),
        served["outputs"]
    );
    Ok(json!({
        "replay": { "wall_time_s": r["wall_time_s"], "endgame": r["endgame"], "frames_used": r["frames_used"] },
        "realtime": { "wall_time_s": l["wall_time_s"], "endgame": l["endgame"], "frames_used": l["frames_used"], "live": served },
        "nav_csv_equal": same,
    }))
}
