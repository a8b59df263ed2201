//! Line plots through plotters: inline SVG for `report.html`, PNG (and SVG) for the bench.
//!
//! Text is laid out with one embedded font (DejaVu Sans, `fonts/`, registered for
//! plotters' `ab_glyph` backend), so a plot is the same on every machine and needs no system
//! font stack.

use std::path::Path;
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;

/// The family every plot's text is drawn in: the embedded font.
const FONT: &str = "sans-serif";
/// One plot's size, pixels.
const WIDTH: u32 = 640;
const HEIGHT: u32 = 220;
/// The frame around the plotting area: margin, y-label and x-label areas, pixels.
const MARGIN: u32 = 6;
/// Room on the right for the last tick label.
const RIGHT_MARGIN: u32 = 18;
const Y_LABEL_AREA: u32 = 52;
const X_LABEL_AREA: u32 = 32;

/// One line of a plot.
pub struct Series {
    /// Legend text; empty for no legend entry (the second bound of a band).
    pub label: String,
    /// CSS colour, `#rrggbb` or `#rgb`.
    pub colour: &'static str,
    /// Points; non-finite ones are left out.
    pub points: Vec<(f64, f64)>,
    /// Dashed.
    pub dashed: bool,
}

/// A line plot: its title, axis labels and lines; `equal_axes` keeps metres square (the
/// overhead track).
pub struct Plot<'a> {
    /// Title, above the plot.
    pub title: &'a str,
    /// Horizontal axis label.
    pub x_label: &'a str,
    /// Vertical axis label.
    pub y_label: &'a str,
    /// The lines.
    pub series: &'a [Series],
    /// One metre the same length on both axes.
    pub equal_axes: bool,
}

/// Why a plot could not be drawn or written.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// plotters refused to draw.
    #[error("cannot draw the plot {title:?}: {message}")]
    Draw {
        /// The plot's title.
        title: String,
        /// plotters' reason.
        message: String,
    },
    /// The picture cannot be written.
    #[error("{path}: cannot write the plot")]
    Write {
        /// The file.
        path: std::path::PathBuf,
        /// Why not.
        #[source]
        source: std::io::Error,
    },
}

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The bytes are the font shipped with the crate; a failure here is a broken build.
        let _ = plotters::style::register_font(
            FONT,
            FontStyle::Normal,
            include_bytes!("../fonts/DejaVuSans.ttf"),
        );
    });
}

/// `#rrggbb` or `#rgb` as a colour; grey for anything else.
fn colour(css: &str) -> RGBColor {
    let hex = css.trim_start_matches('#');
    let channel = |s: &str| u8::from_str_radix(s, 16).ok();
    let rgb = match hex.len() {
        6 => (|| {
            Some([
                channel(&hex[0..2])?,
                channel(&hex[2..4])?,
                channel(&hex[4..6])?,
            ])
        })(),
        3 => (|| {
            let twice = |i: usize| channel(&hex[i..i + 1]).map(|c| c * 17);
            Some([twice(0)?, twice(1)?, twice(2)?])
        })(),
        _ => None,
    };
    let [r, g, b] = rgb.unwrap_or([128, 128, 128]);
    RGBColor(r, g, b)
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

impl Plot<'_> {
    /// The axes' ranges: the finite points' extent (a unit span where they have none), and
    /// with `equal_axes` widened about its centre to the plotting area's aspect.
    fn ranges(&self, area_px: (u32, u32)) -> ([f64; 2], [f64; 2]) {
        let (mut x0, mut x1, mut y0, mut y1) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for (x, y) in self
            .series
            .iter()
            .flat_map(|s| s.points.iter())
            .filter(|(x, y)| x.is_finite() && y.is_finite())
        {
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
        // A little headroom, so no line runs along the frame.
        let pad = 0.04 * (y1 - y0);
        (y0, y1) = (y0 - pad, y1 + pad);
        if self.equal_axes {
            let (pw, ph) = (area_px.0.max(1) as f64, area_px.1.max(1) as f64);
            let scale = ((x1 - x0) / pw).max((y1 - y0) / ph);
            let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
            (x0, x1, y0, y1) = (
                cx - scale * pw / 2.0,
                cx + scale * pw / 2.0,
                cy - scale * ph / 2.0,
                cy + scale * ph / 2.0,
            );
        }
        ([x0, x1], [y0, y1])
    }

    /// Draw into `area`: title, axes with five ticks each, the lines, and their legend.
    fn draw<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> Result<(), PlotError> {
        let failed = |e: &dyn std::fmt::Display| PlotError::Draw {
            title: self.title.to_string(),
            message: e.to_string(),
        };
        register_font();
        area.fill(&WHITE).map_err(|e| failed(&e))?;
        let plotting = area
            .titled(self.title, (FONT, 13))
            .map_err(|e| failed(&e))?;
        let (w, h) = plotting.dim_in_pixel();
        let inner = (
            w.saturating_sub(MARGIN + RIGHT_MARGIN + Y_LABEL_AREA),
            h.saturating_sub(2 * MARGIN + X_LABEL_AREA),
        );
        let ([x0, x1], [y0, y1]) = self.ranges(inner);
        let mut chart = ChartBuilder::on(&plotting)
            .margin(MARGIN)
            .margin_right(RIGHT_MARGIN)
            .x_label_area_size(X_LABEL_AREA)
            .y_label_area_size(Y_LABEL_AREA)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| failed(&e))?;
        chart
            .configure_mesh()
            .x_labels(5)
            .y_labels(5)
            .disable_x_mesh()
            .disable_y_mesh()
            .x_label_formatter(&|v| tick(*v))
            .y_label_formatter(&|v| tick(*v))
            .x_desc(self.x_label)
            .y_desc(self.y_label)
            .label_style((FONT, 11))
            .axis_desc_style((FONT, 11))
            .draw()
            .map_err(|e| failed(&e))?;
        if y0 < 0.0 && y1 > 0.0 {
            chart
                .draw_series(LineSeries::new(
                    [(x0, 0.0), (x1, 0.0)],
                    RGBColor(204, 204, 204),
                ))
                .map_err(|e| failed(&e))?;
        }
        let mut labelled = false;
        for series in self.series {
            let style = colour(series.colour).stroke_width(1);
            let points: Vec<(f64, f64)> = series
                .points
                .iter()
                .copied()
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .collect();
            let drawn = if series.dashed {
                chart.draw_series(DashedLineSeries::new(points, 4, 3, style))
            } else {
                chart.draw_series(LineSeries::new(points, style))
            }
            .map_err(|e| failed(&e))?;
            if !series.label.is_empty() {
                labelled = true;
                drawn
                    .label(series.label.as_str())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], style));
            }
        }
        if labelled {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .background_style(WHITE.mix(0.85))
                .border_style(RGBColor(170, 170, 170))
                .label_font((FONT, 11))
                .draw()
                .map_err(|e| failed(&e))?;
        }
        Ok(())
    }
}

/// Draw `plots` one above the other over `root`, and finish it.
fn draw_stacked<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    plots: &[Plot],
) -> Result<(), PlotError> {
    for (plot, area) in plots.iter().zip(root.split_evenly((plots.len().max(1), 1))) {
        plot.draw(&area)?;
    }
    root.present().map_err(|e| PlotError::Draw {
        title: plots.first().map_or("", |p| p.title).to_string(),
        message: e.to_string(),
    })
}

/// The plots stacked one above the other as one SVG document (for inlining in HTML).
pub fn svg(plots: &[Plot]) -> Result<String, PlotError> {
    let mut out = String::new();
    let height = HEIGHT * plots.len().max(1) as u32;
    draw_stacked(
        SVGBackend::with_string(&mut out, (WIDTH, height)).into_drawing_area(),
        plots,
    )?;
    Ok(out)
}

/// The plots stacked one above the other as a PNG at `path`, written atomically.
pub fn write_png(plots: &[Plot], path: &Path) -> Result<(), PlotError> {
    let height = HEIGHT * plots.len().max(1) as u32;
    let mut pixels = vec![0u8; (WIDTH * height * 3) as usize];
    draw_stacked(
        BitMapBackend::with_buffer(&mut pixels, (WIDTH, height)).into_drawing_area(),
        plots,
    )?;
    let written = |source| PlotError::Write {
        path: path.to_path_buf(),
        source,
    };
    let mut png = Vec::new();
    image::RgbImage::from_raw(WIDTH, height, pixels)
        .ok_or_else(|| written(std::io::Error::other("pixel buffer of the wrong size")))?
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .map_err(|e| written(std::io::Error::other(e)))?;
    vanspr_runlog::write_atomically(path, &png).map_err(|e| written(std::io::Error::other(e)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(points: Vec<(f64, f64)>) -> Series {
        Series {
            label: "line".into(),
            colour: "#c0392b",
            points,
            dashed: false,
        }
    }

    #[test]
    fn an_svg_plot_holds_its_title_labels_and_legend_and_leaves_out_non_finite_points() {
        let series = [
            line(vec![(0.0, 1.0), (1.0, f64::NAN), (2.0, 3.0)]),
            Series {
                label: "bound".into(),
                colour: "#bbb",
                points: vec![(0.0, 2.0), (2.0, 2.0)],
                dashed: true,
            },
        ];
        let svg = svg(&[Plot {
            title: "north error",
            x_label: "time from handoff [s]",
            y_label: "m",
            series: &series,
            equal_axes: false,
        }])
        .expect("draws");
        for text in ["north error", "time from handoff [s]", "line", "bound"] {
            assert!(svg.contains(text), "{text} missing");
        }
        assert!(svg.contains("#C0392B") || svg.contains("#c0392b") || svg.contains("192,57,43"));
        assert!(!svg.contains("NaN"));
    }

    #[test]
    fn equal_axes_give_one_metre_the_same_length_both_ways() {
        let series = [line(vec![(0.0, 0.0), (100.0, 10.0)])];
        let plot = Plot {
            title: "track",
            x_label: "east",
            y_label: "north",
            series: &series,
            equal_axes: true,
        };
        let (pw, ph) = (560, 150);
        let ([x0, x1], [y0, y1]) = plot.ranges((pw, ph));
        let (per_px_x, per_px_y) = ((x1 - x0) / pw as f64, (y1 - y0) / ph as f64);
        assert!((per_px_x / per_px_y - 1.0).abs() < 1e-12);
        assert!(x0 <= 0.0 && x1 >= 100.0 && y0 <= 0.0 && y1 >= 10.0);
    }

    #[test]
    fn a_png_of_two_plots_is_written_at_their_size() {
        let dir = tempfile::tempdir().expect("dir");
        let path = dir.path().join("two.png");
        let series = [line(vec![(0.0, 1.0), (1.0, 2.0)])];
        let plot = |title| Plot {
            title,
            x_label: "x",
            y_label: "y",
            series: &series,
            equal_axes: false,
        };
        write_png(&[plot("a"), plot("b")], &path).expect("written");
        let image = image::open(&path).expect("a PNG").to_rgb8();
        assert_eq!(image.dimensions(), (WIDTH, 2 * HEIGHT));
        // The red line is drawn somewhere on the white page.
        assert!(image.pixels().any(|p| p.0 == [192, 57, 43]));
    }

    #[test]
    fn css_colours_parse_in_both_lengths() {
        assert_eq!(colour("#c0392b"), RGBColor(192, 57, 43));
        assert_eq!(colour("#bbb"), RGBColor(187, 187, 187));
        assert_eq!(colour("red"), RGBColor(128, 128, 128));
    }
}
