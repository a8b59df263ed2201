//! Which error states the filter carries, and where.

use vanspr_inertial::error_dynamics::{ACCEL_BIAS, ATT, CORE_STATES, GYRO_BIAS, POS, VEL};

/// The error-state layout: the 15 core states first, then the optional blocks in a fixed
/// order (scale factors, time offset, mount rotation, barometer bias, consider states).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct StateLayout {
    /// Carry accelerometer and gyro scale-factor errors (6).
    pub scale_factors: bool,
    /// Carry the camera-IMU time offset (1).
    pub time_offset: bool,
    /// Carry the camera mount rotation (3).
    pub mount_rotation: bool,
    /// Carry the barometer's bias (its pressure altitude minus the ellipsoidal height at the
    /// handoff's height, metres) and its scale error (the ratio by which its height changes
    /// differ from the true ones: the air's departure from the standard temperature) (2).
    pub baro_bias: bool,
    /// Names of consider (Schmidt) states: their uncertainty enters updates, but they are
    /// never corrected.
    pub consider: Vec<String>,
}

impl StateLayout {
    /// The 15 core states only.
    pub fn core() -> Self {
        Self {
            scale_factors: false,
            time_offset: false,
            mount_rotation: false,
            baro_bias: false,
            consider: vec![],
        }
    }

    /// Index of δp (NED, m).
    pub const POS: usize = POS;
    /// Index of δv (NED, m/s).
    pub const VEL: usize = VEL;
    /// Index of ψ (NED rotation vector, rad).
    pub const ATT: usize = ATT;
    /// Index of δb_a (sensor frame, m/s^2).
    pub const ACCEL_BIAS: usize = ACCEL_BIAS;
    /// Index of δb_g (sensor frame, rad/s).
    pub const GYRO_BIAS: usize = GYRO_BIAS;

    /// Index of the accelerometer scale factors (then the gyro's at +3).
    pub fn scale_factor_index(&self) -> Option<usize> {
        self.scale_factors.then_some(CORE_STATES)
    }

    /// Index of the time offset.
    pub fn time_offset_index(&self) -> Option<usize> {
        self.time_offset
            .then_some(CORE_STATES + 6 * self.scale_factors as usize)
    }

    /// Index of the mount rotation.
    pub fn mount_index(&self) -> Option<usize> {
        self.mount_rotation
            .then_some(CORE_STATES + 6 * self.scale_factors as usize + self.time_offset as usize)
    }

    /// Index of the barometer's bias (then its scale error at +1).
    pub fn baro_bias_index(&self) -> Option<usize> {
        self.baro_bias.then_some(
            CORE_STATES
                + 6 * self.scale_factors as usize
                + self.time_offset as usize
                + 3 * self.mount_rotation as usize,
        )
    }

    /// Index of the first consider state.
    pub fn consider_index(&self) -> usize {
        CORE_STATES
            + 6 * self.scale_factors as usize
            + self.time_offset as usize
            + 3 * self.mount_rotation as usize
            + 2 * self.baro_bias as usize
    }

    /// Number of states beyond the core and the scale factors (the filter's `extra` vector).
    pub fn extra_len(&self) -> usize {
        self.time_offset as usize
            + 3 * self.mount_rotation as usize
            + 2 * self.baro_bias as usize
            + self.consider.len()
    }

    /// Size of the error state.
    pub fn dim(&self) -> usize {
        self.consider_index() + self.consider.len()
    }

    /// Whether state `i` is a consider state.
    pub fn is_consider(&self, i: usize) -> bool {
        i >= self.consider_index()
    }

    /// The name, unit and scale (SI value x scale = value in that unit) of each error state,
    /// as `states.csv` names its columns.
    pub fn describe(&self) -> Vec<StateDescription> {
        let deg = 180.0 / std::f64::consts::PI;
        let mut out = Vec::with_capacity(self.dim());
        let mut triad = |prefix: &str, axes: [&str; 3], unit: &str, scale: f64| {
            for a in axes {
                out.push(StateDescription {
                    name: format!("{prefix}_{a}"),
                    unit: unit.into(),
                    scale,
                });
            }
        };
        let (ned, xyz) = (["n", "e", "d"], ["x", "y", "z"]);
        triad("p", ned, "m", 1.0);
        triad("v", ned, "m s^-1", 1.0);
        triad("att", ned, "deg", deg);
        triad("ba", xyz, "m s^-2", 1.0);
        triad("bg", xyz, "rad s^-1", 1.0);
        if self.scale_factors {
            triad("sa", xyz, "ppm", 1e6);
            triad("sg", xyz, "ppm", 1e6);
        }
        if self.time_offset {
            out.push(StateDescription {
                name: "time_offset".into(),
                unit: "s".into(),
                scale: 1.0,
            });
        }
        if self.mount_rotation {
            for a in xyz {
                out.push(StateDescription {
                    name: format!("mount_{a}"),
                    unit: "deg".into(),
                    scale: deg,
                });
            }
        }
        if self.baro_bias {
            out.push(StateDescription {
                name: "baro_bias".into(),
                unit: "m".into(),
                scale: 1.0,
            });
            out.push(StateDescription {
                name: "baro_scale".into(),
                unit: "ppm".into(),
                scale: 1e6,
            });
        }
        for c in &self.consider {
            out.push(StateDescription {
                name: c.clone(),
                unit: String::new(),
                scale: 1.0,
            });
        }
        out
    }
}

/// How one error state is named and reported.
#[derive(Clone, Debug, PartialEq)]
pub struct StateDescription {
    /// Column stem, e.g. `bg_x`.
    pub name: String,
    /// Unit in reports, e.g. `rad s^-1` (empty when the name carries it).
    pub unit: String,
    /// Factor from SI to that unit.
    pub scale: f64,
}

impl StateDescription {
    /// `name [unit]`, or the bare name when it has no separate unit.
    pub fn column(&self, prefix: &str) -> String {
        if self.unit.is_empty() {
            format!("{prefix}{}", self.name)
        } else {
            format!("{prefix}{} [{}]", self.name, self.unit)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blocks_follow_each_other_without_gaps() {
        let layout = StateLayout {
            scale_factors: true,
            time_offset: true,
            mount_rotation: true,
            baro_bias: true,
            consider: vec!["map_n [m]".into(), "map_e [m]".into()],
        };
        assert_eq!(layout.scale_factor_index(), Some(15));
        assert_eq!(layout.time_offset_index(), Some(21));
        assert_eq!(layout.mount_index(), Some(22));
        assert_eq!(layout.baro_bias_index(), Some(25));
        assert_eq!(layout.consider_index(), 27);
        assert_eq!(layout.dim(), 29);
        assert_eq!(layout.extra_len(), 8);
        assert!(layout.is_consider(28) && !layout.is_consider(26));
        assert_eq!(layout.describe()[25].column("sigma_"), "sigma_baro_bias [m]");
        assert_eq!(layout.describe()[26].column("sigma_"), "sigma_baro_scale [ppm]");
        assert_eq!(layout.describe().len(), layout.dim());
        assert_eq!(layout.describe()[20].column("sigma_"), "sigma_sg_z [ppm]");
        assert_eq!(StateLayout::core().dim(), 15);
    }
}
