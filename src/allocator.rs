//! glibc's allocator set for OpenCV's large, short-lived buffers.
//!
//! SIFT allocates its pyramid afresh for every image (a dozen float images of up to 1600 x
//! 1066 for an up-sampled frame), and glibc's default hands such blocks back to the kernel as
//! soon as they are freed, so every image faults its pages in again: on the seed-replica suite
//! the kernel's share was a sixth of a tight run's CPU time. Keeping blocks up to 32 MiB in the
//! heap, and trimming it only past 256 MiB free, halved that share and took about a tenth off
//! the wall time of each run measured (`docs/vision.md`, "Speed").
#![allow(unsafe_code)]

/// The largest block kept in the heap rather than mapped alone (glibc's ceiling for it).
const MMAP_THRESHOLD_BYTES: i32 = 32 << 20;
/// Free heap kept rather than given back to the kernel.
const TRIM_THRESHOLD_BYTES: i32 = 256 << 20;

/// Set the allocator, first thing in `main`. Where the user has set glibc's malloc tunables
/// (`GLIBC_TUNABLES=glibc.malloc...`) theirs stand.
pub fn tune() {
    let users_own = std::env::var("GLIBC_TUNABLES").is_ok_and(|t| t.contains("glibc.malloc."));
    if users_own {
        return;
    }
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes two of the allocator's parameters, takes its own lock,
    // and is called before any other thread exists; it has no pointer arguments.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES);
        libc::mallopt(libc::M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES);
    }
}
