//! Where a run's time goes, stage by stage: each stage's total wall time and how often it
//! ran, for `summary.json` and the bench. Stages on the frame reader's thread overlap the
//! main thread's, so the totals may add up to more than the run's wall time.
#![deny(missing_docs)]

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use serde::Serialize;

/// One stage's total.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct StageTotal {
    /// Wall time spent in it, seconds.
    pub seconds: f64,
    /// How many times it ran.
    pub calls: usize,
}

/// A clock shared by the threads of one run (cloning shares it).
#[derive(Clone, Debug, Default)]
pub struct StageClock(Arc<Mutex<BTreeMap<&'static str, StageTotal>>>);

impl StageClock {
    /// Run `work`, adding its wall time to `stage`.
    pub fn time<T>(&self, stage: &'static str, work: impl FnOnce() -> T) -> T {
        let started = Instant::now();
        let result = work();
        let seconds = started.elapsed().as_secs_f64();
        // A poisoned lock means another thread panicked mid-add; its totals are still sums.
        let mut totals = self.0.lock().unwrap_or_else(|e| e.into_inner());
        let total = totals.entry(stage).or_default();
        total.seconds += seconds;
        total.calls += 1;
        result
    }

    /// Every stage's total so far, by name.
    pub fn totals(&self) -> BTreeMap<String, StageTotal> {
        let totals = self.0.lock().unwrap_or_else(|e| e.into_inner());
        totals.iter().map(|(k, v)| (k.to_string(), *v)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clones_add_to_one_total_from_any_thread() {
        let clock = StageClock::default();
        let other = clock.clone();
        let worker = std::thread::spawn(move || {
            for _ in 0..3 {
                other.time("describe frame", || {
                    std::thread::sleep(std::time::Duration::from_millis(2))
                });
            }
        });
        assert_eq!(clock.time("render", || 7), 7);
        worker.join().expect("worker");
        let totals = clock.totals();
        assert_eq!(totals["describe frame"].calls, 3);
        assert!(totals["describe frame"].seconds >= 0.006);
        assert_eq!(totals["render"].calls, 1);
        assert_eq!(totals.len(), 2);
    }
}
