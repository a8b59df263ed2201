//! IMU rows from an autopilot over MAVLink (UDP), for a live run beside it:
//! `HIGHRES_IMU` (m/s^2, rad/s, `time_usec`) or `SCALED_IMU` (mG, mrad/s, `time_boot_ms`),
//! MAVLink 1 or 2, each read in the sensor's own axes (`imu0/sensor.yaml`'s `T_BS` places it).
//!
//! The time base is the message's: `time_usec` (or `time_boot_ms`) as nanoseconds on the run's
//! clock, so `run.toml`'s handoff must be stamped in it (a PX4 log's "relative" epoch: time
//! since boot). The stream is checked as it comes: a row not after the one before, or not
//! finite, is set aside and counted; a clock that jumps by more than [`MAX_GAP_S`] ends the
//! run with an error; so do no IMU within the wait given (by default [`FIRST_ROW_WITHIN_S`])
//! and a first row far from the handoff. [`SILENCE_ENDS_S`] without a row ends the stream: the flight is over.

use std::collections::BTreeMap;
use std::net::UdpSocket;
use std::sync::Arc;
use std::time::{Duration, Instant};

use mavlink::dialects::common::{HighresImuUpdatedFlags, MavMessage};
use mavlink::error::MessageReadError;
use mavlink::MavlinkReader;
use nalgebra::Vector3;
use vanspr_flight::imu_feed::LiveImu;
use vanspr_inertial::ImuSample;

/// The longest wait for the first IMU message where none is given, seconds.
pub const FIRST_ROW_WITHIN_S: f64 = 30.0;
/// Seconds without a row that end the stream.
pub const SILENCE_ENDS_S: f64 = 2.0;
/// The largest step between rows, seconds: beyond it the clock jumped.
pub const MAX_GAP_S: f64 = 1.0;
/// The farthest the first row may lie after the handoff, seconds.
pub const FIRST_ROW_AFTER_HANDOFF_S: f64 = 5.0;
const STANDARD_GRAVITY_MPS2: f64 = 9.806_65;

/// An IMU reading from a message: stamp (ns), angular rate (rad/s), specific force (m/s^2).
type Reading = (i64, Vector3<f64>, Vector3<f64>);

/// The IMU reading a message carries, if it is one with its acceleration and rate updated.
fn reading(message: &MavMessage) -> Option<Reading> {
    match message {
        MavMessage::HIGHRES_IMU(m) => {
            let needed = HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_XACC
                | HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_YACC
                | HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_ZACC
                | HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_XGYRO
                | HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_YGYRO
                | HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_ZGYRO;
            // A sender that sets no flags at all says nothing either way.
            if !m.fields_updated.is_empty() && !m.fields_updated.contains(needed) {
                return None;
            }
            Some((
                i64::try_from(m.time_usec).ok()?.checked_mul(1000)?,
                Vector3::new(m.xgyro, m.ygyro, m.zgyro).cast(),
                Vector3::new(m.xacc, m.yacc, m.zacc).cast(),
            ))
        }
        MavMessage::SCALED_IMU(m) => Some((
            i64::from(m.time_boot_ms) * 1_000_000,
            Vector3::new(m.xgyro, m.ygyro, m.zgyro).cast::<f64>() * 1e-3,
            Vector3::new(m.xacc, m.yacc, m.zacc).cast::<f64>() * (1e-3 * STANDARD_GRAVITY_MPS2),
        )),
        _ => None,
    }
}

/// What the stream has given so far.
struct Stream {
    address: String,
    handoff_ns: i64,
    last_ns: Option<i64>,
    set_aside: BTreeMap<&'static str, usize>,
}

impl Stream {
    /// Take one reading: the row it makes, or None where it is set aside; an error where the
    /// stream cannot go on.
    fn take(&mut self, (t_ns, w, f): Reading) -> Result<Option<ImuSample>, String> {
        if !(w.iter().chain(f.iter()).all(|v| v.is_finite())) {
            *self.set_aside.entry("not finite").or_default() += 1;
            return Ok(None);
        }
        if t_ns <= self.handoff_ns {
            *self
                .set_aside
                .entry("at or before the handoff")
                .or_default() += 1;
            return Ok(None);
        }
        let interval_start_ns = match self.last_ns {
            None => {
                let after_s = (t_ns - self.handoff_ns) as f64 * 1e-9;
                if after_s > FIRST_ROW_AFTER_HANDOFF_S {
                    return Err(format!(
                        "{}: the first IMU row is stamped {t_ns} ns, {after_s:.1} s after the handoff ({} ns): is run.toml stamped in the autopilot's clock (time since boot for a \"relative\" epoch)?",
                        self.address, self.handoff_ns
                    ));
                }
                self.handoff_ns
            }
            Some(last) if t_ns <= last => {
                *self
                    .set_aside
                    .entry("not after the row before")
                    .or_default() += 1;
                return Ok(None);
            }
            Some(last) if (t_ns - last) as f64 * 1e-9 > MAX_GAP_S => {
                return Err(format!(
                    "{}: the IMU's clock jumps from {last} ns to {t_ns} ns ({:.1} s): a rebooted autopilot or a changed time base",
                    self.address,
                    (t_ns - last) as f64 * 1e-9
                ));
            }
            Some(last) => last,
        };
        self.last_ns = Some(t_ns);
        Ok(Some(ImuSample {
            t_ns,
            interval_start_ns,
            w_radps: w,
            f_mps2: f,
        }))
    }
}

/// A MAVLink listener, bound and ready.
pub struct ImuReceiver {
    socket: UdpSocket,
    address: String,
    first_row_within_s: f64,
}

/// How long one wait for a datagram lasts before the silence is looked at.
const RECEIVE_TIMEOUT: Duration = Duration::from_millis(50);

impl ImuReceiver {
    /// Listen on `udp:HOST:PORT`, waiting at most `first_row_within_s` for the first IMU
    /// message; a port in use is an error naming it.
    pub fn bind(address: &str, first_row_within_s: f64) -> anyhow::Result<Self> {
        let host_port = address.strip_prefix("udp:").ok_or_else(|| {
            anyhow::anyhow!("--imu-mavlink {address}: give udp:HOST:PORT (MAVLink over UDP)")
        })?;
        let socket = UdpSocket::bind(host_port)
            .and_then(|s| s.set_read_timeout(Some(RECEIVE_TIMEOUT)).map(|()| s))
            .map_err(|e| anyhow::anyhow!("--imu-mavlink {address}: cannot listen there: {e}"))?;
        Ok(Self {
            socket,
            address: address.to_string(),
            first_row_within_s,
        })
    }

    /// Receive into `feed` on a thread of its own until the stream ends, the rows stamped
    /// after `handoff_ns`.
    pub fn spawn(self, feed: Arc<LiveImu>, handoff_ns: i64) -> std::thread::JoinHandle<()> {
        std::thread::spawn(move || {
            let result = self.receive(&feed, handoff_ns);
            feed.end(result);
        })
    }

    fn receive(&self, feed: &LiveImu, handoff_ns: i64) -> Result<(), String> {
        let mut stream = Stream {
            address: self.address.clone(),
            handoff_ns,
            last_ns: None,
            set_aside: BTreeMap::new(),
        };
        let started = Instant::now();
        let mut last_row_at: Option<Instant> = None;
        let mut others: BTreeMap<String, usize> = BTreeMap::new();
        let mut undecodable = 0usize;
        let mut datagram = vec![0u8; 65_536];
        let result = loop {
            match self.socket.recv(&mut datagram) {
                Ok(n) => {
                    // Each datagram is parsed on its own: a damaged one cannot swallow the
                    // messages of the next.
                    let messages = messages_in(&datagram[..n], &mut undecodable);
                    let mut failed = None;
                    for message in messages {
                        match reading(&message) {
                            Some(r) => match stream.take(r) {
                                Ok(Some(row)) => {
                                    feed.push(row);
                                    last_row_at = Some(Instant::now());
                                }
                                Ok(None) => {}
                                Err(e) => {
                                    failed = Some(e);
                                    break;
                                }
                            },
                            None => *others.entry(message_name(&message)).or_default() += 1,
                        }
                    }
                    if let Some(e) = failed {
                        break Err(e);
                    }
                }
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) =>
                {
                    let silent = last_row_at.map_or(started.elapsed(), |at| at.elapsed());
                    match last_row_at {
                        Some(_) if silent.as_secs_f64() >= SILENCE_ENDS_S => break Ok(()),
                        None if silent.as_secs_f64() >= self.first_row_within_s => {
                            let seen = match others.is_empty() {
                                true => "no MAVLink message at all".to_string(),
                                false => others
                                    .iter()
                                    .map(|(k, n)| format!("{k} x{n}"))
                                    .collect::<Vec<_>>()
                                    .join(", "),
                            };
                            break Err(format!(
                                "{}: no HIGHRES_IMU or SCALED_IMU with its rates and accelerations in {} s ({seen})",
                                self.address, self.first_row_within_s
                            ));
                        }
                        _ => {}
                    }
                }
                Err(e) => break Err(format!("{}: cannot receive: {e}", self.address)),
            }
        };
        for (why, n) in &stream.set_aside {
            feed.note(format!("{n} IMU rows set aside: {why}"));
        }
        if undecodable > 0 {
            feed.note(format!("{undecodable} MAVLink frames that did not decode"));
        }
        result
    }
}

/// The messages of one datagram, MAVLink 1 or 2, CRC-checked; a frame that does not decode
/// (a bad CRC, a message of no known kind) is counted in `undecodable` and skipped.
fn messages_in(datagram: &[u8], undecodable: &mut usize) -> Vec<MavMessage> {
    let mut reader = MavlinkReader::new(datagram);
    let mut messages = Vec::new();
    // Every attempt consumes at least a byte, so this many bound the loop.
    for _ in 0..=datagram.len() {
        match reader.read_any_message::<MavMessage>() {
            Ok((_, message)) => messages.push(message),
            Err(MessageReadError::Parse(_)) => *undecodable += 1,
            Err(MessageReadError::Io(_)) => break,
        }
    }
    messages
}

fn message_name(message: &MavMessage) -> String {
    format!("{message:?}")
        .split(['(', ' ', '{'])
        .next()
        .unwrap_or("?")
        .to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stream() -> Stream {
        Stream {
            address: "udp:test".into(),
            handoff_ns: 1_000_000_000,
            last_ns: None,
            set_aside: BTreeMap::new(),
        }
    }

    fn at(t_ns: i64) -> Reading {
        (t_ns, Vector3::zeros(), Vector3::new(0.0, 0.0, -9.8))
    }

    #[test]
    fn rows_follow_the_handoff_and_a_jumping_clock_ends_the_stream() {
        let mut s = stream();
        assert_eq!(s.take(at(900_000_000)), Ok(None));
        let first = s.take(at(1_010_000_000)).expect("ok").expect("a row");
        assert_eq!(first.interval_start_ns, 1_000_000_000);
        assert_eq!(s.take(at(1_010_000_000)), Ok(None));
        let next = s.take(at(1_020_000_000)).expect("ok").expect("a row");
        assert_eq!(next.interval_start_ns, 1_010_000_000);
        let jump = s.take(at(3_020_000_000)).expect_err("a jump");
        assert!(jump.contains("clock jumps"), "{jump}");
        assert_eq!(s.set_aside["at or before the handoff"], 1);
        assert_eq!(s.set_aside["not after the row before"], 1);
    }

    /// Datagrams of garbage and a message of no IMU before two HIGHRES_IMU: the garbage is
    /// skipped, the other message named nowhere but counted, and both rows taken; the
    /// stream ends after its silence.
    #[test]
    fn garbage_on_the_port_is_skipped_and_the_imu_rows_taken() {
        use mavlink::dialects::common::{HEARTBEAT_DATA, HIGHRES_IMU_DATA};
        use mavlink::{MavConnection, MavHeader, MavlinkVersion};
        let port = std::net::UdpSocket::bind("127.0.0.1:0")
            .and_then(|s| s.local_addr())
            .expect("a free port")
            .port();
        let receiver = ImuReceiver::bind(&format!("udp:127.0.0.1:{port}"), 5.0).expect("bound");
        let feed = Arc::new(LiveImu::default());
        let handle = receiver.spawn(Arc::clone(&feed), 1_000_000_000);
        let raw = std::net::UdpSocket::bind("127.0.0.1:0").expect("a socket");
        for garbage in [
            &[0xFDu8, 0xFF, 0, 0, 0, 1, 1, 105][..],
            &[0u8; 40],
            &[0xFE; 3],
        ] {
            raw.send_to(garbage, ("127.0.0.1", port)).expect("sent");
        }
        let mut sender =
            mavlink::connect::<MavMessage>(&format!("udpout:127.0.0.1:{port}")).expect("a sender");
        sender.set_protocol_version(MavlinkVersion::V2);
        let header = MavHeader::default();
        sender
            .send(&header, &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()))
            .expect("sent");
        for (k, t_us) in [1_010_000u64, 1_020_000].into_iter().enumerate() {
            let imu = HIGHRES_IMU_DATA {
                time_usec: t_us,
                zacc: -9.8,
                xgyro: 0.01 * (k + 1) as f32,
                fields_updated: HighresImuUpdatedFlags::all(),
                ..HIGHRES_IMU_DATA::default()
            };
            sender
                .send(&header, &MavMessage::HIGHRES_IMU(imu))
                .expect("sent");
        }
        handle.join().expect("the receiver ends");
        assert_eq!(feed.failure(), None);
        let rows = feed.arrived_from(0);
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[0].t_ns, 1_010_000_000);
        assert_eq!(rows[0].interval_start_ns, 1_000_000_000);
        assert!((rows[1].w_radps.x - 0.02).abs() < 1e-7 && (rows[1].f_mps2.z + 9.8).abs() < 1e-6);
    }

    /// 20,000 datagrams of random bytes and of a valid HIGHRES_IMU frame with bytes changed,
    /// cut or repeated go through the datagram parser without a panic, and no changed frame
    /// decodes unless its CRC still checks.
    #[test]
    fn damaged_and_random_datagrams_never_panic_the_parser() {
        use mavlink::dialects::common::HIGHRES_IMU_DATA;
        use mavlink::{MAVLinkV2MessageRaw, MavHeader};
        let mut raw = MAVLinkV2MessageRaw::new();
        let imu = HIGHRES_IMU_DATA {
            time_usec: 1_010_000,
            zacc: -9.8,
            fields_updated: HighresImuUpdatedFlags::all(),
            ..HIGHRES_IMU_DATA::default()
        };
        raw.serialize_message(MavHeader::default(), &MavMessage::HIGHRES_IMU(imu));
        let valid = raw.raw_bytes().to_vec();
        let mut undecodable = 0;
        assert_eq!(messages_in(&valid, &mut undecodable).len(), 1);
        // xorshift64: a fixed sequence, so that a failure repeats.
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        for case in 0..20_000 {
            let datagram: Vec<u8> = match case % 4 {
                0 => (0..next() % 300).map(|_| next() as u8).collect(),
                1 => {
                    let mut d = valid.clone();
                    let at = (next() as usize) % d.len();
                    d[at] ^= 1 << (next() % 8);
                    d
                }
                2 => valid[..(next() as usize) % valid.len()].to_vec(),
                _ => {
                    let mut d = valid.repeat(1 + (next() % 3) as usize);
                    let at = (next() as usize) % d.len();
                    d[at] = next() as u8;
                    d
                }
            };
            for message in messages_in(&datagram, &mut undecodable) {
                // A frame that decodes has a checked CRC: its reading is the sent one or none.
                if let Some((t_ns, _, f)) = reading(&message) {
                    assert!(
                        t_ns == 1_010_000_000 || case % 4 == 0,
                        "case {case}: {t_ns}"
                    );
                    assert!(f.iter().all(|v| v.is_finite()) || case % 4 == 0);
                }
            }
        }
    }

    #[test]
    fn a_first_row_far_from_the_handoff_names_the_clock() {
        let err = stream().take(at(60_000_000_000)).expect_err("far");
        assert!(err.contains("autopilot's clock"), "{err}");
    }
}
