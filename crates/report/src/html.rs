//! `report.html`: one self-contained page per flown run, from its files: north, east, down and
//! spherical error against time with the filter's 3-sigma bounds, for VANSPR and free inertial;
//! matches and inliers per update; the overhead track; the NEES against its 95 % band.
//!
//! The plots are inline SVG polylines written here: a plotting library (plotters) needs a
//! system font stack to lay out text, and these plots need nothing but lines and labels.

use std::fmt::Write;
use std::path::Path;

use vanspr_geodesy::{Geodetic, LocalTangentFrame};
use vanspr_runlog::solution::{read_nav, NavRow};
use vanspr_runlog::{Error, RunLog};

const WIDTH: f64 = 640.0;
const HEIGHT: f64 = 220.0;
const MARGIN: [f64; 4] = [48.0, 14.0, 22.0, 30.0]; // left, right, top, bottom

/// One line of a plot.
pub struct Series {
    /// Legend text.
    pub label: String,
    /// CSS colour.
    pub colour: &'static str,
    /// Points.
    pub points: Vec<(f64, f64)>,
    /// Dashed.
    pub dashed: bool,
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// An SVG line plot; `equal_axes` keeps metres square (the overhead track).
pub fn svg_plot(
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
    equal_axes: bool,
) -> String {
    let finite = series
        .iter()
        .flat_map(|s| s.points.iter())
        .filter(|(x, y)| x.is_finite() && y.is_finite());
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for (x, y) in finite {
        (x0, x1, y0, y1) = (x0.min(*x), x1.max(*x), y0.min(*y), y1.max(*y));
    }
    if !(x0.is_finite() && y0.is_finite()) {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    if x1 - x0 < 1e-9 {
        x1 = x0 + 1.0;
    }
    if y1 - y0 < 1e-9 {
        (y0, y1) = (y0 - 0.5, y1 + 0.5);
    }
    let (pw, ph) = (
        WIDTH - MARGIN[0] - MARGIN[1],
        HEIGHT - MARGIN[2] - MARGIN[3],
    );
    if equal_axes {
        let scale = ((x1 - x0) / pw).max((y1 - y0) / ph);
        let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        (x0, x1, y0, y1) = (
            cx - scale * pw / 2.0,
            cx + scale * pw / 2.0,
            cy - scale * ph / 2.0,
            cy + scale * ph / 2.0,
        );
    }
    let px = |x: f64| MARGIN[0] + (x - x0) / (x1 - x0) * pw;
    let py = |y: f64| MARGIN[2] + (y1 - y) / (y1 - y0) * ph;
    let mut svg = String::new();
    let _ = write!(
        svg,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{WIDTH}" height="{HEIGHT}" font-family="sans-serif" font-size="11">"#
    );
    let _ = write!(
        svg,
        r##"<rect x="{}" y="{}" width="{pw}" height="{ph}" fill="none" stroke="#999"/>"##,
        MARGIN[0], MARGIN[2]
    );
    let _ = write!(
        svg,
        r#"<text x="{}" y="14" font-weight="bold">{}</text>"#,
        MARGIN[0],
        escape(title)
    );
    for k in 0..=4 {
        let (fx, fy) = (
            x0 + (x1 - x0) * k as f64 / 4.0,
            y0 + (y1 - y0) * k as f64 / 4.0,
        );
        let _ = write!(
            svg,
            r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">{}</text>"#,
            px(fx),
            HEIGHT - 16.0,
            tick(fx)
        );
        let _ = write!(
            svg,
            r#"<text x="{:.1}" y="{:.1}" text-anchor="end">{}</text>"#,
            MARGIN[0] - 4.0,
            py(fy) + 4.0,
            tick(fy)
        );
    }
    if y0 < 0.0 && y1 > 0.0 {
        let _ = write!(
            svg,
            r##"<line x1="{}" x2="{}" y1="{:.1}" y2="{:.1}" stroke="#ccc"/>"##,
            MARGIN[0],
            MARGIN[0] + pw,
            py(0.0),
            py(0.0)
        );
    }
    let _ = write!(
        svg,
        r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">{}</text>"#,
        MARGIN[0] + pw / 2.0,
        HEIGHT - 3.0,
        escape(x_label)
    );
    let _ = write!(
        svg,
        r#"<text x="10" y="{:.1}" transform="rotate(-90 10 {:.1})" text-anchor="middle">{}</text>"#,
        MARGIN[2] + ph / 2.0,
        MARGIN[2] + ph / 2.0,
        escape(y_label)
    );
    for (k, s) in series.iter().enumerate() {
        let mut path = String::new();
        for (x, y) in s
            .points
            .iter()
            .filter(|(x, y)| x.is_finite() && y.is_finite())
        {
            let _ = write!(path, "{:.1},{:.1} ", px(*x), py(*y));
        }
        let dash = if s.dashed {
            r#" stroke-dasharray="4 3""#
        } else {
            ""
        };
        let _ = write!(
            svg,
            r#"<polyline fill="none" stroke="{}" stroke-width="1.3"{dash} points="{}"/>"#,
            s.colour,
            path.trim_end()
        );
        if s.label.is_empty() {
            continue;
        }
        let ly = MARGIN[2] + 12.0 + 13.0 * k as f64;
        let _ = write!(
            svg,
            r#"<line x1="{:.1}" x2="{:.1}" y1="{ly:.1}" y2="{ly:.1}" stroke="{}"{dash}/><text x="{:.1}" y="{:.1}">{}</text>"#,
            WIDTH - 190.0,
            WIDTH - 172.0,
            s.colour,
            WIDTH - 168.0,
            ly + 4.0,
            escape(&s.label)
        );
    }
    svg.push_str("</svg>");
    svg
}

fn tick(v: f64) -> String {
    if v.abs() >= 100.0 || v == 0.0 {
        format!("{v:.0}")
    } else if v.abs() >= 1.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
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

/// Write `report.html` into `solution_dir`, which holds the solution (and, in `free/`, the
/// free-inertial solution flown alongside), for the run `log`.
pub fn write_report(
    log: &RunLog,
    solution_dir: &Path,
    summary: &serde_json::Value,
) -> Result<std::path::PathBuf, Error> {
    let rows = read_nav(&solution_dir.join("nav.csv"))?;
    let free_rows = read_nav(&solution_dir.join("free/nav.csv")).unwrap_or_default();
    let (tight, free) = (errors(&rows, log), errors(&free_rows, log));
    let mut html = String::new();
    let _ = write!(html, "<!doctype html><html><head><meta charset=\"utf-8\"><title>VANSPR: {}</title><style>body{{font-family:sans-serif;max-width:1320px;margin:1em auto}} svg{{margin:4px}} td,th{{padding:2px 10px;text-align:right}}</style></head><body>", escape(&log.run.name));
    let _ = write!(html, "<h1>VANSPR run {}</h1>", escape(&log.run.name));
    let endgame = |key: &str| {
        let e = &summary[key];
        match (
            e["horizontal_m"].as_f64(),
            e["vertical_m"].as_f64(),
            e["spherical_m"].as_f64(),
        ) {
            (Some(h), Some(v), Some(s)) => format!(
                "<td>{h:.2}</td><td>{v:.2}</td><td>{s:.2}</td><td>{:.1}</td>",
                s / 0.3048
            ),
            _ => "<td colspan=4>no truth</td>".into(),
        }
    };
    let _ = write!(html, "<table><tr><th></th><th>horizontal m</th><th>vertical m</th><th>spherical m</th><th>spherical ft</th></tr><tr><th>{}</th>{}</tr><tr><th>free inertial</th>{}</tr></table>", escape(summary["options"]["mode"].as_str().unwrap_or("solution")), endgame("endgame"), endgame("free_inertial_endgame"));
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
    for (axis, name) in ["north", "east", "down"].iter().enumerate() {
        let series = vec![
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
        html.push_str(&svg_plot(
            &format!("{name} error"),
            "time from handoff [s]",
            "m",
            &series,
            false,
        ));
    }
    let spherical = |v: &[(f64, [f64; 3], [f64; 3])]| {
        v.iter()
            .map(|(t, e, _)| (*t, (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt()))
            .collect()
    };
    html.push_str(&svg_plot(
        "spherical error",
        "time from handoff [s]",
        "m",
        &[
            Series {
                label: "VANSPR".into(),
                colour: "#c0392b",
                points: spherical(&tight),
                dashed: false,
            },
            Series {
                label: "free inertial".into(),
                colour: "#2c3e50",
                points: spherical(&free),
                dashed: false,
            },
        ],
        false,
    ));

    let t0 = log.run.init.timestamp_ns;
    if let Ok(text) = std::fs::read_to_string(solution_dir.join("updates.csv")) {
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
        html.push_str(&svg_plot(
            "matches per frame",
            "time from handoff [s]",
            "count",
            &[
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
            ],
            false,
        ));
    }
    if let Some(truth) = &log.truth {
        if let Some(first) = truth.tspi.first() {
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
            let series = vec![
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
                    points: of(&rows),
                    dashed: false,
                },
                Series {
                    label: "free inertial".into(),
                    colour: "#2c3e50",
                    points: of(&free_rows),
                    dashed: true,
                },
            ];
            html.push_str(&svg_plot(
                "overhead track",
                "east of the start [m]",
                "north [m]",
                &series,
                true,
            ));
        }
    }
    if let Ok(evaluation) = crate::evaluate(log, solution_dir) {
        if let Some(first) = evaluation.epochs.first() {
            let (lo, hi) = (
                vanspr_ukf::chi_square_quantile(0.025, first.dim as f64),
                vanspr_ukf::chi_square_quantile(0.975, first.dim as f64),
            );
            let t = |e: &crate::EpochError| e.t_s;
            let series = vec![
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
            html.push_str(&svg_plot(
                "NEES at the 1 Hz covariance epochs",
                "time from handoff [s]",
                "NEES",
                &series,
                false,
            ));
        }
    }
    if let Ok(entries) = std::fs::read_dir(solution_dir.join("diagnostics")) {
        let mut pictures: Vec<String> = entries
            .filter_map(|e| e.ok()?.file_name().into_string().ok())
            .filter(|n| n.ends_with(".png"))
            .collect();
        pictures.sort_by_key(|n| n.trim_end_matches(".png").parse::<i64>().unwrap_or(0));
        if !pictures.is_empty() {
            html.push_str("<h2>Frames and renders</h2><p>Real frame | render at the predicted pose; inliers green, rejected matches red.</p>");
            for p in pictures {
                let t =
                    (p.trim_end_matches(".png").parse::<i64>().unwrap_or(t0) - t0) as f64 * 1e-9;
                let _ = write!(html, "<figure><img src=\"diagnostics/{p}\" width=\"1280\"><figcaption>t = {t:.1} s</figcaption></figure>");
            }
        }
    }
    html.push_str("</body></html>\n");
    let path = solution_dir.join("report.html");
    vanspr_runlog::write_atomically(&path, html.as_bytes())?;
    Ok(path)
}
