//! `vanspr import ulog` and `vanspr import rosbag`.

use anyhow::Result;
use vanspr_import::{bag::BagImport, px4::ImuSource, HandoffSource, UlogImport};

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
                video_offset_s: args.video_offset,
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
        ImportCommand::Rosbag(args) => {
            let handoff = match (args.handoff_at, args.handoff) {
                (Some(seconds), _) => HandoffSource::EstimatorAt { seconds },
                (None, Some(path)) => HandoffSource::RunToml(path),
                (None, None) => unreachable!("clap requires one of --handoff-at and --handoff"),
            };
            let request = BagImport {
                bag: args.bag,
                imu_topic: args.imu,
                image_topic: args.image,
                camera_info_topic: args.camera_info,
                fix_topic: args.fix,
                pressure_topic: args.pressure,
                camera: args.camera,
                imu_sensor: args.imu_sensor,
                handoff,
                out: args.out.clone(),
            };
            let report = vanspr_import::bag::import_bag(&request)?;
            println!("wrote {}", args.out.display());
            print!("{}", report.to_toml()?);
            Ok(())
        }
    }
}
