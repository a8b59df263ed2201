//! `vanspr sim FILE --out DIR`: one scenario (`vanspr-scenario/1`) into a run log, or a suite
//! (`vanspr-suite/1`) into one run log per run, with rendered camera frames.

use std::io::IsTerminal;

use anyhow::{Context, Result};
use vanspr_sim::{simulate_run, simulate_run_with_frames, Scenario, Suite, SUITE_FORMAT};

use crate::flags::SimArgs;

pub fn run(args: &SimArgs) -> Result<()> {
    let text = std::fs::read_to_string(&args.scenario)
        .with_context(|| format!("cannot read the scenario {}", args.scenario.display()))?;
    if text
        .lines()
        .any(|l| l.trim_start().starts_with("format") && l.contains(SUITE_FORMAT))
    {
        return suite(args, &text);
    }
    let mut scenario = Scenario::from_toml(&text)
        .with_context(|| format!("the scenario {} is not valid", args.scenario.display()))?;
    if let Some(seed) = args.seed {
        scenario.seed = seed;
    }
    let spec = scenario
        .run_spec()
        .with_context(|| format!("the scenario {} cannot be flown", args.scenario.display()))?;
    vanspr_runlog::may_simulate_into(&args.out).map_err(anyhow::Error::msg)?;
    let run = simulate_run(&spec);
    run.log
        .write(&args.out)
        .with_context(|| format!("cannot write the run log to {}", args.out.display()))?;
    if !args.quiet {
        println!(
            "simulated {:?} (seed {}): {:.1} s, {} IMU samples, written to {}",
            scenario.name,
            scenario.seed,
            spec.profile.duration_s,
            run.log.imu.samples.len(),
            args.out.display()
        );
    }
    Ok(())
}

fn suite(args: &SimArgs, text: &str) -> Result<()> {
    let mut suite = Suite::from_toml(text)
        .with_context(|| format!("the suite {} is not valid", args.scenario.display()))?;
    if let Some(seed) = args.seed {
        suite.seed = seed;
    }
    let world_path = suite.world_path(&args.scenario);
    let world = vanspr_world::World::open(&world_path).with_context(|| {
        format!(
            "the suite's world {} (build it with vworld build)",
            world_path.display()
        )
    })?;
    let runs = suite
        .runs(&world)
        .with_context(|| format!("the suite {} cannot be flown", args.scenario.display()))?;
    let frames = suite.frame_spec();
    let selected = Suite::select(&runs, args.run.as_deref(), &args.scenario)?;
    let bar = if args.quiet || !std::io::stderr().is_terminal() {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(0)
    };
    for run in selected {
        let out = args.out.join(&run.name);
        bar.set_message(run.name.clone());
        let started = std::time::Instant::now();
        let (sim, frame_run) =
            simulate_run_with_frames(&run.spec, &world, &frames, &out, &mut |done, total| {
                bar.set_length(total as u64);
                bar.set_position(done as u64);
            })
            .with_context(|| format!("cannot simulate {}", run.name))?;
        let thin = frame_run
            .imagery_fraction
            .iter()
            .filter(|f| **f < 0.25)
            .count();
        if !args.quiet {
            bar.suspend(|| {
                println!("simulated {} (seed {}): {:.1} s, {} frames in {:.1} s, written to {}", run.name, run.spec.seed, run.spec.profile.duration_s, frame_run.frames.len(), started.elapsed().as_secs_f64(), out.display());
                if thin > 0 {
                    eprintln!("warning: {}: {thin} of {} frames see real imagery in less than a quarter of the image; the camera looks past the world's coverage", run.name, frame_run.frames.len());
                }
            });
        }
        drop(sim);
    }
    bar.finish_and_clear();
    suite
        .write_index(&args.out, &frames)
        .with_context(|| format!("cannot write {}", args.out.join("suite.json").display()))?;
    Ok(())
}
