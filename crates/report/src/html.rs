//! `report.html`: one self-contained page per flown run, from its files: north, east, down and
//! spherical error against time with the filter's 3-sigma bounds, for VANSPR and free inertial;
//! matches and inliers per update; the overhead track; the NEES against its 95 % band; the
//! diagnostic frames. The plots are inline SVG drawn by plotters (`crate::plot`).

use std::fmt::Write;
use std::path::Path;

use vanspr_geodesy::{Geodetic, LocalTangentFrame};
use vanspr_runlog::solution::{read_nav, NavRow};
use vanspr_runlog::RunLog;

use crate::plot::{svg, Plot, PlotError, Series};

/// Why `report.html` could not be written.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// The solution's files cannot be read.
    #[error("cannot read the solution")]
    Read(#[source] vanspr_runlog::Error),
    /// A plot cannot be drawn.
    #[error(transparent)]
    Plot(#[from] PlotError),
    /// The page cannot be written.
    #[error("cannot write the report")]
    Write(#[source] vanspr_runlog::Error),
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// One plot of lines against time from the handoff, as inline SVG.
fn time_plot(title: &str, y_label: &str, series: &[Series]) -> Result<String, PlotError> {
    svg(&[Plot {
        title,
        x_label: "time from handoff [s]",
        y_label,
        series,
        equal_axes: false,
    }])
}

/// North, east, down errors (truth minus estimate, metres) and sigmas of each solution row
/// that truth covers, with its time from the start.
fn errors(rows: &[NavRow], log: &RunLog) -> Vec<(f64, [f64; 3], [f64; 3])> {
    let Some(truth) = &log.truth else {
        return Vec::new();
    };
    let t0 = log.run.init.timestamp_ns;
    rows.iter()
        .filter_map(|r| {
            let reference = truth.at(r.pose.t_ns)?;
            let est = Geodetic::from_degrees(r.pose.lat_deg, r.pose.lon_deg, r.pose.h_m);
            let e = LocalTangentFrame::new(est).ned_of(&Geodetic::from_degrees(
                reference.lat_deg,
                reference.lon_deg,
                reference.h_m,
            ));
            Some((
                (r.pose.t_ns - t0) as f64 * 1e-9,
                [e.x, e.y, e.z],
                [r.sigma_ned_m.x, r.sigma_ned_m.y, r.sigma_ned_m.z],
            ))
        })
        .collect()
}

/// The run's endgame against free inertial, and how many frames it used how fast.
fn summary_section(log: &RunLog, summary: &serde_json::Value) -> String {
    let mut html = String::new();
    let _ = write!(html, "<h1>VANSPR run {}</h1>", escape(&log.run.name));
    let cell =
        |v: Option<f64>| v.map_or_else(|| "<td>-</td>".to_string(), |v| format!("<td>{v:.2}</td>"));
    let endgame = |key: &str| {
        let e = &summary[key];
        match (
            e["horizontal_m"].as_f64(),
            e["vertical_m"].as_f64(),
            e["spherical_m"].as_f64(),
        ) {
            (Some(h), Some(v), Some(s)) => format!(
                "<td>{h:.2}</td>{}{}<td>{v:.2}</td><td>{s:.2}</td><td>{:.1}</td>",
                cell(e["along_track_m"].as_f64()),
                cell(e["cross_track_m"].as_f64()),
                s / 0.3048
            ),
            _ => "<td colspan=6>no truth</td>".into(),
        }
    };
    // A row of along-track, cross-track and vertical figures, where the summary has them.
    let component_row = |label: &str, e: &serde_json::Value| {
        if e.is_object() {
            format!(
                "<tr><th>{label}</th><td></td>{}{}{}<td></td><td></td></tr>",
                cell(e["along_track_m"].as_f64()),
                cell(e["cross_track_m"].as_f64()),
                cell(e["vertical_m"].as_f64())
            )
        } else {
            String::new()
        }
    };
    let floor_row = component_row(
        "floor (map shift, terrain bias, v &sigma;<sub>&tau;</sub>)",
        &summary["endgame_floor"],
    );
    let sigma_row = component_row("the filter's own 1&sigma;", &summary["endgame_sigma"]);
    let _ = write!(html, "<table><tr><th></th><th>horizontal m</th><th>along track m</th><th>cross track m</th><th>vertical m</th><th>spherical m</th><th>spherical ft</th></tr><tr><th>{}</th>{}</tr><tr><th>free inertial</th>{}</tr>{sigma_row}{floor_row}</table>", escape(summary["options"]["mode"].as_str().unwrap_or("solution")), endgame("endgame"), endgame("free_inertial_endgame"));
    let _ = write!(
        html,
        "<p>{} of {} frames used; {:.1} s of log in {:.1} s ({:.1}x real time); git {}</p>",
        summary["frames_used"],
        summary["frames_offered"],
        summary["duration_s"].as_f64().unwrap_or(f64::NAN),
        summary["wall_time_s"].as_f64().unwrap_or(f64::NAN),
        summary["real_time_factor"].as_f64().unwrap_or(f64::NAN),
        escape(summary["git_hash"].as_str().unwrap_or("?"))
    );
    html
}

type Errors = [(f64, [f64; 3], [f64; 3])];

/// North, east and down error with the filter's 3-sigma bounds, and the spherical error,
/// against free inertial's.
fn error_plots(tight: &Errors, free: &Errors) -> Result<String, PlotError> {
    let mut html = String::new();
    for (axis, name) in ["north", "east", "down"].iter().enumerate() {
        let series = [
            Series {
                label: "VANSPR error".into(),
                colour: "#c0392b",
                points: tight.iter().map(|(t, e, _)| (*t, e[axis])).collect(),
                dashed: false,
            },
            Series {
                label: "VANSPR +-3 sigma".into(),
                colour: "#e6a09a",
                points: tight.iter().map(|(t, _, s)| (*t, 3.0 * s[axis])).collect(),
                dashed: true,
            },
            Series {
                label: "".into(),
                colour: "#e6a09a",
                points: tight.iter().map(|(t, _, s)| (*t, -3.0 * s[axis])).collect(),
                dashed: true,
            },
            Series {
                label: "free inertial error".into(),
                colour: "#2c3e50",
                points: free.iter().map(|(t, e, _)| (*t, e[axis])).collect(),
                dashed: false,
            },
        ];
        html.push_str(&time_plot(&format!("{name} error"), "m", &series)?);
    }
    let spherical = |v: &Errors| {
        v.iter()
            .map(|(t, e, _)| (*t, (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt()))
            .collect()
    };
    let series = [
        Series {
            label: "VANSPR".into(),
            colour: "#c0392b",
            points: spherical(tight),
            dashed: false,
        },
        Series {
            label: "free inertial".into(),
            colour: "#2c3e50",
            points: spherical(free),
            dashed: false,
        },
    ];
    html.push_str(&time_plot("spherical error", "m", &series)?);
    Ok(html)
}

/// Matches and inliers used per frame, from `updates.csv` (nothing without one).
fn matches_plot(log: &RunLog, solution_dir: &Path) -> Result<String, PlotError> {
    let Ok(text) = std::fs::read_to_string(solution_dir.join("updates.csv")) else {
        return Ok(String::new());
    };
    let t0 = log.run.init.timestamp_ns;
    let parsed: Vec<(f64, f64, f64)> = text
        .lines()
        .skip(1)
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            Some((
                (f.first()?.parse::<i64>().ok()? - t0) as f64 * 1e-9,
                f.get(2)?.parse().ok()?,
                f.get(3)?.parse().ok()?,
            ))
        })
        .collect();
    let series = [
        Series {
            label: "matches".into(),
            colour: "#7f8c8d",
            points: parsed.iter().map(|p| (p.0, p.1)).collect(),
            dashed: false,
        },
        Series {
            label: "inliers used".into(),
            colour: "#27ae60",
            points: parsed.iter().map(|p| (p.0, p.2)).collect(),
            dashed: false,
        },
    ];
    time_plot("matches per frame", "count", &series)
}

/// A live run's latencies (nothing for a replay): each frame's, from its delivery to its
/// update applied (`latency.csv`), beside one frame interval; each output's age when sent
/// (`live.csv`), beside the 50 ms an autopilot's fusion tolerates.
fn live_plots(
    log: &RunLog,
    solution_dir: &Path,
    summary: &serde_json::Value,
) -> Result<String, PlotError> {
    let (Ok(latency), Ok(live)) = (
        std::fs::read_to_string(solution_dir.join("latency.csv")),
        std::fs::read_to_string(solution_dir.join("live.csv")),
    ) else {
        return Ok(String::new());
    };
    let t0 = log.run.init.timestamp_ns;
    // (time after the handoff [s], the value in column `column`) of each row that has one.
    let column = |text: &str, column: usize| -> Vec<(f64, f64)> {
        text.lines()
            .filter(|l| !l.starts_with('#'))
            .filter_map(|l| {
                let f: Vec<&str> = l.split(',').collect();
                Some((
                    (f.first()?.parse::<i64>().ok()? - t0) as f64 * 1e-9,
                    f.get(column)?.parse().ok()?,
                ))
            })
            .collect()
    };
    let frames = column(&latency, 3);
    let ages = column(&live, 16);
    let span = |points: &[(f64, f64)]| {
        let first = points.first().map_or(0.0, |p| p.0);
        let last = points.last().map_or(1.0, |p| p.0);
        vec![(first, 0.0), (last, 0.0)]
    };
    let level = |points: &[(f64, f64)], value: f64| -> Vec<(f64, f64)> {
        span(points).into_iter().map(|(t, _)| (t, value)).collect()
    };
    let interval_ms = summary["live"]["frame_interval_ms"].as_f64();
    let mut frame_series = vec![Series {
        label: "frame latency".into(),
        colour: "#2980b9",
        points: frames.clone(),
        dashed: false,
    }];
    if let Some(interval) = interval_ms {
        frame_series.push(Series {
            label: "one frame interval".into(),
            colour: "#c0392b",
            points: level(&frames, interval),
            dashed: true,
        });
    }
    let age_series = [
        Series {
            label: "output age when sent".into(),
            colour: "#27ae60",
            points: ages.clone(),
            dashed: false,
        },
        Series {
            label: "50 ms".into(),
            colour: "#c0392b",
            points: level(&ages, 50.0),
            dashed: true,
        },
    ];
    Ok(time_plot(
        "live: frame latency, delivery to update",
        "ms",
        &frame_series,
    )? + &time_plot("live: output age", "ms", &age_series)?)
}

/// The overhead track of truth, the solution and free inertial, metres east and north of
/// truth's start (nothing without truth).
fn track_plot(log: &RunLog, rows: &[NavRow], free_rows: &[NavRow]) -> Result<String, PlotError> {
    let Some(truth) = &log.truth else {
        return Ok(String::new());
    };
    let Some(first) = truth.tspi.first() else {
        return Ok(String::new());
    };
    let frame = LocalTangentFrame::new(Geodetic::from_degrees(
        first.lat_deg,
        first.lon_deg,
        first.h_m,
    ));
    let track = |points: Vec<(f64, f64, f64)>| {
        points
            .iter()
            .map(|(lat, lon, h)| frame.ned_of(&Geodetic::from_degrees(*lat, *lon, *h)))
            .map(|p| (p.y, p.x))
            .collect::<Vec<_>>()
    };
    let of = |rows: &[NavRow]| {
        track(
            rows.iter()
                .map(|r| (r.pose.lat_deg, r.pose.lon_deg, r.pose.h_m))
                .collect(),
        )
    };
    let series = [
        Series {
            label: "truth".into(),
            colour: "#27ae60",
            points: track(
                truth
                    .tspi
                    .iter()
                    .map(|t| (t.lat_deg, t.lon_deg, t.h_m))
                    .collect(),
            ),
            dashed: false,
        },
        Series {
            label: "VANSPR".into(),
            colour: "#c0392b",
            points: of(rows),
            dashed: false,
        },
        Series {
            label: "free inertial".into(),
            colour: "#2c3e50",
            points: of(free_rows),
            dashed: true,
        },
    ];
    svg(&[Plot {
        title: "overhead track",
        x_label: "east of the start [m]",
        y_label: "north [m]",
        series: &series,
        equal_axes: true,
    }])
}

/// The NEES at the 1 Hz covariance epochs against one run's 95 % band (nothing without
/// truth).
fn nees_plot(log: &RunLog, solution_dir: &Path) -> Result<String, PlotError> {
    let Ok(evaluation) = crate::evaluate(log, solution_dir) else {
        return Ok(String::new());
    };
    let Some(first) = evaluation.epochs.first() else {
        return Ok(String::new());
    };
    let (lo, hi) = (
        vanspr_ukf::chi_square_quantile(0.025, first.dim as f64),
        vanspr_ukf::chi_square_quantile(0.975, first.dim as f64),
    );
    let t = |e: &crate::EpochError| e.t_s;
    let series = [
        Series {
            label: format!("NEES ({} states)", first.dim),
            colour: "#8e44ad",
            points: evaluation.epochs.iter().map(|e| (t(e), e.nees)).collect(),
            dashed: false,
        },
        Series {
            label: "95 % band of one run".into(),
            colour: "#bbb",
            points: evaluation.epochs.iter().map(|e| (t(e), hi)).collect(),
            dashed: true,
        },
        Series {
            label: "".into(),
            colour: "#bbb",
            points: evaluation.epochs.iter().map(|e| (t(e), lo)).collect(),
            dashed: true,
        },
    ];
    time_plot("NEES at the 1 Hz covariance epochs", "NEES", &series)
}

/// The diagnostic pictures (frame | render) in time order.
fn frames_section(log: &RunLog, solution_dir: &Path) -> String {
    let Ok(entries) = std::fs::read_dir(solution_dir.join("diagnostics")) else {
        return String::new();
    };
    let mut pictures: Vec<String> = entries
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter(|n| n.ends_with(".png"))
        .collect();
    pictures.sort_by_key(|n| n.trim_end_matches(".png").parse::<i64>().unwrap_or(0));
    if pictures.is_empty() {
        return String::new();
    }
    let t0 = log.run.init.timestamp_ns;
    let mut html = String::from("<h2>Frames and renders</h2><p>Real frame | render at the predicted pose; inliers green, rejected matches red.</p>");
    for p in pictures {
        let t = (p.trim_end_matches(".png").parse::<i64>().unwrap_or(t0) - t0) as f64 * 1e-9;
        let _ = write!(html, "<figure><img src=\"diagnostics/{p}\" width=\"1280\"><figcaption>t = {t:.1} s</figcaption></figure>");
    }
    html
}

/// Write `report.html` into `solution_dir`, which holds the solution (and, in `free/`, the
/// free-inertial solution flown alongside), for the run `log`.
pub fn write_report(
    log: &RunLog,
    solution_dir: &Path,
    summary: &serde_json::Value,
) -> Result<std::path::PathBuf, ReportError> {
    let rows = read_nav(&solution_dir.join("nav.csv")).map_err(ReportError::Read)?;
    let free_rows = read_nav(&solution_dir.join("free/nav.csv")).unwrap_or_default();
    let (tight, free) = (errors(&rows, log), errors(&free_rows, log));
    let mut html = String::new();
    let _ = write!(html, "<!doctype html><html><head><meta charset=\"utf-8\"><title>VANSPR: {}</title><style>body{{font-family:sans-serif;max-width:1320px;margin:1em auto}} svg{{margin:4px}} td,th{{padding:2px 10px;text-align:right}}</style></head><body>", escape(&log.run.name));
    html.push_str(&summary_section(log, summary));
    html.push_str(&error_plots(&tight, &free)?);
    html.push_str(&matches_plot(log, solution_dir)?);
    html.push_str(&live_plots(log, solution_dir, summary)?);
    html.push_str(&track_plot(log, &rows, &free_rows)?);
    html.push_str(&nees_plot(log, solution_dir)?);
    html.push_str(&frames_section(log, solution_dir));
    html.push_str("</body></html>\n");
    let path = solution_dir.join("report.html");
    vanspr_runlog::write_atomically(&path, html.as_bytes()).map_err(ReportError::Write)?;
    Ok(path)
}
