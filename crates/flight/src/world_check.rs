//! Whether a world can serve a log's vision at all, checked before anything is rendered: a
//! world with no imagery renders blank views, and a world the aircraft cannot reach in the
//! run's time renders nothing, so either would fly the whole run inertially with every frame
//! "starved" and no word of why.

use vanspr_geodesy::{Geodetic, LocalTangentFrame};
use vanspr_runlog::RunLog;
use vanspr_world::metadata::level_0_extent_ne_m;
use vanspr_world::World;

use crate::FlightError;

/// The least distance beyond the aircraft's reach at which the ground can still be in view.
const MIN_VIEW_RANGE_M: f64 = 5_000.0;
/// The view range per metre of height above the world's origin: a camera pitched down 6°
/// sees this far.
const VIEW_RANGE_PER_HEIGHT: f64 = 10.0;
/// The speed margin over the handoff's: the run may accelerate.
const SPEED_MARGIN: f64 = 1.5;

/// Refuse a world that cannot serve the log's vision: no imagery, or terrain beyond reach.
pub fn check_world_for_vision(log: &RunLog, world: &World) -> Result<(), FlightError> {
    if world.metadata.imagery_layers.is_empty() {
        return Err(FlightError::WorldUnusable {
            world: world.metadata.name.clone(),
            why: "it has no imagery, so its rendered views are blank terrain with nothing to match; build it with [[imagery]], or fly with --update landmarks or --mode ins".into(),
        });
    }
    let init = &log.run.init;
    let o = world.metadata.origin;
    let local = LocalTangentFrame::new(Geodetic::from_degrees(o[0], o[1], o[2]));
    let handoff = local.ned_of(&Geodetic::from_degrees(
        init.lat_deg,
        init.lon_deg,
        init.h_m,
    ));
    let [south, west, north, east] = level_0_extent_ne_m(&world.metadata.terrain);
    let outside_n = (south - handoff.x).max(handoff.x - north).max(0.0);
    let outside_e = (west - handoff.y).max(handoff.y - east).max(0.0);
    let distance_m = outside_n.hypot(outside_e);
    // A live IMU stream's end is not known: the frames' span stands for it.
    let last_ns = log.imu.samples.last().map(|s| s.t_ns).or_else(|| {
        log.camera
            .as_ref()
            .and_then(|c| c.frames.last())
            .map(|f| f.t_ns)
    });
    let duration_s = last_ns.map_or(0.0, |t| (t - init.timestamp_ns) as f64 * 1e-9);
    let [vn, ve, _] = init.vel_ned_mps;
    let [sn, se, _] = init.sigma_pos_ned_m;
    let view_m = MIN_VIEW_RANGE_M.max(VIEW_RANGE_PER_HEIGHT * -handoff.z);
    let reach_m = SPEED_MARGIN * vn.hypot(ve) * duration_s + 3.0 * sn.hypot(se) + view_m;
    if distance_m > reach_m {
        return Err(FlightError::WorldUnusable {
            world: world.metadata.name.clone(),
            why: format!(
                "the handoff is {:.1} km outside its terrain, and in the run's {duration_s:.0} s at {:.0} m/s the camera cannot see it (reach {:.1} km, view included): is this the log's world?",
                distance_m / 1e3,
                vn.hypot(ve),
                reach_m / 1e3
            ),
        });
    }
    Ok(())
}
