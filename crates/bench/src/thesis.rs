//! `make bench-thesis`: the thesis suite (`scenarios/thesis.toml`) flown free
//! inertial, with the thesis's grid on its schedule, the same grid on the thesis's flat world
//! (`--thesis-flat`), and tight, printed in the layout of the thesis's table 5.2 (horizontal,
//! altitude and spherical endgame error, feet) with the thesis's own figures for the same site
//! and heading beside ours.

use serde_json::{json, Value};

const FEET_M: f64 = 0.3048;

/// Table 5.2, by our (site, heading): the thesis's run name, its free-inertial and its VANSPR
/// (R = 20 m) endgame errors, horizontal, altitude, spherical, feet. SAEC at 0 degrees was bad
/// data ("XX" in table 5.3).
const THESIS_TABLE_5_2: [(&str, &str, [f64; 3], [f64; 3]); 14] = [
    (
        "board-30",
        "SAEC 223",
        [563.0, 42.0, 564.0],
        [101.0, -59.0, 118.0],
    ),
    (
        "board-45",
        "SAEC 208",
        [182.0, 22.0, 183.0],
        [470.0, -22.0, 470.0],
    ),
    (
        "conex-00",
        "Conex 255",
        [727.0, 1.0, 727.0],
        [141.0, -79.0, 161.0],
    ),
    (
        "conex-30",
        "Conex 225",
        [405.0, -37.0, 407.0],
        [262.0, -105.0, 282.0],
    ),
    (
        "conex-45",
        "Conex 210",
        [392.0, 38.0, 393.0],
        [49.0, -40.0, 63.0],
    ),
    (
        "tower-00",
        "Cowbell 255",
        [412.0, 34.0, 414.0],
        [23.0, -65.0, 70.0],
    ),
    (
        "tower-30",
        "Cowbell 225",
        [543.0, 13.0, 543.0],
        [101.0, -57.0, 116.0],
    ),
    (
        "tower-45",
        "Cowbell 210",
        [378.0, 3.0, 378.0],
        [66.0, -78.0, 103.0],
    ),
    (
        "vehicle-00",
        "Tank 270",
        [530.0, 50.0, 532.0],
        [164.0, -57.0, 174.0],
    ),
    (
        "vehicle-30",
        "Tank 240",
        [431.0, 7.0, 431.0],
        [135.0, -30.0, 138.0],
    ),
    (
        "vehicle-45",
        "Tank 225",
        [372.0, 16.0, 372.0],
        [190.0, -74.0, 204.0],
    ),
    (
        "compound-00",
        "X-33 275",
        [245.0, 32.0, 247.0],
        [293.0, -48.0, 297.0],
    ),
    (
        "compound-30",
        "X-33 245",
        [230.0, 2.0, 230.0],
        [575.0, -76.0, 581.0],
    ),
    (
        "compound-45",
        "X-33 230",
        [370.0, 27.0, 370.0],
        [364.0, -50.0, 368.0],
    ),
];

/// The modes, in the table's order.
pub const MODES: [&str; 4] = ["ins", "grid", "grid-flat", "tight"];

fn endgame_ft(rows: &[Value], run: &str, mode: &str) -> Option<[f64; 3]> {
    let r = rows.iter().find(|r| r["run"] == run && r["mode"] == mode)?;
    Some([
        r["horizontal_m"].as_f64()? / FEET_M,
        r["vertical_m"].as_f64()? / FEET_M,
        r["spherical_m"].as_f64()? / FEET_M,
    ])
}

/// Print the table from the suite's results; the comparison for `bench/results.json`.
pub fn print_table(suite: &Value) -> Value {
    let rows = suite["rows"].as_array().cloned().unwrap_or_default();
    let mut runs: Vec<String> = rows
        .iter()
        .filter_map(|r| r["run"].as_str().map(String::from))
        .collect();
    runs.dedup();
    println!();
    println!("Thesis table 5.2 layout: endgame error, feet (horizontal, altitude, spherical); improvement of spherical over free inertial");
    println!(
        "  {:<12} {:>17} {:>17} {:>6} {:>17} {:>6} {:>17} {:>6} | {:<12} {:>17} {:>17} {:>6}",
        "run",
        "ins",
        "grid",
        "%",
        "grid flat",
        "%",
        "tight",
        "%",
        "thesis run",
        "thesis INS",
        "thesis VANSPR",
        "%"
    );
    let mut ours: std::collections::BTreeMap<&str, Vec<f64>> = Default::default();
    let mut theirs = Vec::new();
    let mut out_rows = Vec::new();
    for run in &runs {
        if let Some(row) = table_row(&rows, run, &mut ours, &mut theirs) {
            out_rows.push(row);
        }
    }
    let mean_ft = |mode: &str| {
        let v: Vec<f64> = runs
            .iter()
            .filter_map(|r| endgame_ft(&rows, r, mode).map(|e| e[2]))
            .collect();
        mean(&v)
    };
    let thesis_ins = mean(&THESIS_TABLE_5_2.map(|t| t.2[2]));
    let thesis_vanspr = mean(&THESIS_TABLE_5_2.map(|t| t.3[2]));
    let mut summary = json!({});
    print!("  mean spherical ft (mean improvement):");
    for mode in MODES {
        let imp = ours.get(mode).map_or(0.0, |v| mean(v));
        print!(" {mode} {:.0} ({imp:.0} %);", mean_ft(mode));
        summary[mode] = json!({ "mean_spherical_ft": mean_ft(mode), "mean_improvement_pct": imp });
    }
    println!(
        " thesis INS {thesis_ins:.0}, VANSPR {thesis_vanspr:.0} ({:.0} %)",
        mean(&theirs)
    );
    summary["thesis"] = json!({ "mean_ins_ft": thesis_ins, "mean_vanspr_ft": thesis_vanspr, "mean_improvement_pct": mean(&theirs) });
    summary["grid_by_altitude_error"] = grid_by_altitude_error(&out_rows);
    json!({ "rows": out_rows, "summary": summary })
}

fn format_ft(e: [f64; 3]) -> String {
    format!("{:.0}, {:.0}, {:.0}", e[0], e[1], e[2])
}

fn improvement(ins: f64, aided: f64) -> f64 {
    100.0 * (ins - aided) / ins
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// One run's printed line and its row: ours in every mode, the thesis's beside it. Each
/// mode's improvement goes to `ours`, the thesis's to `theirs`.
fn table_row(
    rows: &[Value],
    run: &str,
    ours: &mut std::collections::BTreeMap<&'static str, Vec<f64>>,
    theirs: &mut Vec<f64>,
) -> Option<Value> {
    let ins = endgame_ft(rows, run, "ins")?;
    let mut line = format!("  {run:<12} {:>17}", format_ft(ins));
    let mut row = json!({ "run": run, "ins_ft": ins });
    for mode in &MODES[1..] {
        match endgame_ft(rows, run, mode) {
            Some(e) => {
                let imp = improvement(ins[2], e[2]);
                ours.entry(mode).or_default().push(imp);
                line += &format!(" {:>17} {:>5.0}%", format_ft(e), imp);
                row[format!("{mode}_ft")] = json!(e);
                row[format!("{mode}_improvement_pct")] = json!(imp);
            }
            None => line += &format!(" {:>17} {:>6}", "-", "-"),
        }
    }
    match THESIS_TABLE_5_2.iter().find(|t| t.0 == run) {
        Some((_, name, ins_t, vanspr_t)) => {
            let imp = improvement(ins_t[2], vanspr_t[2]);
            theirs.push(imp);
            line += &format!(
                " | {name:<12} {:>17} {:>17} {imp:>5.0}%",
                format_ft(*ins_t),
                format_ft(*vanspr_t)
            );
            row["thesis"] = json!({ "run": name, "ins_ft": ins_t, "vanspr_ft": vanspr_t, "improvement_pct": imp });
        }
        None => line += " | (bad data in the thesis)",
    }
    println!("{line}");
    Some(row)
}

/// The grid reads an altitude error as a horizontal shift, and the thesis's vertical channel
/// was held (table 5.2: 1-50 ft of free-inertial altitude error): the grid's mean improvement
/// on the runs inside that bound and beyond it, printed.
fn grid_by_altitude_error(rows: &[Value]) -> Value {
    let grid_where = |keep: &dyn Fn(f64) -> bool| -> Vec<f64> {
        rows.iter()
            .filter(|r| r["ins_ft"][1].as_f64().is_some_and(keep))
            .filter_map(|r| r["grid_improvement_pct"].as_f64())
            .collect()
    };
    let held = grid_where(&|v| v <= THESIS_MAX_ALTITUDE_FT);
    let drifted = grid_where(&|v| v > THESIS_MAX_ALTITUDE_FT);
    println!(
        "  grid, runs whose free-inertial altitude error is within the thesis's {THESIS_MAX_ALTITUDE_FT:.0} ft: {} runs, mean improvement {:.0} %; beyond it: {} runs, {:.0} %",
        held.len(),
        mean(&held),
        drifted.len(),
        mean(&drifted)
    );
    json!({
        "within_thesis_ft": { "max_ft": THESIS_MAX_ALTITUDE_FT, "runs": held.len(), "mean_improvement_pct": mean(&held) },
        "beyond": { "runs": drifted.len(), "mean_improvement_pct": mean(&drifted) },
    })
}

/// The largest free-inertial altitude error of table 5.2, feet.
const THESIS_MAX_ALTITUDE_FT: f64 = 50.0;

#[cfg(test)]
mod tests {
    use super::*;

    fn row(run: &str, mode: &str, h_m: f64, v_m: f64) -> Value {
        json!({ "run": run, "mode": mode, "horizontal_m": h_m, "vertical_m": v_m, "spherical_m": h_m.hypot(v_m) })
    }

    #[test]
    fn the_table_pairs_runs_with_the_thesis_and_splits_by_altitude_error() {
        let rows: Vec<Value> = [
            ("tower-00", 100.0, 3.0, 50.0),
            ("compound-45", 100.0, 30.0, 90.0),
        ]
        .iter()
        .flat_map(|&(run, ins_h, ins_v, grid_h)| {
            [
                row(run, "ins", ins_h, ins_v),
                row(run, "grid", grid_h, ins_v),
                row(run, "grid-flat", grid_h, ins_v),
                row(run, "tight", 1.0, 1.0),
            ]
        })
        .collect();
        let table = print_table(&json!({ "rows": rows }));
        let s = &table["summary"];
        let improvement = |h: f64, v: f64, g: f64| 100.0 * (1.0 - g.hypot(v) / h.hypot(v));
        let (a, b) = (
            improvement(100.0, 3.0, 50.0),
            improvement(100.0, 30.0, 90.0),
        );
        let close =
            |v: &Value, expected: f64| (v.as_f64().expect("a number") - expected).abs() < 1e-9;
        assert!(close(&s["grid"]["mean_improvement_pct"], (a + b) / 2.0));
        // 3 m is within the thesis's 50 ft, 30 m is not.
        let split = &s["grid_by_altitude_error"];
        assert_eq!(split["within_thesis_ft"]["runs"], 1);
        assert!(close(&split["within_thesis_ft"]["mean_improvement_pct"], a));
        assert!(close(&split["beyond"]["mean_improvement_pct"], b));
        // Cowbell 255 and X-33 230 from table 5.2 beside them.
        assert_eq!(table["rows"][0]["thesis"]["run"], "Cowbell 255");
        assert_eq!(
            table["rows"][1]["thesis"]["vanspr_ft"],
            json!([364.0, -50.0, 368.0])
        );
        assert!((s["thesis"]["mean_ins_ft"].as_f64().expect("ins") - 5791.0 / 14.0).abs() < 1e-9);
    }
}
