//! Integration tests of the `vanspr` binary, one module per topic.

mod check_log;
mod inertial;
mod util;
