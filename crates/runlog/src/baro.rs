//! `baro0/`: the barometer, as pressure altitude or static pressure, with its noise.
//!
//! Pressure altitude is the height the ICAO standard atmosphere gives a static pressure
//! (1013.25 hPa at 0 m, 288.15 K, -6.5 K/km to 11 km, isothermal above). It is not the
//! ellipsoidal height: the geoid, the day's weather and the air's temperature set them apart by
//! tens of metres, drifting over hours. That offset is the barometer's bias, which the filter
//! estimates; `bias_sigma_m` and `bias_tau_s` say how large and how slow it is.

use std::path::Path;

use serde::Deserialize;

use crate::bounds;
use crate::csvio::{f, write_csv};
use crate::error::{Error, ErrorKind};
use crate::problem::Problem;

/// `baro0/data.csv` holding pressure altitude.
pub(crate) const PRESSURE_ALTITUDE_COLUMNS: [&str; 2] =
    ["#timestamp [ns]", "pressure_altitude [m]"];
/// `baro0/data.csv` holding static pressure.
pub(crate) const STATIC_PRESSURE_COLUMNS: [&str; 2] = ["#timestamp [ns]", "static_pressure [Pa]"];

/// The standard atmosphere's sea-level pressure, Pa.
pub const ISA_SEA_LEVEL_PA: f64 = 101_325.0;
const ISA_SEA_LEVEL_K: f64 = 288.15;
const ISA_LAPSE_K_PER_M: f64 = 0.0065;
const ISA_TROPOPAUSE_M: f64 = 11_000.0;
const ISA_TROPOPAUSE_K: f64 = 216.65;
/// g0 M / (R L): the troposphere's pressure exponent.
const ISA_EXPONENT: f64 = 9.80665 * 0.028_964_4 / (8.314_462_618 * ISA_LAPSE_K_PER_M);
/// R T11 / (g0 M): the isothermal layer's scale height, m.
const ISA_STRATOSPHERE_SCALE_M: f64 = 8.314_462_618 * ISA_TROPOPAUSE_K / (9.80665 * 0.028_964_4);

fn tropopause_pressure_pa() -> f64 {
    ISA_SEA_LEVEL_PA * (ISA_TROPOPAUSE_K / ISA_SEA_LEVEL_K).powf(ISA_EXPONENT)
}

/// The pressure altitude of a static pressure, metres (standard atmosphere, to 20 km).
pub fn pressure_altitude_m(static_pressure_pa: f64) -> f64 {
    let tropopause_pa = tropopause_pressure_pa();
    if static_pressure_pa >= tropopause_pa {
        ISA_SEA_LEVEL_K / ISA_LAPSE_K_PER_M
            * (1.0 - (static_pressure_pa / ISA_SEA_LEVEL_PA).powf(1.0 / ISA_EXPONENT))
    } else {
        ISA_TROPOPAUSE_M + ISA_STRATOSPHERE_SCALE_M * (tropopause_pa / static_pressure_pa).ln()
    }
}

/// The static pressure at a pressure altitude, Pa: the inverse of [`pressure_altitude_m`].
pub fn static_pressure_pa(pressure_altitude_m: f64) -> f64 {
    if pressure_altitude_m <= ISA_TROPOPAUSE_M {
        let ratio = 1.0 - ISA_LAPSE_K_PER_M * pressure_altitude_m / ISA_SEA_LEVEL_K;
        ISA_SEA_LEVEL_PA * ratio.powf(ISA_EXPONENT)
    } else {
        tropopause_pressure_pa()
            * (-(pressure_altitude_m - ISA_TROPOPAUSE_M) / ISA_STRATOSPHERE_SCALE_M).exp()
    }
}

/// What `baro0/data.csv`'s second column holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BaroMeasurement {
    /// Pressure altitude, metres.
    PressureAltitude,
    /// Static pressure, pascals (read as pressure altitude through the standard atmosphere).
    StaticPressure,
}

impl BaroMeasurement {
    fn columns(self) -> [&'static str; 2] {
        match self {
            Self::PressureAltitude => PRESSURE_ALTITUDE_COLUMNS,
            Self::StaticPressure => STATIC_PRESSURE_COLUMNS,
        }
    }

    fn name(self) -> &'static str {
        match self {
            Self::PressureAltitude => "pressure_altitude",
            Self::StaticPressure => "static_pressure",
        }
    }
}

/// `baro0/sensor.yaml`: the barometer's rate, what it reports and its errors.
///
/// # Units
/// Metres of pressure altitude, seconds.
#[derive(Clone, Debug, PartialEq)]
pub struct BaroSensor {
    /// Nominal sample rate.
    pub rate_hz: f64,
    /// What the samples hold.
    pub measurement: BaroMeasurement,
    /// White noise of one sample, metres of pressure altitude (1 sigma).
    pub altitude_noise_m: f64,
    /// The prior sigma of the offset between pressure altitude and ellipsoidal height at the
    /// handoff, metres.
    pub bias_sigma_m: f64,
    /// The time constant of that offset's Gauss-Markov drift, seconds.
    pub bias_tau_s: f64,
    /// The sigma of the ratio by which pressure-altitude changes differ from true height
    /// changes (the air's temperature departing from the standard's: 10 K is 3.5 %); absent:
    /// [`DEFAULT_BARO_SCALE_SIGMA`].
    pub scale_sigma: Option<f64>,
}

/// The scale-error sigma assumed where `baro0/sensor.yaml` states none: a day 10 K off the
/// standard atmosphere's temperature.
pub const DEFAULT_BARO_SCALE_SIGMA: f64 = 0.035;

impl BaroSensor {
    /// The stated scale-error sigma, or the default.
    pub fn scale_sigma(&self) -> f64 {
        self.scale_sigma.unwrap_or(DEFAULT_BARO_SCALE_SIGMA)
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBaro {
    sensor_type: String,
    #[serde(default, rename = "comment")]
    _comment: Option<serde::de::IgnoredAny>,
    rate_hz: f64,
    measurement: BaroMeasurement,
    altitude_noise_m: f64,
    bias_sigma_m: f64,
    bias_tau_s: f64,
    scale_sigma: Option<f64>,
}

impl BaroSensor {
    /// Read and validate a barometer `sensor.yaml`.
    pub fn read(path: &Path) -> Result<Self, Error> {
        Self::parse(path, &crate::sensors::read_text(path)?)
    }

    /// Validate the text of a barometer `sensor.yaml` read from `path` (named in errors).
    pub fn parse(path: &Path, text: &str) -> Result<Self, Error> {
        let raw: RawBaro = crate::sensors::parse_yaml(path, text)?;
        let invalid = |msg: String| Error::new(ErrorKind::Invalid, path, None, msg);
        if raw.sensor_type != "barometer" {
            return Err(invalid(format!(
                "sensor_type is {:?}, expected \"barometer\"",
                raw.sensor_type
            )));
        }
        let positive = [
            ("rate_hz", raw.rate_hz),
            ("altitude_noise_m", raw.altitude_noise_m),
            ("bias_sigma_m", raw.bias_sigma_m),
            ("bias_tau_s", raw.bias_tau_s),
        ];
        for (name, value) in positive {
            if value.is_nan() || value <= 0.0 {
                return Err(invalid(format!("{name} must be positive, got {value}")));
            }
        }
        bounds::baro_sensor(raw.altitude_noise_m, raw.bias_sigma_m).map_err(invalid)?;
        if let Some(scale) = raw.scale_sigma {
            bounds::baro_scale_sigma(scale).map_err(invalid)?;
        }
        Ok(Self {
            rate_hz: raw.rate_hz,
            measurement: raw.measurement,
            altitude_noise_m: raw.altitude_noise_m,
            bias_sigma_m: raw.bias_sigma_m,
            bias_tau_s: raw.bias_tau_s,
            scale_sigma: raw.scale_sigma,
        })
    }

    /// Write the sensor file atomically.
    pub fn write(&self, path: &Path) -> Result<(), Error> {
        let mut text = format!(
            "sensor_type: barometer\nrate_hz: {}\nmeasurement: {}\naltitude_noise_m: {}\nbias_sigma_m: {}\nbias_tau_s: {}\n",
            f(self.rate_hz),
            self.measurement.name(),
            f(self.altitude_noise_m),
            f(self.bias_sigma_m),
            f(self.bias_tau_s)
        );
        if let Some(scale) = self.scale_sigma {
            text.push_str(&format!("scale_sigma: {}\n", f(scale)));
        }
        crate::write_atomically(path, text.as_bytes())
    }
}

/// One barometer sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BaroSample {
    /// When the pressure was sampled.
    pub t_ns: i64,
    /// Its pressure altitude, metres (converted from static pressure where the log holds that).
    pub pressure_altitude_m: f64,
}

/// The barometer of a log.
#[derive(Clone, Debug, PartialEq)]
pub struct BaroStream {
    /// `baro0/sensor.yaml`.
    pub sensor: BaroSensor,
    /// Samples, strictly increasing in time.
    pub samples: Vec<BaroSample>,
}

/// Read `baro0/` in `dir` where the log has one.
pub(crate) fn read_baro(
    dir: &Path,
    problems: &mut Vec<Problem>,
) -> Result<Option<BaroStream>, Error> {
    let data = dir.join("baro0/data.csv");
    if !data.exists() {
        return Ok(None);
    }
    let sensor = BaroSensor::read(&dir.join("baro0/sensor.yaml"))?;
    let bytes = vanspr_files::read_regular(&data).map_err(|e| Error::io(&data, e))?;
    let samples = parse_baro(&data, &bytes, sensor.measurement, problems)?;
    if let Some(median_ns) = crate::streams::median_interval_ns(samples.iter().map(|s| s.t_ns), 5) {
        let ratio = median_ns * sensor.rate_hz / 1e9;
        if (ratio - 1.0).abs() > 0.5 {
            problems.push(Problem::file(
                &data,
                format!(
                    "samples are a median {:.3} ms apart, a rate of {:.3} Hz, but baro0/sensor.yaml states rate_hz {}; are the stamps in nanoseconds?",
                    median_ns * 1e-6,
                    1e9 / median_ns,
                    sensor.rate_hz
                ),
            ));
        }
    }
    Ok(Some(BaroStream { sensor, samples }))
}

/// The samples of a `baro0/data.csv` read from `path` (named in errors), whose column
/// `measurement` says; each value is checked against the atmosphere an aircraft flies in.
pub fn parse_baro(
    path: &Path,
    bytes: &[u8],
    measurement: BaroMeasurement,
    problems: &mut Vec<Problem>,
) -> Result<Vec<BaroSample>, Error> {
    let columns = measurement.columns();
    crate::streams::parse_series(path, bytes, &columns, problems, |row, t_ns| {
        let value = row.f64(1)?;
        let pressure_altitude_m = match measurement {
            BaroMeasurement::PressureAltitude => value,
            BaroMeasurement::StaticPressure => {
                bounds::static_pressure(value).map_err(|m| row.error(ErrorKind::Invalid, m))?;
                pressure_altitude_m(value)
            }
        };
        bounds::pressure_altitude(pressure_altitude_m)
            .map_err(|m| row.error(ErrorKind::Invalid, m))?;
        Ok(BaroSample {
            t_ns,
            pressure_altitude_m,
        })
    })
}

/// Write `baro0/data.csv` as pressure altitude.
pub(crate) fn write_baro(path: &Path, samples: &[BaroSample]) -> Result<(), Error> {
    write_csv(
        path,
        &PRESSURE_ALTITUDE_COLUMNS,
        samples
            .iter()
            .map(|s| format!("{},{}", s.t_ns, f(s.pressure_altitude_m))),
    )
}

/// `truth/baro_bias.csv` (simulated logs): the barometer's true bias at each sample, as the
/// filter's `baro_bias` state defines it (pressure altitude minus height, less the scale error
/// times the height gained since the handoff's stated height), metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BaroBiasSample {
    /// The sample's stamp.
    pub t_ns: i64,
    /// The true bias, metres.
    pub bias_m: f64,
}

pub(crate) const BARO_BIAS_COLUMNS: [&str; 2] = ["#timestamp [ns]", "baro_bias [m]"];

pub(crate) fn read_baro_bias(
    path: &Path,
    problems: &mut Vec<Problem>,
) -> Result<Vec<BaroBiasSample>, Error> {
    let bytes = vanspr_files::read_regular(path).map_err(|e| Error::io(path, e))?;
    crate::streams::parse_series(path, &bytes, &BARO_BIAS_COLUMNS, problems, |row, t_ns| {
        Ok(BaroBiasSample {
            t_ns,
            bias_m: row.f64(1)?,
        })
    })
}

pub(crate) fn write_baro_bias(path: &Path, samples: &[BaroBiasSample]) -> Result<(), Error> {
    write_csv(
        path,
        &BARO_BIAS_COLUMNS,
        samples
            .iter()
            .map(|s| format!("{},{}", s.t_ns, f(s.bias_m))),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn standard_atmosphere_matches_its_table() {
        // ICAO Doc 7488 (U.S. Standard Atmosphere 1976): 1000 m 89874.6 Pa, 5000 m 54019.9 Pa,
        // 11000 m 22632.1 Pa, 15000 m 12044.6 Pa (geopotential metres).
        for (h_m, p_pa) in [
            (0.0, 101_325.0),
            (1000.0, 89_874.6),
            (5000.0, 54_019.9),
            (11_000.0, 22_632.1),
            (15_000.0, 12_044.6),
        ] {
            let p = static_pressure_pa(h_m);
            assert!(
                (p - p_pa).abs() < 0.6,
                "{h_m} m: {p} Pa against the table's {p_pa}"
            );
            assert!((pressure_altitude_m(p_pa) - h_m).abs() < 0.5, "{p_pa} Pa");
        }
    }

    #[test]
    fn pressure_altitude_inverts_static_pressure() {
        for h_m in [-400.0, 0.0, 123.4, 8_000.0, 10_999.0, 11_001.0, 19_000.0] {
            let back = pressure_altitude_m(static_pressure_pa(h_m));
            assert!((back - h_m).abs() < 1e-6, "{h_m} m came back as {back} m");
        }
    }
}
