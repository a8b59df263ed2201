use crate::util::*;

#[test]
fn reports_a_clean_log() {
    let out = vanspr(&[
        "check-log",
        fixture("stationary-2s").to_str().expect("utf-8"),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    assert!(
        text.contains("200 samples over 1.990 s, 100.00 Hz measured"),
        "{text}"
    );
    assert!(text.contains("no problems found"), "{text}");
}

#[test]
fn json_report_parses() {
    let out = vanspr(&[
        "check-log",
        "--json",
        fixture("stationary-2s").to_str().expect("utf-8"),
    ]);
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    assert_eq!(report["imu"]["count"], 200);
    assert_eq!(report["imu_gaps"], 0);
}

#[test]
fn a_broken_log_exits_2_naming_file_line_and_field() {
    let dir = copy_fixture("stationary-2s");
    let path = dir.path().join("imu0/data.csv");
    let text = std::fs::read_to_string(&path).expect("read");
    std::fs::write(&path, text.replacen(",0.0,0.0,-9.79", ",inf,0.0,-9.79", 1)).expect("write");
    let out = vanspr(&["check-log", dir.path().to_str().expect("utf-8")]);
    assert_eq!(out.status.code(), Some(2));
    let err = stderr(&out);
    assert!(err.contains("is not usable"), "{err}");
    assert!(
        err.contains("imu0/data.csv:2: field `a_RS_S_x [m s^-2]` is inf"),
        "{err}"
    );
}

#[test]
fn strict_mode_fails_on_problems_but_still_prints_the_report() {
    let dir = copy_fixture("stationary-2s");
    let path = dir.path().join("imu0/data.csv");
    let text = std::fs::read_to_string(&path).expect("read");
    let gapped: Vec<&str> = text
        .lines()
        .enumerate()
        .filter(|(i, _)| !(50..60).contains(i))
        .map(|(_, l)| l)
        .collect();
    std::fs::write(&path, gapped.join("\n") + "\n").expect("write");
    let dir_arg = dir.path().to_str().expect("utf-8");
    let relaxed = vanspr(&["check-log", dir_arg]);
    assert!(relaxed.status.success());
    assert!(
        stdout(&relaxed).contains("gap of 110.0 ms"),
        "{}",
        stdout(&relaxed)
    );
    let strict = vanspr(&["check-log", "--strict", dir_arg]);
    assert_eq!(strict.status.code(), Some(2));
    assert!(stdout(&strict).contains("1 problems:"));
}

/// One gyro field of 1e12 made `fly --mode ins` spin until killed: the row is now
/// beyond the sensor's range and dropped, and where a range admits it, the estimate leaves the
/// physical envelope and the run stops with exit 2 instead of hanging.
#[test]
fn an_absurd_imu_value_neither_hangs_nor_passes_silently() {
    let dir = copy_fixture("stationary-2s");
    let path = dir.path().join("imu0/data.csv");
    let text = std::fs::read_to_string(&path).expect("read");
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let (stamp, _) = lines[100].split_once(',').expect("row");
    lines[100] = format!("{stamp},1e12,0.0,0.0,0.0,0.0,-9.797336012948563");
    std::fs::write(&path, lines.join("\n") + "\n").expect("write");
    let dir_arg = dir.path().to_str().expect("utf-8");
    let report = stdout(&vanspr(&["check-log", dir_arg]));
    assert!(
        report.contains("imu0/data.csv:101: w_RS_S_x = 1000000000000 rad/s is beyond"),
        "{report}"
    );
    let out_dir = dir.path().join("out");
    let out_arg = out_dir.to_str().expect("utf-8");
    let dropped = vanspr(&["fly", "--mode", "ins", "--log", dir_arg, "--out", out_arg]);
    assert!(dropped.status.success(), "{}", stderr(&dropped));

    let yaml = dir.path().join("imu0/sensor.yaml");
    let mut sensor = std::fs::read_to_string(&yaml).expect("read");
    sensor.push_str("gyroscope_range: 1e13\n");
    std::fs::write(&yaml, sensor).expect("write");
    let diverged = vanspr(&["fly", "--mode", "ins", "--log", dir_arg, "--out", out_arg]);
    assert_eq!(diverged.status.code(), Some(2), "{}", stderr(&diverged));
    assert!(
        stderr(&diverged).contains("the solution diverged at 2000000000 ns"),
        "{}",
        stderr(&diverged)
    );
}
