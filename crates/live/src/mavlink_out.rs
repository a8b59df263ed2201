//! The solution to an autopilot over MAVLink 2 (UDP): `HEARTBEAT` once a second as an onboard
//! computer, `ODOMETRY` (pose, velocity, their covariances) and `GPS_INPUT` (a GNSS substitute
//! with its accuracies) at the output rate. While the estimate is coasting or inconsistent,
//! `GPS_INPUT` says "no fix" and `ODOMETRY`'s quality drops; their accuracies stay the
//! covariance's, so a receiver is never handed a confident fix.

use mavlink::dialects::common::{
    GpsFixType, GpsInputIgnoreFlags, MavAutopilot, MavFrame, MavMessage, MavModeFlag, MavState,
    MavType, GPS_INPUT_DATA, HEARTBEAT_DATA, ODOMETRY_DATA,
};
use mavlink::{MavConnection, MavHeader, MavlinkVersion};
use nalgebra::Vector3;
use vanspr_flight::realtime::Health;
use vanspr_geodesy::LocalTangentFrame;

use crate::estimate::LiveFix;

/// The component the messages come from: MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY.
pub const COMPONENT_ID: u8 = 197;

/// A MAVLink 2 stream to one UDP peer.
pub struct MavlinkSender {
    connection: Box<dyn MavConnection<MavMessage> + Send + Sync>,
    system_id: u8,
    sequence: u8,
    address: String,
}

impl MavlinkSender {
    /// To `udp:HOST:PORT`, as system `system_id` (the autopilot's own, for a companion).
    pub fn connect(address: &str, system_id: u8) -> anyhow::Result<Self> {
        let host_port = address.strip_prefix("udp:").ok_or_else(|| {
            anyhow::anyhow!("--mavlink {address}: give udp:HOST:PORT (MAVLink over UDP)")
        })?;
        let mut connection = mavlink::connect::<MavMessage>(&format!("udpout:{host_port}"))
            .map_err(|e| anyhow::anyhow!("--mavlink {address}: cannot reach it: {e}"))?;
        connection.set_protocol_version(MavlinkVersion::V2);
        Ok(Self {
            connection: Box::new(connection),
            system_id,
            sequence: 0,
            address: address.to_string(),
        })
    }

    fn send(&mut self, message: &MavMessage) -> anyhow::Result<()> {
        let header = MavHeader {
            system_id: self.system_id.into(),
            component_id: COMPONENT_ID,
            sequence: self.sequence,
        };
        self.sequence = self.sequence.wrapping_add(1);
        self.connection
            .send(&header, message)
            .map(|_| ())
            .map_err(|e| anyhow::anyhow!("--mavlink {}: {e}", self.address))
    }

    /// `HEARTBEAT`: an onboard computer, active, or critical while the estimate is
    /// inconsistent.
    pub fn heartbeat(&mut self, health: Health) -> anyhow::Result<()> {
        self.send(&MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: match health {
                Health::Inconsistent => MavState::MAV_STATE_CRITICAL,
                _ => MavState::MAV_STATE_ACTIVE,
            },
            mavlink_version: 3,
        }))
    }

    /// `ODOMETRY` and `GPS_INPUT` of `fix`; positions in `local`'s NED frame for ODOMETRY;
    /// `time_usec` on the run's clock; GPS week and time of week where the clock has them;
    /// altitude above the geoid, `separation_m` above the ellipsoid there.
    pub fn fix(
        &mut self,
        fix: &LiveFix,
        local: &LocalTangentFrame,
        gps_week_ms: Option<(u16, u32)>,
        separation_m: f64,
    ) -> anyhow::Result<()> {
        let time_usec = u64::try_from(fix.t_ns.div_euclid(1000)).unwrap_or(0);
        self.send(&MavMessage::ODOMETRY(odometry(fix, local, time_usec)))?;
        let (time_week, time_week_ms) = gps_week_ms.unwrap_or((0, 0));
        let fix_type = match fix.health {
            Health::Aided => GpsFixType::GPS_FIX_TYPE_3D_FIX,
            Health::Coasting | Health::Inconsistent => GpsFixType::GPS_FIX_TYPE_NO_FIX,
        };
        let v = fix.v_ned_mps;
        let horizontal = fix.horizontal_sigma_m();
        self.send(&MavMessage::GPS_INPUT(GPS_INPUT_DATA {
            time_usec,
            time_week_ms,
            lat: (fix.pos.lat_deg() * 1e7).round() as i32,
            lon: (fix.pos.lon_deg() * 1e7).round() as i32,
            alt: (fix.pos.h_m - separation_m) as f32,
            // No satellite geometry, so no dilution of precision: the accuracies are stated
            // directly, and the DOP fields are flagged to be ignored.
            hdop: 0.0,
            vdop: 0.0,
            vn: v.x as f32,
            ve: v.y as f32,
            vd: v.z as f32,
            speed_accuracy: fix.speed_sigma_mps() as f32,
            horiz_accuracy: horizontal as f32,
            vert_accuracy: fix.vertical_sigma_m() as f32,
            ignore_flags: GpsInputIgnoreFlags::GPS_INPUT_IGNORE_FLAG_HDOP
                | GpsInputIgnoreFlags::GPS_INPUT_IGNORE_FLAG_VDOP,
            time_week,
            gps_id: 0,
            fix_type,
            satellites_visible: 0,
        }))
    }
}

/// Upper triangle of a symmetric 6x6, row by row (MAVLink's covariance layout).
fn upper_triangle(m: &nalgebra::Matrix6<f64>) -> [f32; 21] {
    let mut out = [0f32; 21];
    let mut k = 0;
    for i in 0..6 {
        for j in i..6 {
            out[k] = m[(i, j)] as f32;
            k += 1;
        }
    }
    out
}

/// `ODOMETRY` of `fix`: pose in `local`'s NED frame (MAV_FRAME_LOCAL_NED), velocity in NED
/// too, body rates in FRD; covariances of position and attitude (roll, pitch, yaw) and of
/// velocity and body rates.
fn odometry(fix: &LiveFix, local: &LocalTangentFrame, time_usec: u64) -> ODOMETRY_DATA {
    let p: Vector3<f64> = local.ned_of(&fix.pos);
    let q = fix.q_b_to_n.quaternion();
    let mut velocity = nalgebra::Matrix6::zeros();
    velocity
        .fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&fix.cov_vel_ned);
    for k in 0..3 {
        velocity[(3 + k, 3 + k)] = fix.rate_var[k];
    }
    ODOMETRY_DATA {
        time_usec,
        x: p.x as f32,
        y: p.y as f32,
        z: p.z as f32,
        q: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
        vx: fix.v_ned_mps.x as f32,
        vy: fix.v_ned_mps.y as f32,
        vz: fix.v_ned_mps.z as f32,
        rollspeed: fix.w_body_radps.x as f32,
        pitchspeed: fix.w_body_radps.y as f32,
        yawspeed: fix.w_body_radps.z as f32,
        pose_covariance: upper_triangle(&fix.cov_pose),
        velocity_covariance: upper_triangle(&velocity),
        frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
        child_frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_covariance_goes_row_by_row_along_the_upper_triangle() {
        let m = nalgebra::Matrix6::from_fn(|i, j| (10 * i.min(j) + i.max(j)) as f64);
        let t = upper_triangle(&m);
        assert_eq!(&t[..6], &[0.0, 1.0, 2.0, 3.0, 4.0, 5.0]);
        assert_eq!(&t[6..11], &[11.0, 12.0, 13.0, 14.0, 15.0]);
        assert_eq!(t[20], 55.0);
    }
}
