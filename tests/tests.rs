//! Integration tests of the `vanspr` binary, one module per topic.

mod calibrate;
mod campaign;
mod check_log;
mod filter_consistency;
mod fly;
mod fuzz_regressions;
mod hostile_inputs;
mod import_rosbag;
mod import_ulog;
mod inertial;
mod live;
mod stands_alone;
mod tight_update;
mod truth_frames;
mod util;
mod vision_brighton;
mod vision_loop;
mod vision_synthetic_match;
mod world_paging;
