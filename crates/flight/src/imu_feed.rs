//! The IMU rows as the filter reads them: a log's, all there from the start, or a live
//! stream's, arriving as the autopilot sends them (`vanspr fly --imu-mavlink`). Reading a
//! live row that has not arrived waits for it; a stream that has ended has no more.

use std::sync::{Condvar, Mutex, MutexGuard};

use vanspr_inertial::ImuSample;
use vanspr_runlog::RunLog;

use crate::options::RunOptions;

/// Rows in time order, read by index.
pub trait ImuRows: Sync {
    /// Row `i`; a live stream waits for it, and gives None once it has ended before it.
    fn row(&self, i: usize) -> Option<ImuSample>;
    /// Rows `start..end`, every one of which [`Self::row`] has given.
    fn rows(&self, start: usize, end: usize) -> Vec<ImuSample>;
    /// The rows whose intervals end within `half_ns` of `t_ns` (at least the nearest one); a
    /// live stream waits until a row past the window has arrived or the stream has ended.
    fn around(&self, t_ns: i64, half_ns: i64) -> Vec<ImuSample>;
    /// The last row's stamp, where it is known: a log's, or an ended stream's.
    fn last_ns(&self) -> Option<i64>;
}

impl ImuRows for Vec<ImuSample> {
    fn row(&self, i: usize) -> Option<ImuSample> {
        self.get(i).copied()
    }

    fn rows(&self, start: usize, end: usize) -> Vec<ImuSample> {
        self[start..end].to_vec()
    }

    fn around(&self, t_ns: i64, half_ns: i64) -> Vec<ImuSample> {
        rows_around(self, t_ns, half_ns).to_vec()
    }

    fn last_ns(&self) -> Option<i64> {
        self.last().map(|r| r.t_ns)
    }
}

/// The rows whose intervals end within `half_width_ns` of `t_ns` (at least the nearest row).
pub fn rows_around(rows: &[ImuSample], t_ns: i64, half_width_ns: i64) -> &[ImuSample] {
    let lo = rows.partition_point(|r| r.t_ns < t_ns - half_width_ns);
    let hi = rows.partition_point(|r| r.t_ns <= t_ns + half_width_ns);
    if hi > lo {
        &rows[lo..hi]
    } else {
        &rows[lo.min(rows.len().saturating_sub(1))..(lo + 1).min(rows.len())]
    }
}

#[derive(Default)]
struct Arrived {
    rows: Vec<ImuSample>,
    /// Set when the stream ends: Ok for its end, Err for why it failed.
    ended: Option<Result<(), String>>,
    /// What the receiver set aside, by kind, for `summary.json`.
    notes: Vec<String>,
}

/// A live stream of IMU rows, shared by its receiver and the run.
#[derive(Default)]
pub struct LiveImu {
    arrived: Mutex<Arrived>,
    signal: Condvar,
}

impl LiveImu {
    fn lock(&self) -> MutexGuard<'_, Arrived> {
        self.arrived.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// One more row (the receiver checks that it follows the one before).
    pub fn push(&self, row: ImuSample) {
        self.lock().rows.push(row);
        self.signal.notify_all();
    }

    /// The stream is over: `Ok` at its end, `Err` with why it failed.
    pub fn end(&self, result: Result<(), String>) {
        let mut arrived = self.lock();
        arrived.ended.get_or_insert(result);
        drop(arrived);
        self.signal.notify_all();
    }

    /// Something the receiver set aside (rows dropped and why).
    pub fn note(&self, note: String) {
        self.lock().notes.push(note);
    }

    /// What the receiver set aside.
    pub fn notes(&self) -> Vec<String> {
        self.lock().notes.clone()
    }

    /// Rows arrived so far.
    pub fn len(&self) -> usize {
        self.lock().rows.len()
    }

    /// Whether none has arrived.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Rows from `start` arrived so far.
    pub fn arrived_from(&self, start: usize) -> Vec<ImuSample> {
        let arrived = self.lock();
        arrived
            .rows
            .get(start..)
            .map_or_else(Vec::new, <[_]>::to_vec)
    }

    /// Why the stream failed, if it did.
    pub fn failure(&self) -> Option<String> {
        self.lock().ended.clone().and_then(Result::err)
    }

    /// Whether the stream has ended.
    pub fn has_ended(&self) -> bool {
        self.lock().ended.is_some()
    }

    /// Wait until `ready` holds of what has arrived, or the stream has ended.
    fn wait_for(&self, ready: impl Fn(&Arrived) -> bool) -> MutexGuard<'_, Arrived> {
        let mut arrived = self.lock();
        while !ready(&arrived) && arrived.ended.is_none() {
            arrived = self.signal.wait(arrived).unwrap_or_else(|p| p.into_inner());
        }
        arrived
    }
}

impl ImuRows for LiveImu {
    fn row(&self, i: usize) -> Option<ImuSample> {
        self.wait_for(|a| a.rows.len() > i).rows.get(i).copied()
    }

    fn rows(&self, start: usize, end: usize) -> Vec<ImuSample> {
        self.lock().rows[start..end].to_vec()
    }

    fn around(&self, t_ns: i64, half_ns: i64) -> Vec<ImuSample> {
        let arrived = self.wait_for(|a| a.rows.last().is_some_and(|r| r.t_ns > t_ns + half_ns));
        rows_around(&arrived.rows, t_ns, half_ns).to_vec()
    }

    fn last_ns(&self) -> Option<i64> {
        let arrived = self.lock();
        arrived.ended.as_ref()?;
        arrived.rows.last().map(|r| r.t_ns)
    }
}

/// A live IMU stream as a run's option.
pub type ImuFeed = crate::realtime::Shared<LiveImu>;

/// The rows a run reads: the live stream where it has one, else the log's.
pub fn imu_rows<'a>(log: &'a RunLog, options: &'a RunOptions) -> &'a dyn ImuRows {
    match &options.imu_feed {
        Some(feed) => feed.0.as_ref(),
        None => &log.imu.samples,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;
    use nalgebra::Vector3;

    fn row(t_ns: i64) -> ImuSample {
        ImuSample {
            t_ns,
            interval_start_ns: t_ns - 10,
            w_radps: Vector3::zeros(),
            f_mps2: Vector3::zeros(),
        }
    }

    #[test]
    fn a_live_row_is_waited_for_and_an_ended_stream_has_no_more() {
        let feed = Arc::new(LiveImu::default());
        let sender = Arc::clone(&feed);
        let receiver = std::thread::spawn(move || {
            sender.push(row(10));
            std::thread::sleep(std::time::Duration::from_millis(20));
            sender.push(row(20));
            sender.push(row(30));
            sender.end(Ok(()));
        });
        assert_eq!(feed.row(1).map(|r| r.t_ns), Some(20));
        assert_eq!(feed.around(20, 5).len(), 1);
        assert_eq!(feed.row(3), None);
        assert_eq!(feed.last_ns(), Some(30));
        receiver.join().expect("joined");
        assert_eq!(feed.failure(), None);
    }
}
