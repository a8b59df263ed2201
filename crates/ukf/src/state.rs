//! One full filter state and the ⊞ / ⊟ maps between states and error vectors.

use nalgebra::{DVector, DVectorView, UnitQuaternion, Vector3};
use vanspr_geodesy::LocalTangentFrame;
use vanspr_inertial::{ImuCorrections, NavState};

use crate::layout::StateLayout;

/// A full state: the navigation solution, the sensor-error estimates, and the augmented
/// states (time offset, mount rotation, barometer bias, consider states) in layout order.
#[derive(Clone, Debug, PartialEq)]
pub struct FilterState {
    /// Position, velocity, attitude.
    pub nav: NavState,
    /// Biases and (when carried) scale factors.
    pub imu: ImuCorrections,
    /// Time offset (s), mount rotation vector (rad), barometer bias (m), then consider states,
    /// as the layout has them.
    pub extra: DVector<f64>,
}

fn v3(dx: &DVectorView<'_, f64>, i: usize) -> Vector3<f64> {
    Vector3::new(dx[i], dx[i + 1], dx[i + 2])
}

impl FilterState {
    /// `self ⊞ dx`: the state displaced by an error vector (true = estimate ⊞ error).
    pub fn boxplus(&self, layout: &StateLayout, dx: DVectorView<'_, f64>) -> FilterState {
        let frame = LocalTangentFrame::new(self.nav.pos);
        let mut out = self.clone();
        out.nav.pos = frame.geodetic_of(&v3(&dx, StateLayout::POS));
        out.nav.v_ned_mps += v3(&dx, StateLayout::VEL);
        out.nav.q_b_to_n =
            UnitQuaternion::from_scaled_axis(v3(&dx, StateLayout::ATT)) * self.nav.q_b_to_n;
        out.imu.accel_bias_mps2 += v3(&dx, StateLayout::ACCEL_BIAS);
        out.imu.gyro_bias_radps += v3(&dx, StateLayout::GYRO_BIAS);
        if let Some(i) = layout.scale_factor_index() {
            out.imu.accel_scale_factor += v3(&dx, i);
            out.imu.gyro_scale_factor += v3(&dx, i + 3);
        }
        let first_extra = layout.dim() - layout.extra_len();
        out.extra += dx.rows(first_extra, layout.extra_len());
        out
    }

    /// The estimate of error state `index` as a value (SI): velocity, biases, scale factors
    /// and augmented states have one; position and attitude live in `nav` as coordinates and
    /// a quaternion, so they have none.
    pub fn value_of(&self, layout: &StateLayout, index: usize) -> Option<f64> {
        let first_extra = layout.dim() - layout.extra_len();
        match index {
            i if (StateLayout::VEL..StateLayout::VEL + 3).contains(&i) => {
                Some(self.nav.v_ned_mps[i - StateLayout::VEL])
            }
            i if (StateLayout::ACCEL_BIAS..StateLayout::ACCEL_BIAS + 3).contains(&i) => {
                Some(self.imu.accel_bias_mps2[i - StateLayout::ACCEL_BIAS])
            }
            i if (StateLayout::GYRO_BIAS..StateLayout::GYRO_BIAS + 3).contains(&i) => {
                Some(self.imu.gyro_bias_radps[i - StateLayout::GYRO_BIAS])
            }
            i if layout
                .scale_factor_index()
                .is_some_and(|s| (s..s + 3).contains(&i)) =>
            {
                layout
                    .scale_factor_index()
                    .map(|s| self.imu.accel_scale_factor[i - s])
            }
            i if layout
                .scale_factor_index()
                .is_some_and(|s| (s + 3..s + 6).contains(&i)) =>
            {
                layout
                    .scale_factor_index()
                    .map(|s| self.imu.gyro_scale_factor[i - s - 3])
            }
            i if i >= first_extra && i < layout.dim() => Some(self.extra[i - first_extra]),
            _ => None,
        }
    }

    /// `self ⊟ other`: the error vector e with self = other ⊞ e (position in NED at `other`).
    pub fn boxminus(&self, layout: &StateLayout, other: &FilterState) -> DVector<f64> {
        let mut dx = DVector::zeros(layout.dim());
        let frame = LocalTangentFrame::new(other.nav.pos);
        dx.fixed_rows_mut::<3>(StateLayout::POS)
            .copy_from(&frame.ned_of(&self.nav.pos));
        dx.fixed_rows_mut::<3>(StateLayout::VEL)
            .copy_from(&(self.nav.v_ned_mps - other.nav.v_ned_mps));
        dx.fixed_rows_mut::<3>(StateLayout::ATT)
            .copy_from(&(self.nav.q_b_to_n * other.nav.q_b_to_n.inverse()).scaled_axis());
        dx.fixed_rows_mut::<3>(StateLayout::ACCEL_BIAS)
            .copy_from(&(self.imu.accel_bias_mps2 - other.imu.accel_bias_mps2));
        dx.fixed_rows_mut::<3>(StateLayout::GYRO_BIAS)
            .copy_from(&(self.imu.gyro_bias_radps - other.imu.gyro_bias_radps));
        if let Some(i) = layout.scale_factor_index() {
            dx.fixed_rows_mut::<3>(i)
                .copy_from(&(self.imu.accel_scale_factor - other.imu.accel_scale_factor));
            dx.fixed_rows_mut::<3>(i + 3)
                .copy_from(&(self.imu.gyro_scale_factor - other.imu.gyro_scale_factor));
        }
        let first_extra = layout.dim() - layout.extra_len();
        dx.rows_mut(first_extra, layout.extra_len())
            .copy_from(&(&self.extra - &other.extra));
        dx
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vanspr_geodesy::Geodetic;

    #[test]
    fn boxplus_and_boxminus_are_inverse() {
        let layout = StateLayout {
            scale_factors: true,
            time_offset: true,
            mount_rotation: true,
            baro_bias: true,
            consider: vec!["m [m]".into()],
        };
        let base = FilterState {
            nav: NavState {
                t_ns: 0,
                pos: Geodetic::from_degrees(34.0, -117.0, 1500.0),
                v_ned_mps: Vector3::new(80.0, -10.0, 5.0),
                q_b_to_n: UnitQuaternion::from_euler_angles(0.1, -0.1, 2.0),
            },
            imu: ImuCorrections::default(),
            extra: DVector::from_vec(vec![0.07, 0.001, -0.002, 0.003, -42.0, 0.02, 1.5]),
        };
        let dx = DVector::from_fn(layout.dim(), |i, _| {
            ((i as f64) * 0.37).sin() * if i < 3 { 20.0 } else { 0.01 }
        });
        let moved = base.boxplus(&layout, dx.as_view());
        let back = moved.boxminus(&layout, &base);
        // Position goes through ECEF, where a double resolves about 1e-9 m.
        assert!((&back - &dx).norm() < 1e-8, "{}", (back - &dx).transpose());
        assert!(base.boxminus(&layout, &base).norm() == 0.0);
    }
}
