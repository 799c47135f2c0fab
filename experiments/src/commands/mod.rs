//! One thin function per subcommand of the `experiments` binary; `main` only parses and
//! dispatches here. The work itself lives in the other rooms.

pub mod bench;
pub mod capacity;
pub mod model;
pub mod pilot;
pub mod replay;
pub mod scales;
pub mod scene;
