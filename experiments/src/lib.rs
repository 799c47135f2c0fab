//! Composes `nerf` and `prune` into the paper's experiments: presets, tables, figures, CSV.
//!
//! The crate is cut into rooms (see `ARCHITECTURE.md` for what each may import):
//! `cli` (arguments), `commands` (one thin function per subcommand), `replay` (the paper's
//! replay: presets, cells, runner, paper data), `capacity` (the capacity sweep, its choice,
//! budget and report), `analysis` (claims, tables, report, merge), `engine` (inference,
//! export, timing), `bridge` (where `nerf` meets `prune`), `plots` and `runtime` (lanes,
//! stopping, allocator, hashing).

#![deny(unsafe_op_in_unsafe_fn, clippy::undocumented_unsafe_blocks)]

pub mod analysis;
pub mod bridge;
pub mod capacity;
pub mod cli;
pub mod commands;
pub mod engine;
pub mod pilot;
pub mod plots;
pub mod replay;
pub mod runtime;
