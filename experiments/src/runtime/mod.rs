//! How long runs run: jobs in lanes of threads, stopping on a signal, allocator tuning, the
//! stable hashes that name caches and finished cells, damaged records set aside, listings
//! printed to a pipe, and a study's units of work written for a scheduler.

pub mod alloc;
pub mod damaged;
pub mod hash;
pub mod lanes;
pub mod lock;
pub mod print;
pub mod schedule;
pub mod stop;
