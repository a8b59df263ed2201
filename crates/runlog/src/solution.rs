//! The solution files `vanspr fly` writes: `nav.csv`, `states.csv`, `summary.json` and
//! `trajectory.tum`, each written atomically.

use std::path::Path;

use nalgebra::{UnitQuaternion, Vector3};

use crate::csvio::{f, read_all, write_csv};
use crate::error::{Error, ErrorKind};
use crate::streams::{tspi_fields, TruthSample, TSPI_COLUMNS};

const NAV_SIGMA_COLUMNS: [&str; 3] = ["sigma_n [m]", "sigma_e [m]", "sigma_d [m]"];

/// One row of `nav.csv`: the pose and velocity estimate and its 1-sigma position uncertainty.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NavRow {
    /// The estimate, in the columns of `truth/tspi.csv`.
    pub pose: TruthSample,
    /// 1-sigma position uncertainty north, east, down, metres.
    pub sigma_ned_m: Vector3<f64>,
}

fn nav_columns() -> Vec<&'static str> {
    TSPI_COLUMNS
        .iter()
        .chain(&NAV_SIGMA_COLUMNS)
        .copied()
        .collect()
}

/// Write `nav.csv`.
pub fn write_nav(path: &Path, rows: &[NavRow]) -> Result<(), Error> {
    let lines = rows.iter().map(|r| {
        let s = r.sigma_ned_m;
        format!(
            "{},{},{},{},{}",
            r.pose.t_ns,
            tspi_fields(&r.pose),
            f(s.x),
            f(s.y),
            f(s.z)
        )
    });
    write_csv(path, &nav_columns(), lines)
}

/// Read `nav.csv` (for reports and comparisons).
pub fn read_nav(path: &Path) -> Result<Vec<NavRow>, Error> {
    read_all(path, &nav_columns(), |row| {
        let pose = TruthSample {
            t_ns: row.ns(0)?,
            lat_deg: row.f64(1)?,
            lon_deg: row.f64(2)?,
            h_m: row.f64(3)?,
            v_ned_mps: row.vec3(4)?,
            rpy_deg: row.vec3(7)?,
        };
        Ok(NavRow {
            pose,
            sigma_ned_m: row.vec3(10)?,
        })
    })
}

/// `states.csv`: named columns (each with its unit, e.g. `bg_x [deg h^-1]`) after the
/// timestamp, and one row of values per output time.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StatesTable {
    /// Column names with units, not counting the timestamp.
    pub columns: Vec<String>,
    /// (time, values), values in the order of `columns`.
    pub rows: Vec<(i64, Vec<f64>)>,
}

impl StatesTable {
    /// Write the table, checking that every row has one value per column.
    pub fn write(&self, path: &Path) -> Result<(), Error> {
        if let Some((t, bad)) = self
            .rows
            .iter()
            .find(|(_, v)| v.len() != self.columns.len())
        {
            let msg = format!(
                "row at {t} ns has {} values for {} columns",
                bad.len(),
                self.columns.len()
            );
            return Err(Error::new(ErrorKind::Invalid, path, None, msg));
        }
        let columns: Vec<&str> = std::iter::once("#timestamp [ns]")
            .chain(self.columns.iter().map(String::as_str))
            .collect();
        let lines = self.rows.iter().map(|(t, values)| {
            std::iter::once(t.to_string())
                .chain(values.iter().map(|v| f(*v)))
                .collect::<Vec<_>>()
                .join(",")
        });
        write_csv(path, &columns, lines)
    }
}

impl StatesTable {
    /// Read any table whose first column is `#timestamp [ns]` and whose other columns are
    /// numbers (`states.csv`, `covariance.csv`), keeping the column names.
    pub fn read(path: &Path) -> Result<Self, Error> {
        let text = vanspr_files::read_regular_to_string(path).map_err(|e| Error::io(path, e))?;
        let header = text.lines().next().unwrap_or_default();
        let names: Vec<&str> = header.split(',').map(str::trim).collect();
        if names.first() != Some(&"#timestamp [ns]") {
            return Err(Error::new(
                ErrorKind::Header,
                path,
                Some(1),
                format!("the first column must be `#timestamp [ns]`, got `{header}`"),
            ));
        }
        let rows = read_all(path, &names, |row| {
            let values = (1..names.len())
                .map(|i| row.f64(i))
                .collect::<Result<Vec<f64>, Error>>()?;
            Ok((row.ns(0)?, values))
        })?;
        Ok(StatesTable {
            columns: names[1..].iter().map(|s| s.to_string()).collect(),
            rows,
        })
    }
}

/// Write `summary.json` (pretty-printed, keys in the order given).
pub fn write_summary(path: &Path, summary: &serde_json::Value) -> Result<(), Error> {
    let mut text = serde_json::to_string_pretty(summary)
        .map_err(|e| Error::new(ErrorKind::Invalid, path, None, e.to_string()))?;
    text.push('\n');
    crate::write_atomically(path, text.as_bytes())
}

/// One pose of a TUM trajectory: time, the body's position in a local East-North-Up frame at
/// the start, and the body-to-ENU rotation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TumPose {
    /// Time, ns (written as seconds).
    pub t_ns: i64,
    /// Position east, north, up, metres.
    pub p_enu_m: Vector3<f64>,
    /// Rotation from body to ENU.
    pub q_b_to_enu: UnitQuaternion<f64>,
}

/// Write `trajectory.tum`: `timestamp tx ty tz qx qy qz qw`, seconds and metres, space-separated.
pub fn write_tum(path: &Path, poses: &[TumPose]) -> Result<(), Error> {
    let mut text =
        String::from("# timestamp tx ty tz qx qy qz qw (local ENU at the start; body to ENU)\n");
    for p in poses {
        let q = p.q_b_to_enu.as_ref().coords;
        let secs = format!(
            "{}.{:09}",
            p.t_ns.div_euclid(1_000_000_000),
            p.t_ns.rem_euclid(1_000_000_000)
        );
        let fields = [p.p_enu_m.x, p.p_enu_m.y, p.p_enu_m.z, q.x, q.y, q.z, q.w]
            .map(f)
            .join(" ");
        text.push_str(&format!("{secs} {fields}\n"));
    }
    crate::write_atomically(path, text.as_bytes())
}

/// Write the solution's track as `track.kml` (a KML LineString) and `track.geojson` (an RFC
/// 7946 LineString feature), longitude, latitude and height per row. Heights are WGS-84
/// ellipsoidal, as everywhere in VANSPR; KML's "absolute" altitude means above mean sea
/// level, so a KML viewer draws the track higher by the geoid's undulation there (the
/// description says so).
pub fn write_tracks(dir: &Path, name: &str, rows: &[NavRow]) -> Result<(), Error> {
    let coordinates: Vec<[f64; 3]> = rows
        .iter()
        .map(|r| [r.pose.lon_deg, r.pose.lat_deg, r.pose.h_m])
        .collect();
    let escaped = name
        .replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;");
    let mut kml = format!(
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<kml xmlns=\"http://www.opengis.net/kml/2.2\"><Document><name>{escaped}</name><Placemark><name>{escaped}</name><description>VANSPR solution; heights are WGS-84 ellipsoidal, not above sea level</description><LineString><altitudeMode>absolute</altitudeMode><coordinates>\n"
    );
    for c in &coordinates {
        kml.push_str(&format!("{:.9},{:.9},{:.3}\n", c[0], c[1], c[2]));
    }
    kml.push_str("</coordinates></LineString></Placemark></Document></kml>\n");
    crate::write_atomically(&dir.join("track.kml"), kml.as_bytes())?;
    let geojson = serde_json::json!({
        "type": "Feature",
        "properties": { "name": name, "heights": "WGS-84 ellipsoidal, metres" },
        "geometry": { "type": "LineString", "coordinates": coordinates },
    });
    let text = serde_json::to_string(&geojson).map_err(|e| {
        Error::new(
            ErrorKind::Invalid,
            &dir.join("track.geojson"),
            None,
            e.to_string(),
        )
    })? + "\n";
    crate::write_atomically(&dir.join("track.geojson"), text.as_bytes())
}

/// One row of `updates.csv`: what one scheduled frame's update did.
#[derive(Clone, Debug, PartialEq)]
pub struct UpdateRow {
    /// The frame's stamp.
    pub t_ns: i64,
    /// The update kind (`landmarks`, `tight`, `grid`).
    pub mode: String,
    /// Observations or matches offered.
    pub matches: usize,
    /// Inliers used.
    pub inliers: usize,
    /// Joint NIS (NaN when none was computed).
    pub nis: f64,
    /// Its degrees of freedom.
    pub dof: usize,
    /// Whether the state was updated.
    pub accepted: bool,
    /// Why not (empty when accepted).
    pub reason: String,
    /// RMS of the inliers' innovations, pixels.
    pub residual_rms_px: f64,
    /// Size of the position correction, metres.
    pub correction_m: f64,
    /// Whether the filter is flagged as diverged after this frame.
    pub diverged: bool,
}

const UPDATE_COLUMNS: [&str; 11] = [
    "#timestamp [ns]",
    "mode",
    "matches",
    "inliers",
    "nis",
    "dof",
    "accepted",
    "reason",
    "residual_rms [px]",
    "correction [m]",
    "diverged",
];

/// Read `updates.csv` (for reports and benches).
pub fn read_updates(path: &Path) -> Result<Vec<UpdateRow>, Error> {
    read_all(path, &UPDATE_COLUMNS, |row| {
        Ok(UpdateRow {
            t_ns: row.ns(0)?,
            mode: row.text(1)?,
            matches: row.count(2)?,
            inliers: row.count(3)?,
            nis: row.f64_or_nan(4)?,
            dof: row.count(5)?,
            accepted: row.flag(6)?,
            reason: row.any_text(7),
            residual_rms_px: row.f64_or_nan(8)?,
            correction_m: row.f64_or_nan(9)?,
            diverged: row.flag(10)?,
        })
    })
}

/// Write `updates.csv` (reasons have their commas replaced, so every row keeps 11 fields).
pub fn write_updates(path: &Path, rows: &[UpdateRow]) -> Result<(), Error> {
    let lines = rows.iter().map(|r| {
        format!(
            "{},{},{},{},{},{},{},{},{},{},{}",
            r.t_ns,
            r.mode,
            r.matches,
            r.inliers,
            f(r.nis),
            r.dof,
            r.accepted as u8,
            r.reason.replace(',', ";"),
            f(r.residual_rms_px),
            f(r.correction_m),
            r.diverged as u8
        )
    });
    write_csv(path, &UPDATE_COLUMNS, lines)
}
