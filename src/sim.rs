//! `vanspr sim SCENARIO.toml --out DIR`.

use anyhow::{Context, Result};
use vanspr_sim::{simulate_run, Scenario};

use crate::flags::SimArgs;

pub fn run(args: &SimArgs) -> Result<()> {
    let text = std::fs::read_to_string(&args.scenario)
        .with_context(|| format!("cannot read the scenario {}", args.scenario.display()))?;
    let mut scenario = Scenario::from_toml(&text)
        .map_err(anyhow::Error::msg)
        .with_context(|| format!("the scenario {} is not valid", args.scenario.display()))?;
    if let Some(seed) = args.seed {
        scenario.seed = seed;
    }
    let spec = scenario.run_spec().map_err(anyhow::Error::msg)?;
    let run = simulate_run(&spec);
    run.log
        .write(&args.out)
        .with_context(|| format!("cannot write the run log to {}", args.out.display()))?;
    if !args.quiet {
        let duration = spec.profile.duration_s;
        println!(
            "simulated {:?} (seed {}): {duration:.1} s, {} IMU samples, written to {}",
            scenario.name,
            scenario.seed,
            run.log.imu.samples.len(),
            args.out.display()
        );
    }
    Ok(())
}
