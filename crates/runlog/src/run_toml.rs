//! `run.toml`: the navigation handoff and the log's metadata.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Error, ErrorKind};

/// The `format` string of the run logs this crate reads and writes.
pub const RUN_FORMAT: &str = "vanspr-run/1";

/// The most a `run.toml` holds, bytes: under 1 kB in practice.
const MOST_RUN_TOML_BYTES: u64 = 1 << 20;

/// The clock every timestamp of the log counts from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Epoch {
    /// GPS time: nanoseconds since 1980-01-06 00:00:00 UTC, no leap seconds.
    Gps,
    /// Unix time: nanoseconds since 1970-01-01 00:00:00 UTC.
    Unix,
    /// Nanoseconds from an arbitrary start.
    Relative,
}

/// The contents of `run.toml`. A key it does not know is refused (a typo would drop a
/// setting without a word).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunToml {
    /// Always [`RUN_FORMAT`].
    pub format: String,
    /// A human name for the run.
    pub name: String,
    /// The clock of every timestamp in the log.
    pub epoch: Epoch,
    /// The handoff: the only external aid the filter receives.
    pub init: Handoff,
}

pub use vanspr_ukf::Handoff;

impl RunToml {
    /// Read and validate `run.toml`.
    pub fn read(path: &Path) -> Result<Self, Error> {
        let bytes = vanspr_files::read_regular_at_most(path, MOST_RUN_TOML_BYTES)
            .map_err(|e| Error::io(path, e))?;
        let text = String::from_utf8(bytes)
            .map_err(|_| Error::new(ErrorKind::Parse, path, None, "not UTF-8 text"))?;
        Self::parse(path, &text)
    }

    /// Validate the text of a `run.toml` read from `path` (named in errors).
    pub fn parse(path: &Path, text: &str) -> Result<Self, Error> {
        let run: RunToml = toml::from_str(text).map_err(|e| {
            let line = e.span().map(|s| {
                text.as_bytes()[..s.start.min(text.len())]
                    .iter()
                    .filter(|b| **b == b'\n')
                    .count() as u64
                    + 1
            });
            Error::new(ErrorKind::Parse, path, line, e.message().to_string())
        })?;
        run.validate(path)?;
        Ok(run)
    }

    /// Write `run.toml` atomically.
    pub fn write(&self, path: &Path) -> Result<(), Error> {
        let text = toml::to_string(self)
            .map_err(|e| Error::new(ErrorKind::Invalid, path, None, e.to_string()))?;
        crate::write_atomically(path, text.as_bytes())
    }

    fn validate(&self, path: &Path) -> Result<(), Error> {
        let invalid = |msg: String| Err(Error::new(ErrorKind::Invalid, path, None, msg));
        if self.format != RUN_FORMAT {
            let msg = format!(
                "format is {:?}; this vanspr reads {RUN_FORMAT:?}",
                self.format
            );
            return Err(Error::new(ErrorKind::Version, path, None, msg));
        }
        let init = &self.init;
        let finite = [init.lat_deg, init.lon_deg, init.h_m]
            .iter()
            .chain(&init.vel_ned_mps)
            .chain(&init.rpy_deg)
            .all(|v| v.is_finite());
        if !finite {
            return invalid("[init] holds a NaN or infinite value".into());
        }
        if init.lat_deg.abs() > 90.0 || init.lon_deg.abs() > 180.0 {
            return invalid(format!(
                "[init] lat_deg {} / lon_deg {} out of range",
                init.lat_deg, init.lon_deg
            ));
        }
        for (name, sigmas) in [
            ("sigma_pos_ned_m", init.sigma_pos_ned_m),
            ("sigma_vel_ned_mps", init.sigma_vel_ned_mps),
            ("sigma_rpy_deg", init.sigma_rpy_deg),
        ] {
            if !sigmas.iter().all(|s| s.is_finite() && *s > 0.0) {
                return invalid(format!(
                    "[init] {name} must be positive and finite, got {sigmas:?}"
                ));
            }
        }
        crate::bounds::handoff(init).or_else(invalid)
    }
}
