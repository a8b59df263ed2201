//! Evaluation of a solution against truth, from files only (`nav.csv`, `states.csv`,
//! `covariance.csv`, `summary.json` and the log's `truth/`), never from filter internals, so
//! any filter that writes the formats of `docs/run-log.md` can be scored the same way.
//!
//! - [`evaluate`]: endgame errors and, at each 1 Hz covariance epoch, the NEES of every
//!   estimated state that truth covers (consider states, never estimated, are left out).
//! - [`html`]: `report.html`, the run's plots.
#![deny(missing_docs)]

pub mod html;
pub mod plot;

use std::path::Path;

use nalgebra::{DMatrix, DVector, UnitQuaternion, Vector3};
use vanspr_geodesy::{Geodetic, LocalTangentFrame};
use vanspr_inertial::attitude::quat_from_rpy;
use vanspr_runlog::solution::{read_nav, NavRow, StatesTable};
use vanspr_runlog::{Error, RunLog, Truth};

/// Errors at one covariance epoch.
#[derive(Clone, Debug, PartialEq)]
pub struct EpochError {
    /// Seconds since the first solution row.
    pub t_s: f64,
    /// NEES over the states that truth covers.
    pub nees: f64,
    /// How many states that is.
    pub dim: usize,
    /// The error (true minus estimate) of each of those states, SI, with its name.
    pub errors: Vec<(String, f64, f64)>,
}

/// A solution scored against truth.
#[derive(Clone, Debug, PartialEq)]
pub struct Evaluation {
    /// Last row's position error north, east, down, metres.
    pub endgame_ned_m: Vector3<f64>,
    /// Per 1 Hz epoch.
    pub epochs: Vec<EpochError>,
}

impl Evaluation {
    /// Horizontal endgame error, metres.
    pub fn horizontal_m(&self) -> f64 {
        self.endgame_ned_m.xy().norm()
    }

    /// Vertical endgame error, metres.
    pub fn vertical_m(&self) -> f64 {
        self.endgame_ned_m.z.abs()
    }

    /// Spherical endgame error, metres.
    pub fn spherical_m(&self) -> f64 {
        self.endgame_ned_m.norm()
    }

    /// The last epoch's error of a state, SI, if it was scored.
    pub fn final_error(&self, state: &str) -> Option<f64> {
        self.epochs
            .last()?
            .errors
            .iter()
            .find(|(n, _, _)| n == state)
            .map(|(_, e, _)| *e)
    }

    /// Each epoch's NEES with the number of states it covers.
    pub fn nees_series(&self) -> Vec<(f64, usize)> {
        self.epochs.iter().map(|e| (e.nees, e.dim)).collect()
    }

    /// Per state: the sum over epochs of (error / sigma)^2, and the number of epochs.
    pub fn normalized_error_sums(&self) -> std::collections::BTreeMap<String, (f64, usize)> {
        let mut sums: std::collections::BTreeMap<String, (f64, usize)> = Default::default();
        for epoch in &self.epochs {
            for (name, error, sigma) in &epoch.errors {
                let e = sums.entry(name.clone()).or_default();
                e.0 += (error / sigma).powi(2);
                e.1 += 1;
            }
        }
        sums
    }

    /// The last epoch's 1-sigma of a state, SI.
    pub fn final_sigma(&self, state: &str) -> Option<f64> {
        self.epochs
            .last()?
            .errors
            .iter()
            .find(|(n, _, _)| n == state)
            .map(|(_, _, s)| *s)
    }
}

fn invalid(path: &Path, message: String) -> Error {
    // The runlog crate's error type carries the file; reuse its constructor through a parse.
    Error::from_message(path, message)
}

fn pose_of(row: &NavRow) -> (Geodetic, Vector3<f64>, UnitQuaternion<f64>) {
    let p = &row.pose;
    let r = p.rpy_deg.map(f64::to_radians);
    (
        Geodetic::from_degrees(p.lat_deg, p.lon_deg, p.h_m),
        p.v_ned_mps,
        quat_from_rpy(r.x, r.y, r.z),
    )
}

/// The true value minus the estimate of one state, SI, where truth has it.
fn state_error(
    name: &str,
    t_ns: i64,
    truth: &Truth,
    row: &NavRow,
    states: &[(String, f64)],
) -> Option<f64> {
    let estimate = |column: &str| {
        states
            .iter()
            .find(|(c, _)| c.split(' ').next() == Some(column))
            .map(|(_, v)| *v)
    };
    let reference = truth.at(t_ns)?;
    let (pos, vel, q) = pose_of(row);
    let true_pos = Geodetic::from_degrees(reference.lat_deg, reference.lon_deg, reference.h_m);
    let r = reference.rpy_deg.map(f64::to_radians);
    let axis = |s: &str| match s.chars().last() {
        Some('n') | Some('x') => Some(0),
        Some('e') | Some('y') => Some(1),
        Some('d') | Some('z') => Some(2),
        _ => None,
    };
    let calibration = truth.calibration.as_ref();
    let bias = truth.imu_errors_at(t_ns);
    match name {
        n if n.starts_with("p_") => Some(LocalTangentFrame::new(pos).ned_of(&true_pos)[axis(n)?]),
        n if n.starts_with("v_") => Some(reference.v_ned_mps[axis(n)?] - vel[axis(n)?]),
        n if n.starts_with("att_") => {
            Some((quat_from_rpy(r.x, r.y, r.z) * q.inverse()).scaled_axis()[axis(n)?])
        }
        n if n.starts_with("ba_") => Some(bias?.ba_mps2[axis(n)?] - estimate(n)?),
        n if n.starts_with("bg_") => Some(bias?.bg_radps[axis(n)?] - estimate(n)?),
        n if n.starts_with("sa_") => {
            Some(calibration?.accel_scale_factor?[axis(n)?] - estimate(n)? * 1e-6)
        }
        n if n.starts_with("sg_") => {
            Some(calibration?.gyro_scale_factor?[axis(n)?] - estimate(n)? * 1e-6)
        }
        "time_offset" => Some(calibration?.timeshift_cam_imu_s? - estimate("time_offset")?),
        "baro_bias" => Some(truth.baro_bias_at(t_ns)? - estimate("baro_bias")?),
        "baro_scale" => Some(calibration?.baro_scale? - estimate("baro_scale")? * 1e-6),
        n if n.starts_with("mount_") => {
            Some((calibration?.camera_mount_rotation_deg?[axis(n)?] - estimate(n)?).to_radians())
        }
        _ => None,
    }
}

/// The states and the consider states the run carried, by name, from its `summary.json`.
fn state_names(summary_path: &Path) -> Result<(Vec<String>, Vec<String>), Error> {
    let summary_text =
        std::fs::read_to_string(summary_path).map_err(|e| invalid(summary_path, e.to_string()))?;
    let summary: serde_json::Value =
        serde_json::from_str(&summary_text).map_err(|e| invalid(summary_path, e.to_string()))?;
    let names_of = |key: &str| -> Vec<String> {
        summary["options"][key]
            .as_array()
            .map(|a| {
                a.iter()
                    .filter_map(|v| v.as_str().map(String::from))
                    .collect()
            })
            .unwrap_or_default()
    };
    Ok((names_of("states"), names_of("consider_states")))
}

/// One epoch's NEES over the `scored` states (index into `names`, error), from the packed
/// upper triangle of its covariance; None where that block is not positive definite.
fn epoch_error(
    names: &[String],
    scored: &[(usize, f64)],
    packed: &[f64],
    t_s: f64,
) -> Option<EpochError> {
    let n = names.len();
    let full = DMatrix::from_fn(n, n, |i, j| {
        let (a, b) = if i <= j { (i, j) } else { (j, i) };
        packed[a * n - a * (a + 1) / 2 + b]
    });
    let p = DMatrix::from_fn(scored.len(), scored.len(), |r, c| {
        full[(scored[r].0, scored[c].0)]
    });
    let e = DVector::from_iterator(scored.len(), scored.iter().map(|(_, e)| *e));
    let chol = p.cholesky()?;
    let nees = e.dot(&chol.solve(&e));
    let errors = scored
        .iter()
        .map(|(i, err)| (names[*i].clone(), *err, full[(*i, *i)].sqrt()))
        .collect();
    Some(EpochError {
        t_s,
        nees,
        dim: scored.len(),
        errors,
    })
}

/// Score the solution in `solution_dir` against the truth of `log`.
pub fn evaluate(log: &RunLog, solution_dir: &Path) -> Result<Evaluation, Error> {
    let truth = log.truth.as_ref().ok_or_else(|| {
        invalid(
            &log.dir.join("truth"),
            "the log has no truth to score against".into(),
        )
    })?;
    let nav = read_nav(&solution_dir.join("nav.csv"))?;
    let states = StatesTable::read(&solution_dir.join("states.csv"))?;
    let covariance = StatesTable::read(&solution_dir.join("covariance.csv"))?;
    let (names, consider) = state_names(&solution_dir.join("summary.json"))?;
    let n = names.len();
    if covariance.columns.len() != n * (n + 1) / 2 {
        return Err(invalid(
            &solution_dir.join("covariance.csv"),
            format!(
                "{} columns for {n} states in summary.json",
                covariance.columns.len()
            ),
        ));
    }
    let last = nav
        .last()
        .ok_or_else(|| invalid(&solution_dir.join("nav.csv"), "no rows".into()))?;
    let (last_pos, _, _) = pose_of(last);
    let reference = truth.at(last.pose.t_ns).ok_or_else(|| {
        invalid(
            &solution_dir.join("nav.csv"),
            "the last row is outside the truth".into(),
        )
    })?;
    let endgame_ned_m = LocalTangentFrame::new(Geodetic::from_degrees(
        reference.lat_deg,
        reference.lon_deg,
        reference.h_m,
    ))
    .ned_of(&last_pos);
    let first_ns = nav.first().map_or(0, |r| r.pose.t_ns);

    let epochs = covariance
        .rows
        .iter()
        .filter_map(|(t_ns, packed)| {
            let row = nav.iter().find(|r| r.pose.t_ns == *t_ns)?;
            let (_, state_row) = states.rows.iter().find(|(t, _)| t == t_ns)?;
            let named: Vec<(String, f64)> = states
                .columns
                .iter()
                .cloned()
                .zip(state_row.iter().copied())
                .collect();
            let scored: Vec<(usize, f64)> = names
                .iter()
                .enumerate()
                .filter(|(_, name)| !consider.contains(name))
                .filter_map(|(i, name)| {
                    state_error(name, *t_ns, truth, row, &named).map(|e| (i, e))
                })
                .collect();
            epoch_error(&names, &scored, packed, (*t_ns - first_ns) as f64 * 1e-9)
        })
        .collect();
    Ok(Evaluation {
        endgame_ned_m,
        epochs,
    })
}
