//! NMEA 0183 sentences of a fix (GGA, RMC, VTG, GST), and a TCP server that sends them to
//! every client connected, as a GNSS receiver's network port does.
//!
//! Talker "GN" (a combined solution). Heights: GGA's altitude is above the EGM96 geoid with the
//! geoid's separation beside it, so that altitude plus separation is the solution's WGS-84
//! height. Quality: 1 while aided, 6 (estimated, dead reckoning) while coasting or
//! inconsistent; RMC and VTG say mode E then. GST's sigmas are the covariance's; GGA leaves
//! the satellite count and HDOP empty, having neither.

use std::io::Write;
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::{Arc, Mutex};

use vanspr_flight::realtime::Health;

use crate::clock::Utc;
use crate::estimate::LiveFix;

const KNOTS_PER_MPS: f64 = 3600.0 / 1852.0;

/// The XOR of the bytes between `$` and `*`.
pub fn checksum(body: &str) -> u8 {
    body.bytes().fold(0, |c, b| c ^ b)
}

/// `$body*HH\r\n`.
fn sentence(body: &str) -> String {
    format!("${body}*{:02X}\r\n", checksum(body))
}

fn hhmmss(utc: Option<&Utc>) -> String {
    utc.map_or_else(String::new, |u| {
        format!("{:02}{:02}{:05.2}", u.time.0, u.time.1, u.time.2)
    })
}

fn ddmmyy(utc: Option<&Utc>) -> String {
    utc.map_or_else(String::new, |u| {
        format!(
            "{:02}{:02}{:02}",
            u.date.2,
            u.date.1,
            u.date.0.rem_euclid(100)
        )
    })
}

/// Whole degrees and minutes of `deg_abs`, the minutes rounded to the seven decimals written
/// (so that 119.99999999 degrees is 120 degrees and 0 minutes, not 119 and 60).
fn degrees_minutes(deg_abs: f64) -> (u32, f64) {
    let ten_millionths = (deg_abs * 60.0 * 1e7).round();
    let whole = (ten_millionths / (60.0 * 1e7)).floor();
    (whole as u32, (ten_millionths - whole * 60.0 * 1e7) / 1e7)
}

/// Latitude as `ddmm.mmmmmmm,N` (seven decimals of a minute: 0.2 mm).
fn latitude(lat_deg: f64) -> String {
    let hemisphere = if lat_deg < 0.0 { 'S' } else { 'N' };
    let (deg, min) = degrees_minutes(lat_deg.abs());
    format!("{deg:02}{min:010.7},{hemisphere}")
}

/// Longitude as `dddmm.mmmmmmm,E`.
fn longitude(lon_deg: f64) -> String {
    let hemisphere = if lon_deg < 0.0 { 'W' } else { 'E' };
    let (deg, min) = degrees_minutes(lon_deg.abs());
    format!("{deg:03}{min:010.7},{hemisphere}")
}

fn aided(fix: &LiveFix) -> bool {
    fix.health == Health::Aided
}

/// Course over ground, degrees true, and ground speed, m/s.
fn course_speed(fix: &LiveFix) -> (f64, f64) {
    let v = fix.v_ned_mps;
    (v.y.atan2(v.x).to_degrees().rem_euclid(360.0), v.xy().norm())
}

/// The four sentences of `fix` at `utc` (None on a relative clock: the time fields are
/// empty), with the geoid `separation_m` above the ellipsoid there.
pub fn sentences(fix: &LiveFix, utc: Option<&Utc>, separation_m: f64) -> String {
    let (lat, lon) = (fix.pos.lat_deg(), fix.pos.lon_deg());
    let time = hhmmss(utc);
    let quality = if aided(fix) { 1 } else { 6 };
    let mode = if aided(fix) { 'A' } else { 'E' };
    let (course, speed) = course_speed(fix);
    // No satellites and no dilution of precision: the solution has no satellite geometry, and
    // its accuracy is GST's.
    let gga = format!(
        "GNGGA,{time},{},{},{quality},,,{:.3},M,{separation_m:.3},M,,",
        latitude(lat),
        longitude(lon),
        fix.pos.h_m - separation_m,
    );
    let rmc = format!(
        "GNRMC,{time},{},{},{},{:.3},{course:.2},{},,,{mode}",
        if aided(fix) { 'A' } else { 'V' },
        latitude(lat),
        longitude(lon),
        speed * KNOTS_PER_MPS,
        ddmmyy(utc),
    );
    let vtg = format!(
        "GNVTG,{course:.2},T,,M,{:.3},N,{:.3},K,{mode}",
        speed * KNOTS_PER_MPS,
        speed * 3.6
    );
    let (major, minor, bearing) = fix.error_ellipse();
    let sigma = fix.sigma_ned_m();
    let gst = format!(
        "GNGST,{time},{:.3},{major:.3},{minor:.3},{bearing:.1},{:.3},{:.3},{:.3}",
        (sigma.x * sigma.x + sigma.y * sigma.y + sigma.z * sigma.z).sqrt(),
        sigma.x,
        sigma.y,
        sigma.z
    );
    [gga, rmc, vtg, gst].iter().map(|b| sentence(b)).collect()
}

/// Sends NMEA to every client that connects to its port.
pub struct NmeaServer {
    clients: Arc<Mutex<Vec<TcpStream>>>,
    address: SocketAddr,
}

impl NmeaServer {
    /// Listen on `address` (`HOST:PORT`); a port in use is an error naming it.
    pub fn bind(address: &str) -> anyhow::Result<Self> {
        let listener = TcpListener::bind(address)
            .map_err(|e| anyhow::anyhow!("--nmea tcp:{address}: cannot listen there: {e}"))?;
        let address = listener.local_addr()?;
        let clients = Arc::new(Mutex::new(Vec::new()));
        let accepted = Arc::clone(&clients);
        std::thread::spawn(move || {
            for stream in listener.incoming().flatten() {
                let _ = stream.set_nodelay(true);
                let _ = stream.set_write_timeout(Some(std::time::Duration::from_millis(50)));
                if let Ok(mut clients) = accepted.lock() {
                    clients.push(stream);
                }
            }
        });
        Ok(Self { clients, address })
    }

    /// Where it listens.
    pub fn address(&self) -> SocketAddr {
        self.address
    }

    /// Send `text` to every client; a client that cannot take it is let go.
    pub fn send(&self, text: &str) -> usize {
        let Ok(mut clients) = self.clients.lock() else {
            return 0;
        };
        clients.retain_mut(|c| c.write_all(text.as_bytes()).is_ok());
        clients.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Matrix6, UnitQuaternion, Vector3, Vector6};
    use vanspr_geodesy::Geodetic;

    #[test]
    fn the_checksum_is_the_xor_of_the_body() {
        // The NMEA standard's own example sentence.
        assert_eq!(
            checksum("GPGGA,092750.000,5321.6802,N,00630.3372,W,1,8,1.03,61.7,M,55.2,M,,"),
            0x76
        );
    }

    #[test]
    fn coordinates_are_degrees_and_minutes_with_their_hemisphere() {
        assert_eq!(latitude(-33.5), "3330.0000000,S");
        assert_eq!(longitude(-120.25), "12015.0000000,W");
        assert_eq!(longitude(7.0), "00700.0000000,E");
        assert_eq!(longitude(-119.999_999_999_99), "12000.0000000,W");
    }

    #[test]
    fn a_coasting_fix_is_sent_as_dead_reckoning() {
        let fix = LiveFix {
            t_ns: 0,
            pos: Geodetic::from_degrees(35.0, -120.0, 100.0),
            v_ned_mps: Vector3::new(0.0, 10.0, 0.0),
            q_b_to_n: UnitQuaternion::identity(),
            w_body_radps: Vector3::zeros(),
            cov_vel_ned: Matrix3::identity(),
            cov_pose: Matrix6::from_diagonal(&Vector6::new(4.0, 1.0, 9.0, 1.0, 1.0, 1.0)),
            rate_var: Vector3::zeros(),
            health: Health::Coasting,
            carried_s: 0.0,
        };
        let text = sentences(&fix, None, -33.0);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 4);
        assert!(
            lines[0].starts_with("$GNGGA,,3500.0000000,N,12000.0000000,W,6,"),
            "{}",
            lines[0]
        );
        assert!(lines[0].contains(",133.000,M,-33.000,M,"), "{}", lines[0]);
        assert!(
            lines[1].contains(",V,") && lines[1].contains(",90.00,"),
            "{}",
            lines[1]
        );
        assert!(
            lines[3].contains(",2.000,1.000,0.0,2.000,1.000,3.000*"),
            "{}",
            lines[3]
        );
        for line in lines {
            let (body, sum) = line[1..].split_once('*').expect("checksum");
            assert_eq!(u8::from_str_radix(sum, 16).expect("hex"), checksum(body));
        }
    }
}
