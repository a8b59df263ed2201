//! A camera calibrated from a flight: the time offset and mount rotation the tight update
//! carried as states, at the run's end. Both are constants, so the filter's estimate at the
//! end, which has seen every frame, is also the smoothed estimate for every time of the run,
//! with the same covariance: no backward pass adds to it.

use nalgebra::{Rotation3, Vector3};
use vanspr_runlog::CameraSensor;

use crate::RunOutput;

/// The estimates of the offset and mount, each with its sigma, at the end of the run.
pub struct Calibration {
    /// The time offset (`timeshift_cam_imu`), seconds.
    pub timeshift_s: f64,
    /// Its sigma.
    pub timeshift_sigma_s: f64,
    /// The mount's rotation error, a rotation vector, radians.
    pub mount_rad: Vector3<f64>,
    /// Its sigmas.
    pub mount_sigma_rad: Vector3<f64>,
}

/// The estimates at the end of `output`; None where it carried no time-offset or mount state.
pub fn calibration_of(output: &RunOutput) -> Option<Calibration> {
    let filter = &output.filter;
    let layout = filter.layout();
    let first_extra = layout.dim() - layout.extra_len();
    let sigma = |i: usize| filter.covariance()[(i, i)].max(0.0).sqrt();
    let (tau, mount) = (layout.time_offset_index()?, layout.mount_index()?);
    let extra = &filter.mean().extra;
    Some(Calibration {
        timeshift_s: extra[tau - first_extra],
        timeshift_sigma_s: sigma(tau),
        mount_rad: Vector3::from_fn(|k, _| extra[mount - first_extra + k]),
        mount_sigma_rad: Vector3::from_fn(|k, _| sigma(mount + k)),
    })
}

/// The log's camera file with the calibration applied: the offset, the rotation of `T_BS`
/// corrected (R_true = Exp(r) R_nominal), and both sigmas as extension keys.
pub fn calibrated_sensor(sensor: &CameraSensor, c: &Calibration) -> CameraSensor {
    let mut out = sensor.clone();
    out.timeshift_cam_imu_s = Some(c.timeshift_s);
    out.timeshift_cam_imu_sigma_s = Some(c.timeshift_sigma_s);
    out.t_bs.rot_s_to_b = Rotation3::new(c.mount_rad).matrix() * sensor.t_bs.rot_s_to_b;
    out.t_bs_rotation_sigma_deg = Some(c.mount_sigma_rad.map(f64::to_degrees).into());
    out
}

impl Calibration {
    /// The estimates with their sigmas (the offset's beside its prior's: a run without
    /// rotations leaves it near the prior), and their errors where `log` has truth; two lines.
    pub fn describe(&self, log: &vanspr_runlog::RunLog, prior_sigma_s: f64) -> String {
        let truth = log.truth.as_ref().and_then(|t| t.calibration.as_ref());
        let mut text = format!(
            "timeshift_cam_imu {:+.4} s ± {:.4} s (prior ± {prior_sigma_s:.3} s)",
            self.timeshift_s, self.timeshift_sigma_s
        );
        if let Some(t) = truth.and_then(|t| t.timeshift_cam_imu_s) {
            let sigmas = (self.timeshift_s - t) / self.timeshift_sigma_s;
            text += &format!(" (truth {t:+.4} s: {sigmas:+.1} sigma)");
        }
        let deg = self.mount_rad.map(f64::to_degrees);
        let sigma = self.mount_sigma_rad.map(f64::to_degrees);
        text += &format!(
            "\nmount rotation [{:+.3}, {:+.3}, {:+.3}] deg ± [{:.3}, {:.3}, {:.3}]",
            deg.x, deg.y, deg.z, sigma.x, sigma.y, sigma.z
        );
        if let Some(t) = truth.and_then(|t| t.camera_mount_rotation_deg) {
            text += &format!(" (truth [{:+.3}, {:+.3}, {:+.3}])", t[0], t[1], t[2]);
        }
        text + "\n"
    }
}
