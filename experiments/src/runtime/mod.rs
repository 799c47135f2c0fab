//! How long runs run: jobs in lanes of threads, stopping on a signal, allocator tuning, the
//! stable hashes that name caches and finished cells, damaged records set aside, and listings
//! printed to a pipe.

pub mod alloc;
pub mod damaged;
pub mod hash;
pub mod lanes;
pub mod print;
pub mod stop;
