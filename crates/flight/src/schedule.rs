//! Which frames a run updates with: every frame, the thesis's end-of-run pattern (5.4.1), or
//! at most a given rate.

/// How frames are scheduled (`vanspr fly --schedule`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Schedule {
    /// Every frame the log has.
    EveryFrame,
    /// The thesis's 5.4.1: counting back from the last frame, three frames 0.3 s apart, three
    /// 1.5 s apart, three 3 s apart, then every 9 s back to the start.
    Thesis,
}

/// The thesis's spacings, from the end of the run backwards: (count, seconds apart).
const THESIS_PATTERN: [(usize, f64); 3] = [(3, 0.3), (3, 1.5), (3, 3.0)];
const THESIS_EARLY_SPACING_S: f64 = 9.0;

/// The target times of the thesis's schedule for frames from `first_ns` to `last_ns`, latest
/// first.
fn thesis_targets(first_ns: i64, last_ns: i64) -> Vec<i64> {
    let mut targets = vec![last_ns];
    let mut t = last_ns as f64;
    let mut spacings: Vec<f64> = Vec::new();
    for (count, spacing) in THESIS_PATTERN {
        // The first frame of each group is one spacing from the last of the group before.
        spacings.extend(std::iter::repeat_n(spacing, count));
    }
    // The end frame is the first of the 0.3 s group.
    spacings.remove(0);
    for spacing in spacings {
        t -= spacing * 1e9;
        targets.push(t.round() as i64);
    }
    loop {
        t -= THESIS_EARLY_SPACING_S * 1e9;
        if t < first_ns as f64 {
            break;
        }
        targets.push(t.round() as i64);
    }
    targets.retain(|&t| t >= first_ns);
    targets
}

/// Indices into `stamps_ns` (sorted) of the frames to update with, in time order. `rate_hz`
/// thins the schedule further: a frame is kept only when it is at least one period after the
/// last one kept (with a millisecond of slack for stamp jitter).
pub fn select_frames(stamps_ns: &[i64], schedule: Schedule, rate_hz: Option<f64>) -> Vec<usize> {
    let (Some(&first), Some(&last)) = (stamps_ns.first(), stamps_ns.last()) else {
        return Vec::new();
    };
    let mut chosen: Vec<usize> = match schedule {
        Schedule::EveryFrame => (0..stamps_ns.len()).collect(),
        Schedule::Thesis => {
            let mut picked: Vec<usize> = thesis_targets(first, last)
                .into_iter()
                .map(|t| nearest(stamps_ns, t))
                .collect();
            picked.sort_unstable();
            picked.dedup();
            picked
        }
    };
    if let Some(rate) = rate_hz.filter(|r| r.is_finite() && *r > 0.0) {
        let period_ns = (1e9 / rate) as i64 - 1_000_000;
        let mut last_kept: Option<i64> = None;
        chosen.retain(|&i| {
            let keep = last_kept.is_none_or(|l| stamps_ns[i] - l >= period_ns);
            if keep {
                last_kept = Some(stamps_ns[i]);
            }
            keep
        });
    }
    chosen
}

fn nearest(stamps_ns: &[i64], t_ns: i64) -> usize {
    let i = stamps_ns.partition_point(|&s| s < t_ns);
    match (i.checked_sub(1), stamps_ns.get(i)) {
        (Some(before), Some(&after)) if t_ns - stamps_ns[before] <= after - t_ns => before,
        (Some(before), None) => before,
        _ => i,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 36 s of frames at 3 fps.
    fn frames() -> Vec<i64> {
        (0..108).map(|k| 1_000_000_000 + k * 333_333_333).collect()
    }

    #[test]
    fn the_thesis_schedule_ends_with_its_pattern_and_goes_back_every_nine_seconds() {
        let stamps = frames();
        let chosen = select_frames(&stamps, Schedule::Thesis, None);
        let end = *stamps.last().expect("frames");
        let before_end_s: Vec<f64> = chosen
            .iter()
            .rev()
            .map(|&i| (end - stamps[i]) as f64 * 1e-9)
            .collect();
        // Nearest frames (a third of a second apart) to 0, 0.3, 0.6, 2.1, 3.6, 5.1, 8.1,
        // 11.1, 14.1, then 23.1 and 32.1 s before the end.
        let expected = [
            0.0, 0.333, 0.667, 2.0, 3.667, 5.0, 8.0, 11.0, 14.0, 23.0, 32.0,
        ];
        assert_eq!(before_end_s.len(), expected.len(), "{before_end_s:?}");
        for (got, want) in before_end_s.iter().zip(expected) {
            assert!((got - want).abs() < 0.01, "{before_end_s:?}");
        }
    }

    #[test]
    fn every_frame_keeps_all_and_a_rate_thins_them() {
        let stamps = frames();
        assert_eq!(
            select_frames(&stamps, Schedule::EveryFrame, None).len(),
            108
        );
        let one_hz = select_frames(&stamps, Schedule::EveryFrame, Some(1.0));
        assert_eq!(one_hz.len(), 36);
        assert!(one_hz.windows(2).all(|w| w[1] - w[0] == 3));
        // Faster than the frames: every frame.
        assert_eq!(
            select_frames(&stamps, Schedule::EveryFrame, Some(10.0)).len(),
            108
        );
        assert!(select_frames(&[], Schedule::Thesis, None).is_empty());
    }
}
