//! A solution's time as the outputs state it: GPS week and time of week for MAVLink, UTC for
//! NMEA, from the run's epoch (`run.toml`). A run on its own clock (epoch "relative", as a
//! flight controller's log without GNSS time) is given the computer's UTC at each output's
//! instant instead (`Realtime::unix_ns_of`).

use vanspr_runlog::Epoch;

/// GPS time runs ahead of UTC by the leap seconds since 1980: 18 s since 2017-01-01, and none
/// has been announced since.
pub const GPS_MINUS_UTC_S: i64 = 18;
/// From the Unix epoch to the GPS epoch (1980-01-06 00:00:00 UTC), seconds.
const GPS_EPOCH_UNIX_S: i64 = 315_964_800;
const WEEK_S: i64 = 604_800;

/// Nanoseconds since the GPS epoch of the run-clock time `t_ns`; None on a relative clock.
pub fn gps_ns(epoch: Epoch, t_ns: i64) -> Option<i64> {
    match epoch {
        Epoch::Gps => Some(t_ns),
        Epoch::Unix => {
            Some(t_ns - GPS_EPOCH_UNIX_S * 1_000_000_000 + GPS_MINUS_UTC_S * 1_000_000_000)
        }
        Epoch::Relative => None,
    }
}

/// GPS week and milliseconds into it.
pub fn gps_week_ms(gps_ns: i64) -> (u16, u32) {
    let ms = gps_ns.div_euclid(1_000_000);
    let week = ms.div_euclid(WEEK_S * 1000);
    (
        week.clamp(0, u16::MAX as i64) as u16,
        ms.rem_euclid(WEEK_S * 1000) as u32,
    )
}

/// A UTC instant, broken down as NMEA writes it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Utc {
    /// Year, month (1-12), day (1-31).
    pub date: (i64, u32, u32),
    /// Hours, minutes, seconds (with the fraction).
    pub time: (u32, u32, f64),
}

/// The UTC of GPS time `gps_ns`.
pub fn utc_of_gps(gps_ns: i64) -> Utc {
    let unix_ns = gps_ns + (GPS_EPOCH_UNIX_S - GPS_MINUS_UTC_S) * 1_000_000_000;
    let secs = unix_ns.div_euclid(1_000_000_000);
    let frac = unix_ns.rem_euclid(1_000_000_000) as f64 * 1e-9;
    let days = secs.div_euclid(86_400);
    let of_day = secs.rem_euclid(86_400);
    Utc {
        date: civil_from_days(days),
        time: (
            (of_day / 3600) as u32,
            ((of_day % 3600) / 60) as u32,
            (of_day % 60) as f64 + frac,
        ),
    }
}

/// Howard Hinnant's days-from-civil inverse: the proleptic Gregorian date `days` after
/// 1970-01-01.
fn civil_from_days(days: i64) -> (i64, u32, u32) {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let month = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let year = yoe + era * 400 + i64::from(month <= 2);
    (year, month, day)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gps_week_and_utc_agree_with_known_dates() {
        // 2026-12-24 00:00:00 UTC is Unix 1798070400; GPS week 2450 began on 2026-12-20.
        let unix_ns = 1_798_070_400i64 * 1_000_000_000;
        let gps = gps_ns(Epoch::Unix, unix_ns).expect("gps");
        let (week, ms) = gps_week_ms(gps);
        assert_eq!(week, 2450);
        assert_eq!(ms, (4 * 86_400 + 18) * 1000);
        let utc = utc_of_gps(gps);
        assert_eq!(utc.date, (2026, 12, 24));
        assert_eq!((utc.time.0, utc.time.1), (0, 0));
        assert!(utc.time.2.abs() < 1e-9);
        // The GPS epoch itself.
        assert_eq!(utc_of_gps(0).date, (1980, 1, 5));
        assert_eq!(gps_ns(Epoch::Relative, 5), None);
    }
}
