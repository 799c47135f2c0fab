//! Allocator tuning for the training loop's large, short-lived buffers.

/// Keeps freed memory inside the process. A training step allocates and frees buffers of
/// tens of megabytes; glibc by default serves them with `mmap` and returns them to the OS
/// on free, so every step pays for the kernel zeroing fresh pages again (a fifth of the
/// step time in a profile). Raising the mmap and trim thresholds makes them reuse the heap.
///
/// One arena: glibc gives other threads arenas of their own whose heaps hold at most 64 MB,
/// so on a sweep lane's thread every larger buffer was `mmap`ed and unmapped again whatever
/// the threshold. A 4x256 step at 1,024 rays took 4.1-4.4 s on a spawned thread with two
/// arenas and 2.3-2.4 s with one (2 threads each; 2.0 s on the main thread), and 43% of the
/// sweep's worker time was in the kernel.
pub fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes allocator parameters; called before any threads start.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 1 << 30);
        libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
        libc::mallopt(libc::M_ARENA_MAX, 1);
    }
}
