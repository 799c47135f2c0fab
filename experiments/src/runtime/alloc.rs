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
///
/// Returns the settings glibc refused (empty when all took, and off glibc, where there is
/// nothing to set); `main` names them on stderr, as training then runs slower, not wrongly.
///
/// mimalloc as the global allocator (`--features mimalloc`) was measured against this,
/// alternating binaries: no difference above the machine's noise (`docs/crates-tried-2026-12-18.md`),
/// so the default keeps glibc and builds no C.
pub fn keep_freed_memory() -> Vec<&'static str> {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        [
            ("M_MMAP_THRESHOLD", libc::M_MMAP_THRESHOLD, 1 << 30),
            ("M_TRIM_THRESHOLD", libc::M_TRIM_THRESHOLD, i32::MAX),
            ("M_ARENA_MAX", libc::M_ARENA_MAX, 1),
        ]
        .into_iter()
        // SAFETY: mallopt only changes allocator parameters under glibc's own locks (it
        // returns 0 for a value it refuses and changes nothing then).
        .filter(|&(_, param, value)| unsafe { libc::mallopt(param, value) } != 1)
        .map(|(name, _, _)| name)
        .collect()
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    Vec::new()
}
