//! `vanspr campaign` on the local engine: a small Monte Carlo campaign of known-points runs.

use std::path::Path;

use crate::util::{stderr, stdout, vanspr};

/// A 20 s cruise over known points (fast to simulate and fly), and a campaign of it: two seeds,
/// free inertial and known points, four jobs.
fn campaign_files(dir: &Path) -> std::path::PathBuf {
    let scenario = "format = \"vanspr-scenario/1\"\nname = \"short-cruise\"\nseed = 1\n\
                    [profile]\nkind = \"cruise\"\nlat_deg = 35.68\nlon_deg = -120.75\n\
                    ground_h_m = 250.0\ntrack_deg = 40.0\nagl_ft = 1500.0\nairspeed_kt = 140.0\n\
                    duration_s = 20.0\n[imu]\ngrade = \"hg1700\"\n[landmarks]\n";
    std::fs::write(dir.join("short-cruise.toml"), scenario).expect("write scenario");
    let campaign = dir.join("mc.toml");
    std::fs::write(
        &campaign,
        "format = \"vanspr-campaign/1\"\nname = \"mc\"\nmodes = [\"ins\", \"landmarks\"]\n\
         [[scenario]]\nfile = \"short-cruise.toml\"\nseeds = [11, 12]\n",
    )
    .expect("write campaign");
    campaign
}

fn run(campaign: &Path, dir: &Path, jobs: &str) -> std::process::Output {
    let out = vanspr(&[
        "campaign",
        "run",
        campaign.to_str().expect("utf-8"),
        "--dir",
        dir.to_str().expect("utf-8"),
        "--jobs",
        jobs,
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    out
}

fn results(dir: &Path) -> String {
    std::fs::read_to_string(dir.join("results.json")).expect("results.json")
}

/// Two workers or one, in two folders: the same results.json to the byte, four jobs scored
/// with known points beating free inertial; a second run skips what is done.
#[test]
fn a_campaign_scores_the_same_on_any_number_of_workers_and_resumes() {
    let tmp = tempfile::tempdir().expect("tmp");
    let campaign = campaign_files(tmp.path());
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    run(&campaign, &a, "2");
    run(&campaign, &b, "1");
    assert_eq!(results(&a), results(&b), "results depend on the workers");
    let value: serde_json::Value = serde_json::from_str(&results(&a)).expect("json");
    assert_eq!(value["done"], 4);
    assert_eq!(value["failed"].as_array().map(Vec::len), Some(0));
    let modes = &value["entries"]["short-cruise"];
    let mean = |mode: &str| {
        modes[mode]["summary"]["mean_spherical_m"]
            .as_f64()
            .expect("mean")
    };
    assert!(mean("landmarks") < mean("ins"), "{modes}");
    assert_eq!(modes["landmarks"]["runs"][1]["run"], "seed-12");
    assert!(modes["landmarks"]["summary"]["anees"]["mean"].is_f64());
    let again = run(&campaign, &a, "2");
    assert!(
        stdout(&again).contains("0 jobs run, 4 already done"),
        "{}",
        stdout(&again)
    );
}

/// A killed job leaves only its staging folder, which the next attempt replaces; a job whose
/// scenario changed since the plan fails with the reason recorded, and collect lists it as
/// failed rather than scoring it.
#[test]
fn killed_and_failed_jobs_leave_no_result() {
    let tmp = tempfile::tempdir().expect("tmp");
    let campaign = campaign_files(tmp.path());
    let dir = tmp.path().join("c");
    let dir_s = dir.to_str().expect("utf-8");
    let planned = vanspr(&[
        "campaign",
        "plan",
        campaign.to_str().expect("utf-8"),
        "--dir",
        dir_s,
    ]);
    assert!(planned.status.success(), "{}", stderr(&planned));
    let staging = dir.join("jobs/00000.partial");
    std::fs::create_dir_all(staging.join("fly")).expect("mkdir");
    std::fs::write(staging.join("result.json"), "{ half").expect("write");
    let one = vanspr(&["campaign", "run-one", dir_s, "0"]);
    assert!(one.status.success(), "{}", stderr(&one));
    assert!(
        !staging.exists(),
        "the killed attempt's staging folder is left"
    );
    let result = std::fs::read_to_string(dir.join("jobs/00000/result.json")).expect("result");
    assert!(serde_json::from_str::<serde_json::Value>(&result).is_ok());

    let scenario = tmp.path().join("short-cruise.toml");
    let text = std::fs::read_to_string(&scenario).expect("read") + "# changed\n";
    std::fs::write(&scenario, text).expect("write");
    let two = vanspr(&["campaign", "run-one", dir_s, "1"]);
    assert!(!two.status.success());
    assert!(
        stderr(&two).contains("changed since the campaign was planned"),
        "{}",
        stderr(&two)
    );
    assert!(!dir.join("jobs/00001").exists());
    assert!(dir.join("jobs/00001.failed").is_file());
    let collected = vanspr(&["campaign", "collect", dir_s]);
    assert!(collected.status.success(), "{}", stderr(&collected));
    assert!(
        stdout(&collected).contains("1 of 4 jobs done, 1 failed, 2 not run"),
        "{}",
        stdout(&collected)
    );
    let value: serde_json::Value = serde_json::from_str(&results(&dir)).expect("json");
    assert_eq!(value["failed"][0], "1 short-cruise/seed-12 ins");

    let other = tmp.path().join("other.toml");
    std::fs::write(
        &other,
        "format = \"vanspr-campaign/1\"\nname = \"other\"\nmodes = [\"ins\"]\n\
         [[scenario]]\nfile = \"short-cruise.toml\"\nseeds = [3]\n",
    )
    .expect("write");
    let refused = vanspr(&[
        "campaign",
        "plan",
        other.to_str().expect("utf-8"),
        "--dir",
        dir_s,
    ]);
    assert!(!refused.status.success());
    assert!(
        stderr(&refused).contains("holds another plan"),
        "{}",
        stderr(&refused)
    );
}

/// A stand-in for `sbatch` that runs what it is given at once, here: each array task with its
/// `SLURM_ARRAY_TASK_ID` and the exported variables, then prints a job id, and records every
/// call. Enough to run the Slurm engine's scripts, submission and collect without a cluster
/// (`make test-cluster` runs them on a real one).
const FAKE_SBATCH: &str = r#"#!/bin/bash
set -euo pipefail
here="$(dirname "$0")"
echo "$*" >> "$here/calls.txt"
id=$(( $(cat "$here/next-id" 2>/dev/null || echo 100) + 1 ))
echo "$id" > "$here/next-id"
array="" exports="" script=""
for arg in "$@"; do
  case "$arg" in
    --array=*) array="${arg#--array=}"; array="${array%%%*}" ;;
    --export=ALL,*) exports="${arg#--export=ALL,}" ;;
    --*) ;;
    *) script="$arg" ;;
  esac
done
if [ -n "$array" ]; then
  for part in ${array//,/ }; do
    for task in $(seq "${part%-*}" "${part#*-}"); do
      env $exports SLURM_ARRAY_TASK_ID="$task" bash "$script" > /dev/null
    done
  done
else
  bash "$script" > /dev/null
fi
echo "$id"
"#;

/// The Slurm engine through the stand-in: three jobs to a task gives tasks 0 and 1 of one
/// array, a collect job after it, and the local engine's results.json to the byte.
#[test]
fn the_slurm_engine_submits_an_array_and_its_collect_job() {
    use std::os::unix::fs::PermissionsExt;
    let tmp = tempfile::tempdir().expect("tmp");
    let campaign = campaign_files(tmp.path());
    let bin = tmp.path().join("bin");
    std::fs::create_dir_all(&bin).expect("mkdir");
    let sbatch = bin.join("sbatch");
    std::fs::write(&sbatch, FAKE_SBATCH).expect("write");
    std::fs::set_permissions(&sbatch, std::fs::Permissions::from_mode(0o755)).expect("chmod");
    let path = format!(
        "{}:{}",
        bin.display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let dir = tmp.path().join("slurm");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_vanspr"))
        .args(["campaign", "run"])
        .arg(&campaign)
        .arg("--dir")
        .arg(&dir)
        .args(["--engine", "slurm", "--slurm-jobs-per-task", "3", "--wait"])
        .env("PATH", path)
        .output()
        .expect("run vanspr");
    assert!(out.status.success(), "{}", stderr(&out));
    let calls = std::fs::read_to_string(bin.join("calls.txt")).expect("calls");
    let calls: Vec<&str> = calls.lines().collect();
    assert_eq!(calls.len(), 2, "{calls:?}");
    assert!(
        calls[0].starts_with("--parsable --array=0-1%8 --export=ALL,VANSPR_ARRAY_OFFSET=0 "),
        "{calls:?}"
    );
    assert!(calls[0].ends_with("slurm/task.sh"), "{calls:?}");
    assert!(
        calls[1].starts_with("--parsable --dependency=afterany:101 --wait "),
        "{calls:?}"
    );
    let local = tmp.path().join("local");
    run(&campaign, &local, "2");
    assert_eq!(results(&dir), results(&local));
}
