//! How long runs run: jobs in lanes of threads, stopping on a signal, allocator tuning, and
//! the stable hashes that name caches and finished cells.

pub mod alloc;
pub mod hash;
pub mod lanes;
pub mod stop;
