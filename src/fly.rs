//! `vanspr fly`: the command line's run, flown into its folder by `vanspr_flight::folder`.

use std::io::IsTerminal;

use anyhow::{bail, Result};
use vanspr_flight::folder::{fly_to_folder, Aiding, FlyRequest, Program};
use vanspr_flight::frame_feed::{FrameDevice, FrameFeed};
use vanspr_flight::imu_feed::ImuFeed;
use vanspr_flight::realtime::{Realtime, MAX_OUTPUT_HZ};
use vanspr_flight::solution::Endgame;
use vanspr_flight::{Progress, RunOptions};
use vanspr_live::mavlink_in::ImuReceiver;
use vanspr_live::{LiveOptions, LiveServer};
use vanspr_updater::grid::GridNoise;

use crate::flags::{FlyArgs, GridR, Mode, Update};

/// The thesis's constant grid measurement sigma per axis, metres (eq 3.83).
const THESIS_GRID_SIGMA_M: f64 = 20.0;

/// Frames done and the real-time factor on the terminal, as the run flies.
struct ProgressBar(indicatif::ProgressBar);

impl ProgressBar {
    /// Hidden with `--quiet` or off a terminal.
    fn new(quiet: bool) -> Self {
        Self(if quiet || !std::io::stderr().is_terminal() {
            indicatif::ProgressBar::hidden()
        } else {
            indicatif::ProgressBar::new(0).with_style(
                indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} frames, {msg}")
                    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
            )
        })
    }
}

impl Progress for ProgressBar {
    fn frame_done(&self, frames: usize, log_s: f64) {
        let bar = &self.0;
        bar.set_length(frames as u64);
        bar.inc(1);
        let wall_s = bar.elapsed().as_secs_f64();
        if wall_s > 0.0 {
            bar.set_message(format!("{:.1}x real time", log_s / wall_s));
        }
    }
}

/// The command line's options for the run, each checked.
fn run_options(args: &FlyArgs) -> Result<RunOptions> {
    if !(args.filter_hz.is_finite() && args.filter_hz > 0.0) {
        bail!(
            "--filter-hz must be a positive number, got {}",
            args.filter_hz
        );
    }
    if let Some(rate) = args.rate {
        if !(rate.is_finite() && rate > 0.0) {
            bail!("--rate must be a positive number of updates per second, got {rate}");
        }
    }
    if !(args.ratio > 0.0 && args.ratio < 1.0) {
        bail!("--ratio must lie between 0 and 1, got {}", args.ratio);
    }
    if !(args.output_hz >= 1.0 && args.output_hz <= MAX_OUTPUT_HZ) {
        bail!(
            "--output-hz must lie between 1 and {MAX_OUTPUT_HZ} solutions a second, got {}",
            args.output_hz
        );
    }
    if !(args.frame_delay_ms.is_finite() && (0.0..=10_000.0).contains(&args.frame_delay_ms)) {
        bail!(
            "--frame-delay-ms must lie between 0 and 10000, got {}",
            args.frame_delay_ms
        );
    }
    Ok(RunOptions {
        filter_hz: args.filter_hz,
        consider_map: !args.no_consider,
        ratio: args.ratio,
        render_every: args
            .render_every
            .unwrap_or(args.front_end.default_render_every())
            .max(1),
        sift_octave: args.sift_octave,
        thesis_window: args.thesis_window,
        schedule: args.schedule,
        rate_hz: args.rate,
        object_points: !args.terrain_points_only,
        front_end: args.front_end,
        baro: !args.no_baro,
        realtime: args
            .realtime
            .then(|| Realtime::new(args.output_hz, args.frame_delay_ms)),
        imu_feed: None,
        frame_feed: None,
    })
}

/// The aiding the command line asks for: `--update` (tight with `--world`, landmarks
/// without) under `--mode aided`; a vision update without `--world` is refused here, naming
/// the flag.
fn aiding(args: &FlyArgs) -> Result<Aiding> {
    let update = args.update.unwrap_or(if args.world.is_some() {
        Update::Tight
    } else {
        Update::Landmarks
    });
    let has_world = args.world.is_some();
    Ok(match (args.mode, update) {
        (Mode::Ins, _) => Aiding::Ins,
        (Mode::Aided, Update::Tight) if !has_world => bail!("--update tight needs --world PKG (a package from vworld build), or use --update landmarks with a log that has cam0/landmarks.csv"),
        (Mode::Aided, Update::Tight) => Aiding::Tight,
        (Mode::Aided, Update::Grid) if !has_world => {
            bail!("--update grid needs --world PKG (a package from vworld build)")
        }
        (Mode::Aided, Update::Grid) => Aiding::Grid(match args.grid_r {
            GridR::Constant => GridNoise::Constant(THESIS_GRID_SIGMA_M),
            GridR::Empirical => GridNoise::Empirical,
        }),
        (Mode::Aided, Update::Landmarks) => Aiding::Landmarks,
    })
}

/// The run's one-paragraph result: how fast, how many frames, the endgame against free
/// inertial's.
fn print_result(
    summary: &serde_json::Value,
    aiding: Aiding,
    endgame: Option<Endgame>,
    free_endgame: Option<Endgame>,
) {
    let number = |key: &str| summary[key].as_f64().unwrap_or(f64::NAN);
    let (duration_s, wall_s) = (number("duration_s"), number("wall_time_s"));
    println!(
        "flew {} ({}): {duration_s:.1} s of log in {wall_s:.2} s ({:.0}x real time), {}/{} frames used",
        summary["run"],
        aiding.name(),
        duration_s / wall_s,
        summary["frames_used"],
        summary["frames_offered"]
    );
    if let Some(e) = endgame {
        println!("endgame error against truth: horizontal {:.1} m, vertical {:.1} m, spherical {:.1} m ({:.0} ft)", e.horizontal_m, e.vertical_m, e.spherical_m, e.spherical_m / 0.3048);
    }
    if let (Some(e), Some(f), true) = (endgame, free_endgame, aiding != Aiding::Ins) {
        print_free(e, f);
    }
    let live = &summary["live"];
    if live.is_object() {
        let ms = |v: &serde_json::Value| v.as_f64().map_or("-".into(), |x| format!("{x:.1}"));
        println!(
            "live: frame latency p50 {} / p99 {} ms (frame interval {} ms), {} of {} frames dropped; {} outputs, age p50 {} / p99 {} ms",
            ms(&live["frame_latency_ms"]["p50"]),
            ms(&live["frame_latency_ms"]["p99"]),
            ms(&live["frame_interval_ms"]),
            live["frames_dropped"],
            live["frames_delivered"],
            live["outputs"],
            ms(&live["output_age_ms"]["p50"]),
            ms(&live["output_age_ms"]["p99"]),
        );
        if live["send_errors"].as_u64().unwrap_or(0) > 0 {
            eprintln!(
                "vanspr: warning: {} outputs could not be sent, e.g. {}",
                live["send_errors"], live["send_error_examples"]
            );
        }
    }
}

/// The free-inertial line beside the aided endgame.
fn print_free(e: Endgame, f: Endgame) {
    println!("free inertial on the same run:  horizontal {:.1} m, vertical {:.1} m, spherical {:.1} m ({:.0} ft); {}", f.horizontal_m, f.vertical_m, f.spherical_m, f.spherical_m / 0.3048, compared_with_free(e.spherical_m, f.spherical_m));
}

/// "60 % better" or, where aiding made it worse, "5.4 times free inertial's error" (a run that
/// read "-543 % better" helped no one).
fn compared_with_free(aided_m: f64, free_m: f64) -> String {
    if aided_m <= free_m {
        format!("{:.0} % better", 100.0 * (free_m - aided_m) / free_m)
    } else {
        format!("worse: {:.1} times free inertial's error", aided_m / free_m)
    }
}

pub fn run(args: &FlyArgs) -> Result<()> {
    let aiding = aiding(args)?;
    let mut options = run_options(args)?;
    // The handoff's stamp, where a live stream needs it to know which of its rows and frames
    // come after it.
    let handoff_ns = match args.imu_mavlink.is_some() || args.frames_live {
        true => Some(
            vanspr_runlog::RunToml::read(&args.log.join("run.toml"))?
                .init
                .timestamp_ns,
        ),
        false => None,
    };
    // The IMU from an autopilot: listening before the run starts, so that a port in use
    // stops it at once.
    let _receiver = match &args.imu_mavlink {
        Some(address) => {
            if !(args.imu_wait_s.is_finite() && args.imu_wait_s > 0.0) {
                bail!(
                    "--imu-wait-s must be a positive number of seconds, got {}",
                    args.imu_wait_s
                );
            }
            let receiver = ImuReceiver::bind(address, args.imu_wait_s)?;
            let feed = ImuFeed::default();
            options.imu_feed = Some(feed.clone());
            if !args.quiet {
                eprintln!("vanspr: listening for the IMU on {address}");
            }
            Some(receiver.spawn(
                std::sync::Arc::clone(&feed.0),
                handoff_ns.unwrap_or_default(),
            ))
        }
        None => None,
    };
    let live_frames_flag = match (args.frames_live, &args.frames_device) {
        (true, _) => Some("--frames-live"),
        (false, Some(_)) => Some("--frames-device"),
        (false, None) => None,
    };
    if let Some(flag) = live_frames_flag {
        if args.schedule != vanspr_flight::Schedule::EveryFrame || args.rate.is_some() {
            bail!("{flag} takes every frame as it comes: --schedule and --rate need the frames known ahead");
        }
        if aiding == Aiding::Landmarks {
            bail!("{flag} takes frames to see with: --update landmarks reads cam0/landmarks.csv, known ahead");
        }
    }
    let frames_device = match &args.frames_device {
        Some(spec) => {
            if !args.video_offset.is_finite() {
                bail!(
                    "--video-offset must be a number of seconds, got {}",
                    args.video_offset
                );
            }
            options.frame_feed = Some(FrameFeed::default());
            Some(match spec.parse::<i32>() {
                Ok(index) => FrameDevice::Camera(index),
                Err(_) => FrameDevice::Video {
                    path: spec.into(),
                    offset_s: args.video_offset,
                },
            })
        }
        None => None,
    };
    let _watcher = match args.frames_live {
        true => {
            let frames_dir = args.log.join("cam0/data");
            if !frames_dir.is_dir() {
                bail!(
                    "--frames-live: {} is not a folder; the camera's process writes its frames there",
                    frames_dir.display()
                );
            }
            let feed = FrameFeed::default();
            options.frame_feed = Some(feed.clone());
            Some(feed.0.watch(frames_dir, handoff_ns.unwrap_or_default()))
        }
        false => None,
    };
    let request = FlyRequest {
        log: args.log.clone(),
        world: args.world.clone(),
        world_open: vanspr_world::OpenOptions {
            memory_budget_bytes: (args.world_memory_mb as usize) << 20,
        },
        thesis_flat: args.thesis_flat,
        aiding,
        grid_r: matches!(aiding, Aiding::Grid(_)).then(|| format!("{:?}", args.grid_r)),
        options,
        out: args.out.clone(),
        frames_device,
    };
    let program = Program {
        version: env!("CARGO_PKG_VERSION"),
        git_hash: env!("VANSPR_GIT_HASH"),
    };
    let progress = ProgressBar::new(args.quiet);
    let quiet = args.quiet;
    let warn = |problem: &vanspr_runlog::Problem| {
        if !quiet {
            eprintln!("vanspr: warning: {problem}");
        }
    };
    let flown = if args.realtime {
        let live = LiveServer::new(
            &LiveOptions {
                mavlink: args.mavlink.clone(),
                mavlink_system_id: args.mavlink_system,
                nmea: args.nmea.clone(),
            },
            &progress,
        )?;
        if let (Some(address), false) = (live.nmea_address(), args.quiet) {
            eprintln!("vanspr: serving NMEA on tcp:{address}");
        }
        fly_to_folder(&request, program, &live, &warn)?
    } else {
        fly_to_folder(&request, program, &progress, &warn)?
    };
    progress.0.finish_and_clear();
    if !args.quiet {
        print_result(&flown.summary, aiding, flown.endgame, flown.free_endgame);
        println!(
            "solution written to {}; report: {}",
            flown.out.display(),
            flown.report.display()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::{compared_with_free, run_options};
    use clap::Parser;

    /// `vanspr fly`'s flag defaults are the library's defaults (`vanspr calibrate` flies with
    /// the latter).
    #[test]
    fn the_flags_default_to_the_librarys_run_options() {
        let cli = crate::flags::Cli::parse_from(["vanspr", "fly", "--log", "run7"]);
        let crate::flags::Command::Fly(args) = cli.command else {
            panic!("fly");
        };
        assert_eq!(
            run_options(&args).expect("options"),
            vanspr_flight::RunOptions::default()
        );
    }

    /// Without `--render-every`, each front end keyframes at its own interval (tracking 5,
    /// classic 3, the comparison it is kept for); given, it stands for either.
    #[test]
    fn the_keyframe_interval_defaults_by_front_end() {
        let interval = |extra: &[&str]| {
            let mut argv = vec!["vanspr", "fly", "--log", "run7"];
            argv.extend_from_slice(extra);
            let crate::flags::Command::Fly(args) = crate::flags::Cli::parse_from(argv).command
            else {
                panic!("fly");
            };
            run_options(&args).expect("options").render_every
        };
        assert_eq!(interval(&[]), 5);
        assert_eq!(interval(&["--front-end", "classic"]), 3);
        assert_eq!(
            interval(&["--front-end", "classic", "--render-every", "4"]),
            4
        );
        assert_eq!(interval(&["--render-every", "2"]), 2);
    }

    #[test]
    fn a_worse_run_says_worse_not_a_negative_improvement() {
        assert_eq!(compared_with_free(50.0, 125.0), "60 % better");
        assert_eq!(
            compared_with_free(554.0, 86.0),
            "worse: 6.4 times free inertial's error"
        );
    }
}
