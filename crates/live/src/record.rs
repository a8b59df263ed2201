//! What a live run sent: every output as sent (`live.csv`) and its age, for `summary.json`.

use std::fmt::Write as _;
use std::path::Path;

use serde_json::json;
use vanspr_flight::realtime::percentile;
use vanspr_geodesy::LocalTangentFrame;
use vanspr_inertial::attitude::rpy_from_quat;

use crate::estimate::LiveFix;

/// Where an output's estimate came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Source {
    /// The filter's own estimate of that instant.
    Filter,
    /// The filter's last estimate carried forward along the IMU.
    Carried,
}

struct SentRow {
    fix: LiveFix,
    source: Source,
    age_ns: i64,
}

/// Every output sent, in order, and what the outputs refused.
pub struct OutputRecord {
    rows: Vec<SentRow>,
    send_errors: Vec<String>,
    send_error_count: usize,
    /// Where ODOMETRY's local frame is anchored.
    origin: vanspr_geodesy::Geodetic,
}

impl OutputRecord {
    /// No output yet; ODOMETRY's positions are in `local`.
    pub fn new(local: &LocalTangentFrame) -> Self {
        Self {
            rows: Vec::new(),
            send_errors: Vec::new(),
            send_error_count: 0,
            origin: local.origin(),
        }
    }

    /// One output, `age_ns` old when sent.
    pub fn push(&mut self, fix: &LiveFix, source: Source, age_ns: i64) {
        self.rows.push(SentRow {
            fix: fix.clone(),
            source,
            age_ns,
        });
    }

    /// An output that could not be sent (the first few are kept word for word).
    pub fn send_error(&mut self, error: String) {
        self.send_error_count += 1;
        if self.send_errors.len() < 5 && !self.send_errors.contains(&error) {
            self.send_errors.push(error);
        }
    }

    /// `live.csv`: one row per output, as sent.
    pub fn write_csv(&self, path: &Path) -> Result<(), String> {
        let mut text = String::from("#timestamp [ns],lat [deg],lon [deg],h [m],v_n [m s^-1],v_e [m s^-1],v_d [m s^-1],roll [deg],pitch [deg],yaw [deg],sigma_n [m],sigma_e [m],sigma_d [m],health,source,carried [s],age [ms]\n");
        for row in &self.rows {
            let f = &row.fix;
            let rpy = rpy_from_quat(&f.q_b_to_n).map(f64::to_degrees);
            let sigma = f.sigma_ned_m();
            let _ = writeln!(
                text,
                "{},{:.10},{:.10},{:.4},{:.4},{:.4},{:.4},{:.5},{:.5},{:.5},{:.4},{:.4},{:.4},{},{},{:.4},{:.3}",
                f.t_ns,
                f.pos.lat_deg(),
                f.pos.lon_deg(),
                f.pos.h_m,
                f.v_ned_mps.x,
                f.v_ned_mps.y,
                f.v_ned_mps.z,
                rpy.x,
                rpy.y,
                rpy.z,
                sigma.x,
                sigma.y,
                sigma.z,
                f.health.name(),
                match row.source {
                    Source::Filter => "filter",
                    Source::Carried => "carried",
                },
                f.carried_s,
                row.age_ns as f64 * 1e-6,
            );
        }
        vanspr_runlog::write_atomically(path, text.as_bytes())
            .map_err(|e| format!("{}: {e}", path.display()))
    }

    /// The outputs' count, sources and ages (p50, p95, p99, ms), and what could not be sent.
    pub fn summary(&self) -> serde_json::Value {
        let ages: Vec<f64> = self.rows.iter().map(|r| r.age_ns as f64 * 1e-6).collect();
        let carried: Vec<f64> = self.rows.iter().map(|r| r.fix.carried_s * 1e3).collect();
        let filter = self
            .rows
            .iter()
            .filter(|r| r.source == Source::Filter)
            .count();
        json!({
            "outputs": self.rows.len(),
            "outputs_from_filter": filter,
            "outputs_carried": self.rows.len() - filter,
            "output_age_ms": {
                "p50": percentile(&ages, 50.0),
                "p95": percentile(&ages, 95.0),
                "p99": percentile(&ages, 99.0),
                "max": percentile(&ages, 100.0),
            },
            "carried_ms": { "p50": percentile(&carried, 50.0), "p99": percentile(&carried, 99.0) },
            "local_origin_deg_m": [self.origin.lat_deg(), self.origin.lon_deg(), self.origin.h_m],
            "send_errors": self.send_error_count,
            "send_error_examples": self.send_errors,
        })
    }
}
