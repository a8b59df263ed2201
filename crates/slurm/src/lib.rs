//! Slurm job arrays: tasks submitted as `sbatch --array` arrays (at most `limit` running at
//! once, each task a shell line with its number in `$VANSPR_TASK`) and a job that follows
//! them (`--dependency`), with the ids kept for asking `squeue` and `sacct` where they stand.
//! Slurm schedules; this writes the scripts and submits them. A campaign's jobs
//! (`vanspr campaign run --engine slurm`) and a world's tile jobs (`vworld build --slurm`)
//! are submitted through it.

use std::path::Path;
use std::process::Command;

use anyhow::{bail, Context, Result};
use serde_json::json;

/// Array indices per submission: Slurm's default `MaxArraySize` is 1001, so indices run to
/// 1000; larger plans go as several arrays, each task adding its array's offset.
pub const ARRAY_SPAN: usize = 1000;

/// What each array task asks of Slurm.
#[derive(Clone, Debug)]
pub struct SlurmOptions {
    /// Tasks of the array running at once (`--array=...%limit`).
    pub limit: usize,
    pub cpus_per_task: u32,
    /// Consecutive jobs per array task: each task costs the scheduler an allocation, which
    /// outweighs a job of a few seconds.
    pub jobs_per_task: usize,
    /// Memory per task, as `sbatch --mem` takes it (`4G`).
    pub mem: String,
    /// Time limit per task, as `sbatch --time` takes it (`30:00`).
    pub time: String,
    pub partition: Option<String>,
    /// Further `sbatch` arguments, given to every submission (`--account=nav`, `--qos=...`).
    pub extra: Vec<String>,
    /// Block until the collect job has ended (`sbatch --wait`).
    pub wait: bool,
}

/// The jobs submitted.
#[derive(Debug)]
pub struct Submission {
    pub arrays: Vec<String>,
    pub collect: String,
}

/// `[0, 1, 2, 5, 7, 8]` as Slurm's array list `0-2,5,7-8`.
pub fn array_list(indices: &[usize]) -> String {
    let mut parts: Vec<String> = Vec::new();
    let mut k = 0;
    while k < indices.len() {
        let start = indices[k];
        let mut end = start;
        while k + 1 < indices.len() && indices[k + 1] == end + 1 {
            k += 1;
            end = indices[k];
        }
        parts.push(match start == end {
            true => start.to_string(),
            false => format!("{start}-{end}"),
        });
        k += 1;
    }
    parts.join(",")
}

/// Task numbers (ascending) in arrays of at most `ARRAY_SPAN`: (offset, task ids).
pub fn arrays(tasks: &[usize]) -> Vec<(usize, Vec<usize>)> {
    let mut out: Vec<(usize, Vec<usize>)> = Vec::new();
    for &index in tasks {
        let offset = index / ARRAY_SPAN * ARRAY_SPAN;
        match out.last_mut() {
            Some((o, ids)) if *o == offset => ids.push(index - offset),
            _ => out.push((offset, vec![index - offset])),
        }
    }
    out
}

/// `text` as one word of a shell line.
pub fn sh_quote(text: &str) -> String {
    format!("'{}'", text.replace('\'', "'\\''"))
}

/// An array task's script: `#SBATCH` lines from `options`, output into `logs`, then
/// `task_line` with `$VANSPR_TASK` set to the task's number (the array's offset added).
pub fn task_script(name: &str, logs: &Path, task_line: &str, options: &SlurmOptions) -> String {
    let mut script = String::from("#!/bin/bash\n");
    script += &format!("#SBATCH --job-name={}\n", sh_quote(name));
    script += &format!(
        "#SBATCH --output={}\n",
        sh_quote(&logs.join("%A_%a.out").display().to_string())
    );
    script += &format!("#SBATCH --cpus-per-task={}\n", options.cpus_per_task);
    script += &format!("#SBATCH --mem={}\n", options.mem);
    script += &format!("#SBATCH --time={}\n", options.time);
    if let Some(p) = &options.partition {
        script += &format!("#SBATCH --partition={p}\n");
    }
    script += "set -euo pipefail\n# Mesa's Vulkan loader warns on every start without a runtime folder.\n";
    script += "export XDG_RUNTIME_DIR=\"${XDG_RUNTIME_DIR:-/tmp}\"\n";
    script += "VANSPR_TASK=$(( ${VANSPR_ARRAY_OFFSET:-0} + SLURM_ARRAY_TASK_ID ))\n";
    script += task_line;
    script += "\n";
    script
}

fn then_script(name: &str, logs: &Path, line: &str) -> String {
    format!(
        "#!/bin/bash\n#SBATCH --job-name={}\n#SBATCH --output={}\n#SBATCH --cpus-per-task=1\n\
         set -euo pipefail\nexport XDG_RUNTIME_DIR=\"${{XDG_RUNTIME_DIR:-/tmp}}\"\n{line}\n",
        sh_quote(name),
        sh_quote(&logs.join("then-%j.out").display().to_string()),
    )
}

/// A job array and the job that follows it.
pub struct ArraySpec<'a> {
    /// The jobs' name in the queue.
    pub name: &'a str,
    /// Where the scripts, their output (`logs/`) and `submitted.json` go.
    pub folder: &'a Path,
    /// Each task's shell line; `$VANSPR_TASK` holds its number.
    pub task_line: String,
    /// The task numbers, ascending.
    pub tasks: &'a [usize],
    /// The shell line of the job that runs once the tasks have ended.
    pub then_line: String,
    /// Whether that job runs only if every task succeeded (`afterok`), rather than whatever
    /// their exit (`afterany`: collect reports what failed).
    pub then_after_success: bool,
}

/// `sbatch --parsable ARGS`: the job id.
fn sbatch(args: &[String]) -> Result<String> {
    let out = Command::new("sbatch")
        .arg("--parsable")
        .args(args)
        .output()
        .context("cannot run sbatch (is Slurm installed here? `make test-cluster` starts a one-node cluster)")?;
    let stdout = String::from_utf8_lossy(&out.stdout);
    let id = stdout.trim().split(';').next().unwrap_or("").to_string();
    // With --wait, sbatch exits with the job's own status: the job's outcome is read from the
    // campaign folder, not from here.
    let waited = args.iter().any(|a| a == "--wait");
    if !out.status.success() && (!waited || id.is_empty()) {
        bail!(
            "sbatch {} failed ({}): {}",
            args.join(" "),
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    if id.is_empty() {
        bail!("sbatch {} printed no job id", args.join(" "));
    }
    Ok(id)
}

/// Submit `spec`'s tasks as arrays of at most `ARRAY_SPAN` (at most `options.limit` running
/// at once) and its follow-up job after them; with `options.wait`, return once that has
/// ended. The ids are kept in `<folder>/submitted.json` for `report`.
pub fn submit_array(spec: &ArraySpec, options: &SlurmOptions) -> Result<Submission> {
    let logs = spec.folder.join("logs");
    std::fs::create_dir_all(&logs).with_context(|| logs.display().to_string())?;
    let task = spec.folder.join("task.sh");
    let then = spec.folder.join("then.sh");
    let script = task_script(spec.name, &logs, &spec.task_line, options);
    vanspr_files::write_atomically(&task, script.as_bytes())?;
    let script = then_script(&format!("{}-then", spec.name), &logs, &spec.then_line);
    vanspr_files::write_atomically(&then, script.as_bytes())?;
    let mut common: Vec<String> = options.extra.clone();
    if let Some(p) = &options.partition {
        common.push(format!("--partition={p}"));
    }
    let mut ids = Vec::new();
    for (offset, tasks) in arrays(spec.tasks) {
        let mut args = common.clone();
        args.push(format!(
            "--array={}%{}",
            array_list(&tasks),
            options.limit.max(1)
        ));
        args.push(format!("--export=ALL,VANSPR_ARRAY_OFFSET={offset}"));
        args.push(task.display().to_string());
        ids.push(sbatch(&args)?);
    }
    let mut args = common;
    if !ids.is_empty() {
        let kind = match spec.then_after_success {
            true => "afterok",
            false => "afterany",
        };
        args.push(format!("--dependency={kind}:{}", ids.join(":")));
    }
    if options.wait {
        args.push("--wait".into());
    }
    args.push(then.display().to_string());
    // Recorded before the follow-up job, so that `status` can follow the arrays while a
    // `--wait` blocks.
    let record = |then: Option<&str>| -> Result<()> {
        let text = serde_json::to_string_pretty(
            &json!({ "arrays": ids, "collect": then, "tasks": spec.tasks.len() }),
        )? + "\n";
        Ok(vanspr_files::write_atomically(
            &spec.folder.join("submitted.json"),
            text.as_bytes(),
        )?)
    };
    record(None)?;
    let then_id = sbatch(&args)?;
    record(Some(&then_id))?;
    Ok(Submission {
        arrays: ids,
        collect: then_id,
    })
}

/// What Slurm says of the jobs whose ids `submit_array` kept in `folder`: `squeue`'s lines
/// while they are queued or running, `sacct`'s where accounting is kept; None where nothing
/// was submitted from it.
pub fn report(folder: &Path) -> Result<Option<()>> {
    let path = folder.join("submitted.json");
    let Ok(text) = std::fs::read_to_string(&path) else {
        return Ok(None);
    };
    let submitted: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{} is not JSON", path.display()))?;
    let mut ids: Vec<String> = submitted["arrays"]
        .as_array()
        .map(|a| {
            a.iter()
                .filter_map(|v| v.as_str().map(String::from))
                .collect()
        })
        .unwrap_or_default();
    if let Some(c) = submitted["collect"].as_str() {
        ids.push(c.into());
    }
    if ids.is_empty() {
        return Ok(Some(()));
    }
    let list = ids.join(",");
    println!("Slurm jobs {list}:");
    for (program, args) in [
        ("squeue", vec!["-h", "-j", &list, "-o", "%i %T %M %R"]),
        (
            "sacct",
            vec![
                "-n",
                "-X",
                "-P",
                "-j",
                &list,
                "-o",
                "JobID,State,ExitCode,Elapsed",
            ],
        ),
    ] {
        match Command::new(program).args(&args).output() {
            Ok(out) => {
                let text = String::from_utf8_lossy(&out.stdout);
                let err = String::from_utf8_lossy(&out.stderr);
                match (text.trim().is_empty(), err.trim().is_empty()) {
                    (false, _) => text.lines().for_each(|l| println!("  {program}: {l}")),
                    (true, false) => println!("  {program}: {}", err.trim()),
                    (true, true) => println!("  {program}: none of them listed"),
                }
            }
            Err(e) => println!("  {program}: cannot run it: {e}"),
        }
    }
    Ok(Some(()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_of_indices_become_ranges() {
        assert_eq!(array_list(&[0, 1, 2, 5, 7, 8]), "0-2,5,7-8");
        assert_eq!(array_list(&[3]), "3");
        assert_eq!(array_list(&[]), "");
    }

    #[test]
    fn large_plans_split_into_arrays_with_offsets() {
        let pending: Vec<usize> = (998..1003).chain(2500..2502).collect();
        let split = arrays(&pending);
        assert_eq!(
            split,
            vec![
                (0, vec![998, 999]),
                (1000, vec![0, 1, 2]),
                (2000, vec![500, 501])
            ]
        );
        assert!(split
            .iter()
            .all(|(_, ids)| ids.iter().all(|&i| i < ARRAY_SPAN)));
    }

    #[test]
    fn the_task_script_sets_its_task_number_and_runs_its_line() {
        let options = SlurmOptions {
            limit: 4,
            cpus_per_task: 2,
            jobs_per_task: 3,
            mem: "4G".into(),
            time: "30:00".into(),
            partition: None,
            extra: vec![],
            wait: false,
        };
        let script = task_script(
            "it's mine",
            Path::new("/data/logs"),
            "echo $VANSPR_TASK",
            &options,
        );
        assert!(script.starts_with("#!/bin/bash\n#SBATCH --job-name='it'\\''s mine'\n"));
        assert!(script.contains("#SBATCH --cpus-per-task=2\n"));
        assert!(script.contains("#SBATCH --output='/data/logs/%A_%a.out'\n"));
        assert!(script.ends_with(
            "VANSPR_TASK=$(( ${VANSPR_ARRAY_OFFSET:-0} + SLURM_ARRAY_TASK_ID ))\necho $VANSPR_TASK\n"
        ));
    }
}
