//! What a log holds, for `vanspr check-log`: spans, rates, gaps, frames, mountings, problems.

use std::fmt;

use serde::Serialize;

use crate::log::RunLog;
use crate::sensors::RigidTransform;

/// Summary of a stream of stamps.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct StreamSummary {
    /// Number of samples.
    pub count: usize,
    /// First stamp, ns.
    pub first_ns: i64,
    /// Last stamp, ns.
    pub last_ns: i64,
    /// Mean rate from the stamps, Hz.
    pub measured_rate_hz: f64,
    /// Longest interval between consecutive stamps, seconds.
    pub longest_interval_s: f64,
}

impl StreamSummary {
    fn of(stamps: impl Iterator<Item = i64>) -> Option<Self> {
        let stamps: Vec<i64> = stamps.collect();
        let (first_ns, last_ns) = (*stamps.first()?, *stamps.last()?);
        let longest = stamps.windows(2).map(|w| w[1] - w[0]).max().unwrap_or(0);
        let span_s = (last_ns - first_ns) as f64 * 1e-9;
        let measured_rate_hz = if span_s > 0.0 {
            (stamps.len() - 1) as f64 / span_s
        } else {
            0.0
        };
        Some(Self {
            count: stamps.len(),
            first_ns,
            last_ns,
            measured_rate_hz,
            longest_interval_s: longest as f64 * 1e-9,
        })
    }

    /// Time from first to last stamp, seconds.
    pub fn duration_s(&self) -> f64 {
        (self.last_ns - self.first_ns) as f64 * 1e-9
    }
}

/// The report `vanspr check-log` prints.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LogReport {
    /// Run name from `run.toml`.
    pub name: String,
    /// Time from the handoff to the last IMU sample, seconds.
    pub duration_s: f64,
    /// The IMU stream.
    pub imu: StreamSummary,
    /// Nominal IMU rate from `sensor.yaml`.
    pub imu_rate_hz: f64,
    /// IMU gaps longer than 1.5 nominal periods.
    pub imu_gaps: usize,
    /// IMU mounting, row-major 4x4.
    pub imu_t_bs: [[f64; 4]; 4],
    /// The frame index, when the log has a camera.
    pub frames: Option<StreamSummary>,
    /// Nominal frame rate, image size and mounting.
    pub camera: Option<CameraSummary>,
    /// Landmark observations and the distinct frames they fall in.
    pub landmarks: Option<(usize, usize)>,
    /// The barometer's samples and nominal rate, when the log has one.
    pub baro: Option<(StreamSummary, f64)>,
    /// Truth samples, when present.
    pub truth: Option<StreamSummary>,
    /// Everything found wrong, as `file:line: message`.
    pub problems: Vec<String>,
}

/// The camera's description in a report.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CameraSummary {
    /// Nominal rate, Hz.
    pub rate_hz: f64,
    /// Width and height, pixels.
    pub resolution: [u32; 2],
    /// Mounting, row-major 4x4.
    pub t_bs: [[f64; 4]; 4],
    /// Time-shift prior, seconds.
    pub timeshift_cam_imu_s: Option<f64>,
}

fn rows(t: &RigidTransform) -> [[f64; 4]; 4] {
    let m = t.to_matrix();
    std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
}

/// Summarize a log that has been read.
pub fn report(log: &RunLog) -> LogReport {
    let imu = StreamSummary::of(log.imu.samples.iter().map(|s| s.t_ns)).unwrap_or_default();
    let camera = log.camera.as_ref();
    LogReport {
        name: log.run.name.clone(),
        duration_s: (imu.last_ns - log.run.init.timestamp_ns) as f64 * 1e-9,
        imu,
        imu_rate_hz: log.imu.sensor.rate_hz,
        imu_gaps: log.imu.gaps.len(),
        imu_t_bs: rows(&log.imu.sensor.t_bs),
        frames: camera.and_then(|c| StreamSummary::of(c.frames.iter().map(|f| f.t_ns))),
        camera: camera.map(|c| CameraSummary {
            rate_hz: c.sensor.rate_hz,
            resolution: c.sensor.resolution,
            t_bs: rows(&c.sensor.t_bs),
            timeshift_cam_imu_s: c.sensor.timeshift_cam_imu_s,
        }),
        landmarks: camera.and_then(|c| c.landmarks.as_ref()).map(|obs| {
            let mut stamps: Vec<i64> = obs.iter().map(|o| o.t_ns).collect();
            stamps.dedup();
            (obs.len(), stamps.len())
        }),
        baro: log.baro.as_ref().map(|b| {
            let stamps = b.samples.iter().map(|s| s.t_ns);
            (
                StreamSummary::of(stamps).unwrap_or_default(),
                b.sensor.rate_hz,
            )
        }),
        truth: log
            .truth
            .as_ref()
            .and_then(|t| StreamSummary::of(t.tspi.iter().map(|s| s.t_ns))),
        problems: log.problems.iter().map(|p| p.to_string()).collect(),
    }
}

fn write_t_bs(f: &mut fmt::Formatter<'_>, t_bs: &[[f64; 4]; 4]) -> fmt::Result {
    let identity = (0..4).all(|r| (0..4).all(|c| t_bs[r][c] == if r == c { 1.0 } else { 0.0 }));
    if identity {
        return writeln!(f, "    T_BS          identity");
    }
    for (i, row) in t_bs.iter().enumerate() {
        let label = if i == 0 { "T_BS" } else { "" };
        writeln!(
            f,
            "    {label:<13} [{:>10.6} {:>10.6} {:>10.6} {:>10.4}]",
            row[0], row[1], row[2], row[3]
        )?;
    }
    Ok(())
}

impl fmt::Display for LogReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "run {:?}: {:.3} s from the handoff",
            self.name, self.duration_s
        )?;
        let imu = &self.imu;
        writeln!(
            f,
            "  imu0   {} samples over {:.3} s, {:.2} Hz measured ({} Hz nominal)",
            imu.count,
            imu.duration_s(),
            imu.measured_rate_hz,
            self.imu_rate_hz
        )?;
        writeln!(
            f,
            "    gaps          {} (longest interval {:.1} ms)",
            self.imu_gaps,
            imu.longest_interval_s * 1e3
        )?;
        write_t_bs(f, &self.imu_t_bs)?;
        match (&self.frames, &self.camera) {
            (Some(frames), Some(cam)) => {
                writeln!(
                    f,
                    "  cam0   {} frames over {:.3} s, {:.2} Hz measured ({} Hz nominal), {}x{} px",
                    frames.count,
                    frames.duration_s(),
                    frames.measured_rate_hz,
                    cam.rate_hz,
                    cam.resolution[0],
                    cam.resolution[1]
                )?;
                writeln!(
                    f,
                    "    longest gap   {:.1} ms",
                    frames.longest_interval_s * 1e3
                )?;
                match cam.timeshift_cam_imu_s {
                    Some(t) => writeln!(f, "    timeshift     {t} s (prior)")?,
                    None => writeln!(f, "    timeshift     none given (0, estimated)")?,
                }
                write_t_bs(f, &cam.t_bs)?;
            }
            (None, Some(_)) => writeln!(f, "  cam0   sensor.yaml but no frames")?,
            _ => writeln!(f, "  cam0   none")?,
        }
        if let Some((observations, frames)) = self.landmarks {
            writeln!(
                f,
                "  landmarks  {observations} observations in {frames} frames"
            )?;
        }
        match &self.baro {
            Some((b, rate_hz)) => writeln!(
                f,
                "  baro0  {} samples over {:.3} s, {:.2} Hz measured ({rate_hz} Hz nominal)",
                b.count,
                b.duration_s(),
                b.measured_rate_hz
            )?,
            None => writeln!(f, "  baro0  none")?,
        }
        match &self.truth {
            Some(t) => writeln!(
                f,
                "  truth  {} samples over {:.3} s",
                t.count,
                t.duration_s()
            )?,
            None => writeln!(f, "  truth  none")?,
        }
        if self.problems.is_empty() {
            writeln!(f, "no problems found")
        } else {
            writeln!(f, "{} problems:", self.problems.len())?;
            self.problems.iter().try_for_each(|p| writeln!(f, "  {p}"))
        }
    }
}
