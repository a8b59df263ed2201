//! Collects the filter's output at each step and writes the solution files of
//! `docs/run-log.md`: nav.csv, states.csv, summary.json and trajectory.tum.

use std::path::Path;

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use serde_json::json;
use vanspr_geodesy::{rot_ecef_to_ned, Geodetic, LocalTangentFrame};
use vanspr_inertial::attitude::rpy_deg_from_quat;
use vanspr_runlog::solution::{self, NavRow, StatesTable, TumPose};
use vanspr_runlog::{Truth, TruthSample};
use vanspr_ukf::{StateLayout, Ukf};

use crate::FlightError;

/// The solution as it grows, one entry per filter step.
pub struct SolutionRecorder {
    layout: StateLayout,
    start: LocalTangentFrame,
    nav: Vec<NavRow>,
    states: StatesTable,
    covariance: StatesTable,
    tum: Vec<TumPose>,
}

/// Endgame error against truth, metres.
#[derive(Clone, Copy, Debug)]
pub struct Endgame {
    /// North/east distance.
    pub horizontal_m: f64,
    /// Height difference, unsigned.
    pub vertical_m: f64,
    /// Distance.
    pub spherical_m: f64,
    /// The horizontal error along the true track (positive ahead of the truth) and across it
    /// (positive right of it); None where the truth moves under 0.5 m/s over the ground.
    pub along_cross_m: Option<[f64; 2]>,
}

/// Below this ground speed the track has no direction to split the error along.
const MIN_TRACK_SPEED_MPS: f64 = 0.5;

impl Endgame {
    /// As `summary.json` gives it.
    pub fn json(&self) -> serde_json::Value {
        let [along, cross] = self
            .along_cross_m
            .map_or([None, None], |[a, c]| [Some(a), Some(c)]);
        json!({
            "horizontal_m": self.horizontal_m,
            "vertical_m": self.vertical_m,
            "spherical_m": self.spherical_m,
            "along_track_m": along,
            "cross_track_m": cross,
        })
    }
}

/// Error of one solution row against the reference at the same time.
pub fn endgame_error(row: &NavRow, truth: &Truth) -> Option<Endgame> {
    let reference: TruthSample = truth.at(row.pose.t_ns)?;
    let frame = LocalTangentFrame::new(Geodetic::from_degrees(
        reference.lat_deg,
        reference.lon_deg,
        reference.h_m,
    ));
    let e = frame.ned_of(&Geodetic::from_degrees(
        row.pose.lat_deg,
        row.pose.lon_deg,
        row.pose.h_m,
    ));
    let v = reference.v_ned_mps.xy();
    let along_cross_m = (v.norm() >= MIN_TRACK_SPEED_MPS).then(|| {
        let along = v / v.norm();
        [e.xy().dot(&along), along.x * e.y - along.y * e.x]
    });
    Some(Endgame {
        horizontal_m: e.xy().norm(),
        vertical_m: e.z.abs(),
        spherical_m: e.norm(),
        along_cross_m,
    })
}

/// ENU axes from NED axes.
fn rot_ned_to_enu() -> Matrix3<f64> {
    Matrix3::new(0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, -1.0)
}

impl SolutionRecorder {
    /// A recorder whose TUM frame is ENU at `start`.
    pub fn new(layout: &StateLayout, start: Geodetic) -> Self {
        let describe = layout.describe();
        let mut columns: Vec<String> = Vec::new();
        for (i, d) in describe.iter().enumerate() {
            if !(StateLayout::POS..StateLayout::POS + 3).contains(&i)
                && !(StateLayout::ATT..StateLayout::ATT + 3).contains(&i)
            {
                columns.push(d.column(""));
            }
        }
        columns.extend(describe.iter().skip(3).map(|d| d.column("sigma_")));
        let n = layout.dim();
        let covariance_columns = (0..n)
            .flat_map(|i| (i..n).map(move |j| format!("P_{i}_{j}")))
            .collect();
        Self {
            layout: layout.clone(),
            start: LocalTangentFrame::new(start),
            nav: vec![],
            states: StatesTable {
                columns,
                rows: vec![],
            },
            covariance: StatesTable {
                columns: covariance_columns,
                rows: vec![],
            },
            tum: vec![],
        }
    }

    /// Record the filter's current estimate.
    pub fn record(&mut self, ukf: &Ukf) {
        let mean = ukf.mean();
        let cov = ukf.covariance();
        let nav = &mean.nav;
        let sigma = |i: usize| cov[(i, i)].max(0.0).sqrt();
        let pose = TruthSample {
            t_ns: nav.t_ns,
            lat_deg: nav.pos.lat_deg(),
            lon_deg: nav.pos.lon_deg(),
            h_m: nav.pos.h_m,
            v_ned_mps: nav.v_ned_mps,
            rpy_deg: rpy_deg_from_quat(&nav.q_b_to_n),
        };
        self.nav.push(NavRow {
            pose,
            sigma_ned_m: Vector3::new(sigma(0), sigma(1), sigma(2)),
        });

        // The full covariance once a second (the first record at or after each whole second of
        // the run), for NEES against truth.
        let first_ns = self.nav.first().map_or(nav.t_ns, |r| r.pose.t_ns);
        let second = (nav.t_ns - first_ns).div_euclid(1_000_000_000);
        let last_second = self
            .covariance
            .rows
            .last()
            .map(|(t, _)| (t - first_ns).div_euclid(1_000_000_000));
        if last_second.is_none_or(|s| second > s) {
            let n = self.layout.dim();
            self.covariance.rows.push((
                nav.t_ns,
                (0..n)
                    .flat_map(|i| (i..n).map(move |j| (i, j)))
                    .map(|(i, j)| cov[(i, j)])
                    .collect(),
            ));
        }

        let describe = self.layout.describe();
        let values = (0..self.layout.dim()).filter_map(|i| {
            mean.value_of(&self.layout, i)
                .map(|v| v * describe[i].scale)
        });
        let sigmas = (3..self.layout.dim()).map(|i| sigma(i) * describe[i].scale);
        self.states
            .rows
            .push((nav.t_ns, values.chain(sigmas).collect()));

        let rot_n_to_start = self.start.rot_ecef_to_ned()
            * rot_ecef_to_ned(nav.pos.lat_rad, nav.pos.lon_rad).transpose();
        let rot_b_to_enu =
            rot_ned_to_enu() * rot_n_to_start * nav.q_b_to_n.to_rotation_matrix().matrix();
        self.tum.push(TumPose {
            t_ns: nav.t_ns,
            p_enu_m: rot_ned_to_enu() * self.start.ned_of(&nav.pos),
            q_b_to_enu: UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(
                rot_b_to_enu,
            )),
        });
    }

    /// The last row recorded.
    pub fn last(&self) -> Option<&NavRow> {
        self.nav.last()
    }

    /// The endgame: the error of the last row that `truth` covers (a flight's reference, such
    /// as its autopilot's estimate, may stop a few samples before its IMU does).
    pub fn endgame(&self, truth: &Truth) -> Option<Endgame> {
        let last_truth_ns = truth.tspi.last()?.t_ns;
        let covered = self
            .nav
            .partition_point(|row| row.pose.t_ns <= last_truth_ns);
        endgame_error(self.nav.get(covered.checked_sub(1)?)?, truth)
    }

    /// Write every file into `out`; `summary` gets the endgame errors added when truth exists.
    pub fn write(
        &self,
        out: &Path,
        truth: Option<&Truth>,
        mut summary: serde_json::Value,
        updates: &[solution::UpdateRow],
    ) -> Result<Option<Endgame>, FlightError> {
        std::fs::create_dir_all(out).map_err(|source| FlightError::CreateDir {
            dir: out.to_path_buf(),
            source,
        })?;
        let written = |source| FlightError::Write {
            dir: out.to_path_buf(),
            source,
        };
        solution::write_nav(&out.join("nav.csv"), &self.nav).map_err(written)?;
        self.states
            .write(&out.join("states.csv"))
            .map_err(written)?;
        self.covariance
            .write(&out.join("covariance.csv"))
            .map_err(written)?;
        solution::write_tum(&out.join("trajectory.tum"), &self.tum).map_err(written)?;
        let name = summary["run"].as_str().unwrap_or("vanspr").to_string();
        solution::write_tracks(out, &name, &self.nav).map_err(written)?;
        if !updates.is_empty() {
            solution::write_updates(&out.join("updates.csv"), updates).map_err(written)?;
        }
        let endgame = truth.and_then(|t| self.endgame(t));
        if let Some(e) = endgame {
            summary["endgame"] = e.json();
        }
        solution::write_summary(&out.join("summary.json"), &summary).map_err(written)?;
        Ok(endgame)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    /// Eastbound at 80 m/s: 10 m east is ahead, 3 m south is right of the track.
    #[test]
    fn the_horizontal_error_splits_along_and_across_the_true_track() {
        let at = |t_ns: i64, east_m: f64| {
            let p = LocalTangentFrame::new(Geodetic::from_degrees(0.3, 6.7, 500.0))
                .geodetic_of(&Vector3::new(0.0, east_m, 0.0));
            TruthSample {
                t_ns,
                lat_deg: p.lat_rad.to_degrees(),
                lon_deg: p.lon_rad.to_degrees(),
                h_m: p.h_m,
                v_ned_mps: Vector3::new(0.0, 80.0, 0.0),
                rpy_deg: Vector3::new(0.0, 0.0, 90.0),
            }
        };
        let truth = Truth {
            tspi: vec![at(0, 0.0), at(1_000_000_000, 80.0)],
            imu_errors: None,
            calibration: None,
            map_vertical: None,
            baro_bias: None,
        };
        let frame = LocalTangentFrame::new(Geodetic::from_degrees(0.3, 6.7, 500.0));
        let estimate = frame.geodetic_of(&Vector3::new(-3.0, 10.0, -2.0));
        let row = NavRow {
            pose: TruthSample {
                lat_deg: estimate.lat_rad.to_degrees(),
                lon_deg: estimate.lon_rad.to_degrees(),
                h_m: estimate.h_m,
                ..at(0, 0.0)
            },
            sigma_ned_m: Vector3::new(1.0, 1.0, 1.0),
        };
        let e = endgame_error(&row, &truth).expect("inside the truth");
        let [along, cross] = e.along_cross_m.expect("moving");
        assert!(
            (along - 10.0).abs() < 1e-3 && (cross - 3.0).abs() < 1e-3,
            "{along} {cross}"
        );
        assert!((e.vertical_m - 2.0).abs() < 1e-3 && (e.horizontal_m - 109f64.sqrt()).abs() < 1e-3);
    }
}
