//! The tight update's two front ends side by side: where each one's time goes,
//! stage by stage per frame, and how the tracking front end's speed and accuracy compare
//! with the classic one's (SIFT on every frame) over the same runs.

use std::collections::BTreeMap;

use serde_json::{json, Map, Value};

/// A tight mode's stages summed over the suite's runs (from each `summary.json`'s `stages`).
#[derive(Default)]
pub(crate) struct Stages {
    seconds: BTreeMap<String, (f64, u64)>,
    frames: u64,
}

impl Stages {
    pub(crate) fn add(&mut self, summary: &Value) {
        self.frames += summary["frames_offered"].as_u64().unwrap_or(0);
        if let Some(stages) = summary["stages"].as_object() {
            for (stage, total) in stages {
                let entry = self.seconds.entry(stage.clone()).or_default();
                entry.0 += total["seconds"].as_f64().unwrap_or(0.0);
                entry.1 += total["calls"].as_u64().unwrap_or(0);
            }
        }
    }

    fn ms_per_frame(&self, stage: &str) -> Option<(f64, u64)> {
        let (seconds, calls) = self.seconds.get(stage)?;
        Some((1e3 * seconds / self.frames.max(1) as f64, *calls))
    }
}

/// Print each tight mode's stages in ms per frame offered (with how often each ran); the
/// table for results.json.
pub(crate) fn print_stages(stages: &BTreeMap<String, Stages>) -> Value {
    if stages.is_empty() {
        return Value::Null;
    }
    let modes: Vec<&String> = stages.keys().collect();
    let mut names: Vec<&String> = stages.values().flat_map(|s| s.seconds.keys()).collect();
    names.sort();
    names.dedup();
    println!("  Where the time goes, ms per frame offered (calls over the suite); the reader's");
    println!(
        "  stages (read, pyramid, describe frame) run on the second thread, beside the loop's"
    );
    print!("  {:<30}", "stage");
    for mode in &modes {
        print!(" {mode:>22}");
    }
    println!();
    let mut table = Map::new();
    for name in names {
        print!("  {name:<30}");
        let mut row = Map::new();
        for mode in &modes {
            match stages[*mode].ms_per_frame(name) {
                Some((ms, calls)) => {
                    print!(" {:>22}", format!("{ms:.1} ({calls})"));
                    row.insert(
                        mode.to_string(),
                        json!({ "ms_per_frame": ms, "calls": calls }),
                    );
                }
                None => print!(" {:>22}", "-"),
            }
        }
        println!();
        table.insert(name.clone(), Value::Object(row));
    }
    Value::Object(table)
}

/// How far `new` is from `old`, percent of `old`.
fn change_pct(new: f64, old: f64) -> f64 {
    100.0 * (new - old) / old
}

/// The tracking front end (`tight`) against the classic one (`classic`) on the same runs:
/// the real-time factors and their ratio, and the accuracy figures the issue holds to 5 %.
/// Printed; null where the suite did not fly both.
pub(crate) fn compare_front_ends(means: &Map<String, Value>, anees: &Map<String, Value>) -> Value {
    let (Some(new), Some(old)) = (means.get("tight"), means.get("classic")) else {
        return Value::Null;
    };
    let figure = |v: &Value, key: &str| v[key].as_f64().unwrap_or(f64::NAN);
    let anees_mean = |mode: &str| anees.get(mode).map_or(f64::NAN, |a| figure(a, "mean"));
    let (rtf_new, rtf_old) = (
        figure(new, "mean_real_time_factor"),
        figure(old, "mean_real_time_factor"),
    );
    println!();
    println!(
        "  Front ends side by side: tracking (tight) {rtf_new:.1}x real time against classic {rtf_old:.1}x: {:.2} times as fast",
        rtf_new / rtf_old
    );
    let mut accuracy = Map::new();
    for (name, tracking, classic) in [
        (
            "mean_spherical_m",
            figure(new, "mean_spherical_m"),
            figure(old, "mean_spherical_m"),
        ),
        (
            "p90_spherical_m",
            figure(new, "p90_spherical_m"),
            figure(old, "p90_spherical_m"),
        ),
        ("mean_anees", anees_mean("tight"), anees_mean("classic")),
    ] {
        let change = change_pct(tracking, classic);
        println!(
            "    {name:<18} tracking {tracking:>7.2}  classic {classic:>7.2}  {change:+6.1} %{}",
            if change.abs() <= 5.0 {
                ""
            } else {
                "  (more than 5 % apart)"
            }
        );
        accuracy.insert(
            name.into(),
            json!({ "tracking": tracking, "classic": classic, "change_pct": change }),
        );
    }
    json!({ "real_time_factor": { "tracking": rtf_new, "classic": rtf_old, "ratio": rtf_new / rtf_old }, "accuracy": accuracy })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stages_are_summed_over_runs_and_divided_by_the_frames_offered() {
        let mut stages = Stages::default();
        for seconds in [1.0, 3.0] {
            stages.add(&json!({ "frames_offered": 100, "stages": { "render": { "seconds": seconds, "calls": 10 } } }));
        }
        let (ms, calls) = stages.ms_per_frame("render").expect("render");
        assert!((ms - 20.0).abs() < 1e-9, "{ms}");
        assert_eq!(calls, 20);
        assert!(stages.ms_per_frame("match").is_none());
    }

    #[test]
    fn the_comparison_needs_both_front_ends_and_gives_the_ratio() {
        let mut means = Map::new();
        means.insert("tight".into(), json!({ "mean_real_time_factor": 9.0, "mean_spherical_m": 4.2, "p90_spherical_m": 6.0 }));
        assert!(compare_front_ends(&means, &Map::new()).is_null());
        means.insert("classic".into(), json!({ "mean_real_time_factor": 4.5, "mean_spherical_m": 4.0, "p90_spherical_m": 6.0 }));
        let c = compare_front_ends(&means, &Map::new());
        assert_eq!(c["real_time_factor"]["ratio"], json!(2.0));
        let change = c["accuracy"]["mean_spherical_m"]["change_pct"]
            .as_f64()
            .expect("pct");
        assert!((change - 5.0).abs() < 1e-9, "{change}");
    }
}
