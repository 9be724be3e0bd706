//! Process-wide CPU settings for the commands that run the affordance network.

use anyhow::{bail, Result};

/// Sets libtorch's intra-op thread count and keeps freed activation memory in the heap.
///
/// glibc hands blocks above its mmap threshold straight back to the kernel when they are
/// freed, and trims the heap top, so every training step page-faults its activations (tens
/// of MB) back in: on this machine a quarter of a training epoch's time went to the kernel.
/// Raising the threshold to glibc's cap (32 MB) and the trim threshold to 1 GB keeps them;
/// measured on a batch-16 static step this cut kernel time 2-3x and the step by about 15 %
/// (docs/affordance.md). PyTorch users get the same effect from jemalloc or tcmalloc.
pub fn configure(threads: i32) -> Result<()> {
    if threads < 1 {
        bail!("--threads must be at least 1, got {threads}");
    }
    tch::set_num_threads(threads);
    keep_freed_memory();
    Ok(())
}

#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn keep_freed_memory() {
    const MMAP_THRESHOLD: i32 = 32 << 20;
    const TRIM_THRESHOLD: i32 = 1 << 30;
    const TOP_PAD: i32 = 64 << 20;
    // SAFETY: mallopt only changes allocator tunables; it takes the allocator's own lock and
    // is called before the network allocates anything. A refused value leaves the default.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, MMAP_THRESHOLD);
        libc::mallopt(libc::M_TRIM_THRESHOLD, TRIM_THRESHOLD);
        libc::mallopt(libc::M_TOP_PAD, TOP_PAD);
    }
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn keep_freed_memory() {}
