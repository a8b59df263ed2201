//! `make bench-lost`: the lost-handoff suite beside its 15 m reference. Each lost
//! run is flown tight (global capture on), and the very same run handed off to 15 m too. Per
//! run: when the capture came (its first accepted update: a fix, or where the lost prior was
//! narrow enough for its view, the predicted render's matches), measured from the first frame
//! the reference run matched (the first frame whose view holds imagery it can use); a fix's
//! error against the truth in its own sigmas, just after it entered the filter; how many fixes
//! were accepted; the endgame of
//! both runs and their ratio; the real-time factor; and the ANEES after the capture.

use std::path::Path;

use anyhow::Context;
use serde_json::{json, Value};
use vanspr_campaign::collect::{mean, p90};
use vanspr_geodesy::{Geodetic, LocalTangentFrame};

use vanspr_runlog::solution::{read_nav, read_updates, NavRow};
use vanspr_runlog::RunLog;

use vanspr_sim::SuiteRun;
use vanspr_world::World;

use crate::suite::{fly_mode, simulate_suite, SuiteLogs, SuiteOptions};

/// The lost suites, each with its reference: approach, then cruise.
pub const SUITES: [(&str, &str, &str); 2] = [
    (
        "approach",
        "scenarios/lost-approach.toml",
        "scenarios/lost-approach-15m.toml",
    ),
    (
        "cruise",
        "scenarios/lost-cruise.toml",
        "scenarios/lost-cruise-15m.toml",
    ),
];

/// The bounds: capture within this long of the first frame over imagery, no fix
/// beyond this many sigmas, endgame within this factor of the reference, at least this
/// real-time factor.
const CAPTURE_WITHIN_S: f64 = 10.0;
const FIX_SIGMAS: f64 = 3.0;
const ENDGAME_FACTOR: f64 = 1.2;
const REAL_TIME_FACTOR: f64 = 3.0;

/// Seconds of a nanosecond stamp.
fn seconds(t_ns: i64) -> f64 {
    t_ns as f64 * 1e-9
}

/// The first accepted capture: its stamp (s), and the solution's largest position error over
/// its sigma on an axis just after it (the first row whose horizontal sigma has fallen below
/// half of what it was before the fix), with that error in metres.
fn capture_consistency(
    run_log: &RunLog,
    rows: &[NavRow],
    fix_t_s: f64,
) -> anyhow::Result<(f64, f64)> {
    let truth = run_log.truth.as_ref().context("the log has no truth")?;
    let horizontal = |r: &NavRow| r.sigma_ned_m.x.max(r.sigma_ned_m.y);
    let before = rows
        .iter()
        .rev()
        .find(|r| seconds(r.pose.t_ns) < fix_t_s)
        .map_or(f64::INFINITY, horizontal);
    let after = rows
        .iter()
        .find(|r| seconds(r.pose.t_ns) >= fix_t_s && horizontal(r) < 0.5 * before)
        .context("no solution row after the fix")?;
    let true_at = truth.at(after.pose.t_ns).context("no truth at the fix")?;
    let frame = LocalTangentFrame::new(Geodetic::from_degrees(
        true_at.lat_deg,
        true_at.lon_deg,
        true_at.h_m,
    ));
    let p = &after.pose;
    let error = -frame.ned_of(&Geodetic::from_degrees(p.lat_deg, p.lon_deg, p.h_m));
    let worst = (0..3)
        .map(|k| error[k].abs() / after.sigma_ned_m[k])
        .fold(0.0, f64::max);
    Ok((worst, error.norm()))
}

/// For each of `level_sets`, the first frame (seconds of log) whose view, at its true pose
/// and within the reach of the capture's rectification (4 heights), lies at least a quarter
/// over cells of the map index's levels in that set that hold features: where the capture has
/// imagery of those levels' scales to match. None for a set no frame lies over. One pass over
/// the frames serves every set (each frame's ground points are the costly part).
fn first_frames_over(
    run_log: &RunLog,
    world: &vanspr_world::World,
    level_sets: &[&[usize]],
) -> Vec<Option<f64>> {
    use vanspr_render::{BodyPose, ViewPose};
    let mut first = vec![None; level_sets.len()];
    let (Some(truth), Some(camera_stream)) = (run_log.truth.as_ref(), run_log.camera.as_ref())
    else {
        return first;
    };
    let sets: Vec<Vec<_>> = level_sets
        .iter()
        .map(|levels| {
            levels
                .iter()
                .filter_map(|&l| world.map_index.get(l))
                .collect()
        })
        .collect();
    let o = world.metadata.origin;
    let local = LocalTangentFrame::new(Geodetic::from_degrees(o[0], o[1], o[2]));
    let camera = camera_stream.sensor.camera();
    let mount = camera_stream.sensor.t_bs;
    for frame in &camera_stream.frames {
        if first
            .iter()
            .zip(&sets)
            .all(|(f, set)| f.is_some() || set.is_empty())
        {
            break;
        }
        let Some(at) = truth.at(frame.t_ns) else {
            continue;
        };
        let body = BodyPose {
            position: Geodetic::from_degrees(at.lat_deg, at.lon_deg, at.h_m),
            rpy_rad: at.rpy_deg.map(f64::to_radians),
        };
        let pose = ViewPose::from_body(&local, &body, &mount.rot_s_to_b, &mount.translation_m);
        let Some(down) = world.terrain_down_at(pose.eye_local_m.x, pose.eye_local_m.y) else {
            continue;
        };
        let reach = vanspr_vision::rectify::MAX_RANGE_PER_HEIGHT * (down - pose.eye_local_m.z);
        let [w, h] = camera.size;
        let mut seen = 0usize;
        let mut over = vec![0usize; sets.len()];
        for v in (0..h).step_by(40) {
            for u in (0..w).step_by(40) {
                let px = nalgebra::Vector2::new(f64::from(u), f64::from(v));
                let Some([n, e]) = vanspr_vision::rectify::ground_point(
                    &camera,
                    &pose.eye_local_m,
                    &pose.rot_cam_to_local,
                    down,
                    &px,
                    reach,
                ) else {
                    continue;
                };
                seen += 1;
                for (count, set) in over.iter_mut().zip(&sets) {
                    *count += usize::from(
                        set.iter()
                            .any(|i| i.in_area([n, e, n, e]).is_ok_and(|f| !f.is_empty())),
                    );
                }
            }
        }
        for (f, count) in first.iter_mut().zip(&over) {
            if f.is_none() && seen > 0 && count * 4 >= seen {
                *f = Some(seconds(frame.t_ns));
            }
        }
    }
    first
}

/// ANEES of the epochs after `from_s` (seconds since the run's first row).
fn anees_after(run_log: &RunLog, out: &Path, from_s: f64) -> anyhow::Result<(f64, usize)> {
    let evaluation = vanspr_report::evaluate(run_log, out)?;
    let after: Vec<_> = evaluation
        .epochs
        .iter()
        .filter(|e| e.t_s > from_s)
        .collect();
    let n = after.len().max(1) as f64;
    Ok((
        after.iter().map(|e| e.nees).sum::<f64>() / n,
        after.first().map_or(0, |e| e.dim),
    ))
}

fn spherical(summary: &Value) -> f64 {
    summary["endgame"]["spherical_m"]
        .as_f64()
        .unwrap_or(f64::NAN)
}

/// Fly both suites (their first `first` runs) and print the table.
pub fn run(lost: &SuiteOptions, reference: &SuiteOptions) -> anyhow::Result<Value> {
    let lost_logs = simulate_suite(lost)?;
    let reference_logs = simulate_suite(reference)?;
    let world = vanspr_world::World::open(&lost_logs.world_path)?;
    println!(
        "lost-handoff suite: {} runs ({}), reference {}",
        lost_logs.runs.len(),
        lost_logs.root.display(),
        reference_logs.root.display()
    );
    print_header();
    let mut rows = Vec::new();
    for (run, twin) in lost_logs.runs.iter().zip(&reference_logs.runs) {
        let suites = Pair {
            lost,
            reference,
            lost_logs: &lost_logs,
            reference_logs: &reference_logs,
        };
        rows.push(fly_pair(&suites, &world, run, twin)?);
    }
    Ok(totals(lost, reference, &rows))
}

/// The two suites, their options and logs.
struct Pair<'a> {
    lost: &'a SuiteOptions,
    reference: &'a SuiteOptions,
    lost_logs: &'a SuiteLogs,
    reference_logs: &'a SuiteLogs,
}

/// The table's header.
fn print_header() {
    println!(
        "{:<22} {:>6} {:>9} {:>9} {:>7} {:>8} {:>7} {:>8} {:>7} {:>6} {:>8} {:>8} {:>6} {:>6} {:>7}",
        "run",
        "lost m",
        "capture s",
        "after s",
        "img s",
        "after i",
        "fine s",
        "after f",
        "fix/sig",
        "fixes",
        "end m",
        "ref m",
        "ratio",
        "rtf",
        "ANEES"
    );
}

/// One lost run and its reference twin flown: its row of the table, printed and returned.
fn fly_pair(p: &Pair, world: &World, run: &SuiteRun, twin: &SuiteRun) -> anyhow::Result<Value> {
    let (lost, reference, lost_logs, reference_logs) =
        (p.lost, p.reference, p.lost_logs, p.reference_logs);
    let log = lost_logs.root.join(&run.name);
    let twin_log = reference_logs.root.join(&twin.name);
    let out = lost_logs.root.join("flown").join(&run.name);
    let twin_out = reference_logs.root.join("flown").join(&twin.name);
    let summary = fly_mode(lost, &lost_logs.world_path, &log, &out, "tight")?;
    let twin_summary = fly_mode(
        reference,
        &reference_logs.world_path,
        &twin_log,
        &twin_out,
        "tight",
    )?;
    let run_log = RunLog::read(&log)?;
    let nav_rows = read_nav(&out.join("nav.csv"))?;
    let first_row_s = nav_rows.first().map_or(0.0, |r| seconds(r.pose.t_ns));
    let reference_first = read_updates(&twin_out.join("updates.csv"))?
        .into_iter()
        .find(|r| r.accepted)
        .map(|r| seconds(r.t_ns));
    let rows_of_run = read_updates(&out.join("updates.csv"))?;
    // Captured: the first accepted update, by a fix or (a lost prior narrow enough for
    // its view) the predicted render's matches.
    let first_accepted = rows_of_run
        .iter()
        .find(|r| r.accepted)
        .map(|r| seconds(r.t_ns));
    let captures: Vec<f64> = rows_of_run
        .iter()
        .filter(|r| r.accepted && vanspr_capture::report::is_capture_reason(&r.reason))
        .map(|r| seconds(r.t_ns))
        .collect();
    let (fix_sigmas, fix_error_m) = match captures.first() {
        Some(t) => {
            let (worst, metres) = capture_consistency(&run_log, &nav_rows, *t)?;
            (Some(worst), Some(metres))
        }
        None => (None, None),
    };
    let capture_s = first_accepted.map(|t| t - first_row_s);
    let after_s = first_accepted.zip(reference_first).map(|(t, r)| t - r);
    // Level 0 is the finest layer's native scale (the range world's 1 m inset); over
    // imagery is over any level's (the 5 m base included).
    let all_levels: Vec<usize> = (0..world.map_index.len()).collect();
    let over = first_frames_over(&run_log, world, &[&[0], &all_levels]);
    let [over_fine_s, over_any_s] = [0, 1].map(|k| over[k].map(|t| t - first_row_s));
    let after_fine_s = capture_s.zip(over_fine_s).map(|(c, f)| c - f);
    let after_any_s = capture_s.zip(over_any_s).map(|(c, f)| c - f);
    let (anees, dim) = anees_after(&run_log, &out, capture_s.unwrap_or(f64::INFINITY))?;
    let (end, reference_end) = (spherical(&summary), spherical(&twin_summary));
    let rtf = summary["real_time_factor"].as_f64().unwrap_or(f64::NAN);
    let lost_by = run.spec.lost_by_m.unwrap_or(f64::NAN);
    let show = |v: Option<f64>, p: usize| v.map_or("-".into(), |x| format!("{x:.p$}"));
    println!(
        "{:<22} {:>6.0} {:>9} {:>9} {:>7} {:>8} {:>7} {:>8} {:>7} {:>6} {:>8.2} {:>8.2} {:>6.2} {:>6.1} {:>7.1}",
        run.name,
        lost_by,
        show(capture_s, 1),
        show(after_s, 1),
        show(over_any_s, 1),
        show(after_any_s, 1),
        show(over_fine_s, 1),
        show(after_fine_s, 1),
        show(fix_sigmas, 2),
        captures.len(),
        end,
        reference_end,
        end / reference_end,
        rtf,
        anees
    );
    Ok(json!({
        "run": run.name,
        "lost_by_m": lost_by,
        "capture_s": capture_s,
        "capture_after_first_reference_match_s": after_s,
        "first_frame_over_imagery_s": over_any_s,
        "capture_after_first_frame_over_imagery_s": after_any_s,
        "first_frame_over_finest_imagery_s": over_fine_s,
        "capture_after_first_frame_over_finest_imagery_s": after_fine_s,
        "fix_error_m": fix_error_m,
        "fix_largest_axis_over_sigma": fix_sigmas,
        "fixes_accepted": captures.len(),
        "endgame_spherical_m": end,
        "reference_endgame_spherical_m": reference_end,
        "endgame_ratio": end / reference_end,
        "real_time_factor": rtf,
        "anees_after_capture": anees,
        "anees_states": dim,
    }))
}

/// The suite's totals against the bounds, printed and returned.
fn totals(lost: &SuiteOptions, reference: &SuiteOptions, rows: &[Value]) -> Value {
    let column = |key: &str| -> Vec<f64> { rows.iter().filter_map(|r| r[key].as_f64()).collect() };
    let captured = rows.iter().filter(|r| r["capture_s"].is_number()).count();
    // Runs that captured more than CAPTURE_WITHIN_S after the moment `key` gives, or never.
    let late_after = |key: &str| {
        rows.iter()
            .filter(|r| r[key].as_f64().is_none_or(|s| s > CAPTURE_WITHIN_S))
            .count()
    };
    let late = late_after("capture_after_first_reference_match_s");
    let late_fine = late_after("capture_after_first_frame_over_finest_imagery_s");
    let late_any = late_after("capture_after_first_frame_over_imagery_s");
    let wrong = column("fix_largest_axis_over_sigma")
        .iter()
        .filter(|s| **s > FIX_SIGMAS)
        .count();
    let ratios = column("endgame_ratio");
    let worse = ratios.iter().filter(|r| **r > ENDGAME_FACTOR).count();
    let slow = column("real_time_factor")
        .iter()
        .filter(|r| **r < REAL_TIME_FACTOR)
        .count();
    let (ends, reference_ends) = (
        column("endgame_spherical_m"),
        column("reference_endgame_spherical_m"),
    );
    println!(
        "captured {captured}/{n}; later than {CAPTURE_WITHIN_S} s after the reference's first match (or never): {late}, after the first frame over imagery: {late_any}, over the finest imagery: {late_fine}; fixes beyond {FIX_SIGMAS} sigma: {wrong}; endgame mean {:.2} m (p90 {:.2}) against the reference's {:.2} m (p90 {:.2}), runs beyond {ENDGAME_FACTOR}x: {worse}; below {REAL_TIME_FACTOR}x real time: {slow}",
        mean(&ends),
        p90(&ends),
        mean(&reference_ends),
        p90(&reference_ends),
        n = rows.len()
    );
    json!({
        "suite": lost.suite.display().to_string(),
        "reference": reference.suite.display().to_string(),
        "runs": rows,
        "captured": captured,
        "late_or_never": late,
        "late_or_never_after_imagery": late_any,
        "late_or_never_after_finest_imagery": late_fine,
        "fixes_beyond_3_sigma": wrong,
        "endgame_mean_m": mean(&ends),
        "endgame_p90_m": p90(&ends),
        "reference_endgame_mean_m": mean(&reference_ends),
        "reference_endgame_p90_m": p90(&reference_ends),
        "runs_beyond_endgame_factor": worse,
        "runs_below_real_time_factor": slow,
    })
}
