//! Geoid heights from PROJ's grids (`proj-data`), to turn EGM96 heights into WGS-84
//! ellipsoidal ones: h = H + N.
//!
//! The grid is PROJ's `egm96_15.gtx` (15-minute posts, NGA's WW15MGH values). PROJ 9.1 itself
//! interpolates it bilinearly, which differs from NGA's published check values by up to 6 cm
//! where the geoid curves; NGA's own interpolator fits a bicubic spline, and so does this one:
//! natural cubic splines through a 6 x 6 window of posts, along longitude then latitude. The
//! grid is read from PROJ's data directories; when it is missing the conversion fails rather
//! than shift heights by nothing.

use std::path::{Path, PathBuf};

/// Why a geoid grid cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum GeoidError {
    /// The operating system refused the read.
    #[error("{path}: cannot read it")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The grid is missing or is not a GTX grid.
    #[error("{path}: {message}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

impl GeoidError {
    fn format(path: &Path, message: impl Into<String>) -> Self {
        Self::Format {
            path: path.to_path_buf(),
            message: message.into(),
        }
    }
}

/// A global geoid grid in PROJ's GTX layout.
#[derive(Clone, Debug, PartialEq)]
pub struct GeoidGrid {
    path: PathBuf,
    south_deg: f64,
    west_deg: f64,
    lat_step_deg: f64,
    lon_step_deg: f64,
    rows: usize,
    cols: usize,
    /// Undulations, row 0 the southernmost, metres.
    values: Vec<f32>,
}

const WINDOW: usize = 6;
/// PROJ's file name of the EGM96 grid (15-minute posts).
pub const EGM96_GRID: &str = "egm96_15.gtx";
/// PROJ's file name of the EGM2008 grid (2.5-minute posts).
pub const EGM2008_GRID: &str = "egm08_25.gtx";

/// The directories PROJ reads its grids from, in its own order of preference.
fn proj_data_dirs() -> Vec<PathBuf> {
    let mut dirs: Vec<PathBuf> = ["PROJ_DATA", "PROJ_LIB"]
        .iter()
        .filter_map(std::env::var_os)
        .flat_map(|v| std::env::split_paths(&v).collect::<Vec<_>>())
        .collect();
    dirs.extend(["/usr/share/proj", "/usr/local/share/proj"].map(PathBuf::from));
    dirs
}

/// Natural cubic spline through `ys` at 0, 1, ..., evaluated at `t`.
fn spline(ys: &[f64], t: f64) -> f64 {
    let n = ys.len();
    // Second derivatives from the tridiagonal system (natural ends: zero curvature).
    let mut m = vec![0.0; n];
    let mut c = vec![0.0; n];
    let mut d = vec![0.0; n];
    for i in 1..n - 1 {
        let rhs = 6.0 * (ys[i + 1] - 2.0 * ys[i] + ys[i - 1]);
        let denom = 4.0 - c[i - 1];
        c[i] = 1.0 / denom;
        d[i] = (rhs - d[i - 1]) / denom;
    }
    for i in (1..n - 1).rev() {
        m[i] = d[i] - c[i] * m[i + 1];
    }
    let k = (t.floor() as usize).min(n - 2);
    let u = t - k as f64;
    let (a, b) = (1.0 - u, u);
    a * ys[k] + b * ys[k + 1] + ((a * a * a - a) * m[k] + (b * b * b - b) * m[k + 1]) / 6.0
}

impl GeoidGrid {
    /// PROJ's EGM96 grid, from its data directories.
    pub fn egm96() -> Result<Self, GeoidError> {
        Self::find(EGM96_GRID, "EGM96", &proj_data_dirs())
    }

    /// PROJ's EGM2008 grid, `egm08_25.gtx` (2.5-minute posts; Debian's proj-data does not
    /// ship it: put PROJ's file in a data directory or PROJ_DATA).
    pub fn egm2008() -> Result<Self, GeoidError> {
        Self::find(EGM2008_GRID, "EGM2008", &proj_data_dirs())
    }

    /// The first `file` in `dirs`; a missing grid is an error that says where it was sought.
    pub fn find(file: &str, geoid: &str, dirs: &[PathBuf]) -> Result<Self, GeoidError> {
        match dirs.iter().map(|d| d.join(file)).find(|p| p.is_file()) {
            Some(path) => Self::read_gtx(&path),
            None => Err(GeoidError::format(
                Path::new(file),
                format!("the {geoid} geoid grid is not in any PROJ data directory ({}); install it (scripts/setup.sh installs proj-data, which has EGM96) or set PROJ_DATA. Heights are never shifted without it", dirs.iter().map(|d| d.display().to_string()).collect::<Vec<_>>().join(", ")),
            )),
        }
    }

    /// Read a GTX grid: a 40-byte big-endian header (south, west, steps in degrees; rows,
    /// columns) and rows of f32 from the south.
    pub fn read_gtx(path: &Path) -> Result<Self, GeoidError> {
        let bytes = vanspr_files::read_regular(path).map_err(|source| GeoidError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let f = |i: usize| {
            bytes
                .get(i..i + 8)
                .map(|b| f64::from_be_bytes(b.try_into().unwrap_or([0; 8])))
        };
        let n = |i: usize| {
            bytes
                .get(i..i + 4)
                .map(|b| i32::from_be_bytes(b.try_into().unwrap_or([0; 4])))
        };
        let header = (f(0), f(8), f(16), f(24), n(32), n(36));
        let (
            Some(south_deg),
            Some(west_deg),
            Some(lat_step_deg),
            Some(lon_step_deg),
            Some(rows),
            Some(cols),
        ) = header
        else {
            return Err(GeoidError::format(path, "shorter than a GTX header"));
        };
        let (rows, cols) = (rows.max(0) as usize, cols.max(0) as usize);
        if rows < WINDOW
            || cols < WINDOW
            || bytes.len() != 40 + rows * cols * 4
            || !(lat_step_deg > 0.0 && lon_step_deg > 0.0)
        {
            return Err(GeoidError::format(
                path,
                format!(
                    "not a GTX grid: {rows} x {cols} posts in {} bytes",
                    bytes.len()
                ),
            ));
        }
        let values = bytes[40..]
            .chunks_exact(4)
            .map(|b| f32::from_be_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        Ok(Self {
            path: path.to_path_buf(),
            south_deg,
            west_deg,
            lat_step_deg,
            lon_step_deg,
            rows,
            cols,
            values,
        })
    }

    /// Where the grid was read from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn post(&self, row: usize, col: i64) -> f64 {
        let col = col.rem_euclid(self.cols as i64) as usize;
        self.values[row * self.cols + col] as f64
    }

    /// The geoid's height above the ellipsoid at a point, metres.
    pub fn undulation_m(&self, lat_deg: f64, lon_deg: f64) -> f64 {
        let y = ((lat_deg - self.south_deg) / self.lat_step_deg).clamp(0.0, (self.rows - 1) as f64);
        let x = (lon_deg - self.west_deg).rem_euclid(360.0) / self.lon_step_deg;
        let half = (WINDOW / 2 - 1) as i64;
        let row0 = (y.floor() as i64 - half).clamp(0, (self.rows - WINDOW) as i64) as usize;
        let col0 = x.floor() as i64 - half;
        let along_lon: Vec<f64> = (0..WINDOW)
            .map(|r| {
                let ys: Vec<f64> = (0..WINDOW as i64)
                    .map(|c| self.post(row0 + r, col0 + c))
                    .collect();
                spline(&ys, x - col0 as f64)
            })
            .collect();
        spline(&along_lon, y - row0 as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_spline_through_a_line_is_the_line() {
        let ys: Vec<f64> = (0..6).map(|i| 2.0 * i as f64 - 1.0).collect();
        assert!((spline(&ys, 2.3) - 3.6).abs() < 1e-12);
        assert_eq!(spline(&ys, 4.0), 7.0);
    }

    // NGA's published EGM96 check values (the F477 interpolation test points).
    #[test]
    fn egm96_matches_ngas_check_values_within_5_cm() {
        let grid = GeoidGrid::egm96().expect("proj-data's egm96_15.gtx");
        let checks = [
            (38.628_155, 269.779_155, -31.628),
            (-14.621_217, 305.021_114, -2.969),
            (46.874_319, 102.448_729, -43.575),
            (-23.617_446, 133.874_712, 15.871),
            (38.625_473, 359.999_500, 50.066),
            (-0.466_744, 0.002_300, 17.329),
        ];
        for (lat, lon, expected) in checks {
            let n = grid.undulation_m(lat, lon);
            eprintln!(
                "EGM96 ({lat}, {lon}): {n:.3} m, NGA {expected} m, difference {:.3} m",
                n - expected
            );
            assert!(
                (n - expected).abs() < 0.05,
                "({lat}, {lon}): {n:.3} against NGA's {expected}"
            );
        }
    }

    #[test]
    fn a_missing_grid_is_an_error_not_a_zero() {
        let err = GeoidGrid::read_gtx(Path::new("/nonexistent/egm96_15.gtx")).expect_err("missing");
        assert!(err.to_string().contains("egm96_15.gtx"));
        let empty = tempfile::tempdir().expect("dir");
        let err = GeoidGrid::find(EGM2008_GRID, "EGM2008", &[empty.path().to_path_buf()])
            .expect_err("missing");
        assert!(
            err.to_string().contains("egm08_25.gtx") && err.to_string().contains("never shifted")
        );
    }

    /// A GTX grid written by hand, N = 10 + 0.5 lat - 0.25 lon on 2.5-minute posts, is found in
    /// its directory and interpolated to the plane (a cubic spline through a line is the line).
    #[test]
    fn an_egm2008_style_grid_is_found_and_read_on_its_own_posts() {
        let dir = tempfile::tempdir().expect("dir");
        let step = 2.5 / 60.0;
        let (south, west, rows, cols) = (34.0, -121.0, 49i32, 61i32);
        let mut bytes = Vec::new();
        for v in [south, west, step, step] {
            bytes.extend_from_slice(&f64::to_be_bytes(v));
        }
        bytes.extend_from_slice(&rows.to_be_bytes());
        bytes.extend_from_slice(&cols.to_be_bytes());
        let plane = |lat: f64, lon: f64| 10.0 + 0.5 * lat - 0.25 * lon;
        for r in 0..rows {
            for c in 0..cols {
                let n = plane(south + r as f64 * step, west + c as f64 * step);
                bytes.extend_from_slice(&(n as f32).to_be_bytes());
            }
        }
        std::fs::write(dir.path().join(EGM2008_GRID), bytes).expect("write");
        let grid =
            GeoidGrid::find(EGM2008_GRID, "EGM2008", &[dir.path().to_path_buf()]).expect("found");
        for (lat, lon) in [(35.0, -120.0), (35.013, -120.4321)] {
            let n = grid.undulation_m(lat, lon);
            assert!(
                (n - plane(lat, lon)).abs() < 1e-4,
                "{n} vs {}",
                plane(lat, lon)
            );
        }
    }
}
