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
    std::fs::write(&path, gapped.join("\n")).expect("write");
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
