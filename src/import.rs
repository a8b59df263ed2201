//! `vanspr import ulog`.

use anyhow::Result;
use vanspr_import::{px4::ImuSource, HandoffSource, UlogImport};

use crate::flags::{ImportCommand, ImuTopic};

pub fn run(command: ImportCommand) -> Result<()> {
    match command {
        ImportCommand::Ulog(args) => {
            let handoff = match (args.handoff_at, args.handoff) {
                (Some(seconds), _) => HandoffSource::EstimatorAt { seconds },
                (None, Some(path)) => HandoffSource::RunToml(path),
                (None, None) => unreachable!("clap requires one of --handoff-at and --handoff"),
            };
            let request = UlogImport {
                ulog: args.ulog,
                frames: args.frames,
                camera: args.camera,
                imu_sensor: args.imu_sensor,
                imu_source: args.imu_topic.map(|t| match t {
                    ImuTopic::SensorCombined => ImuSource::SensorCombined,
                    ImuTopic::VehicleImu => ImuSource::VehicleImu,
                }),
                handoff,
                accept_truncated: args.accept_truncated,
                out: args.out.clone(),
            };
            let report = vanspr_import::import_ulog(&request)?;
            println!("wrote {}", args.out.display());
            print!("{}", report.to_toml()?);
            Ok(())
        }
    }
}
