//! Typed errors of the `nerf` crate; every message names the file, field or value at fault.

use std::path::PathBuf;

/// Everything that can go wrong loading scenes, checkpoints or training.
#[derive(Debug, thiserror::Error)]
pub enum NerfError {
    #[error("scene folder {0} does not exist")]
    MissingFolder(PathBuf),
    #[error("split '{split}' does not exist: {path} not found")]
    MissingSplit { split: String, path: PathBuf },
    #[error("cannot read {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot write {path}: {source}")]
    Write {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("malformed JSON in {path}: {msg}")]
    Json { path: PathBuf, msg: String },
    #[error("image {0} is missing")]
    MissingImage(PathBuf),
    #[error("cannot decode image {path}: {msg}")]
    Image { path: PathBuf, msg: String },
    #[error("image {path} is {got_w}x{got_h}, expected {want_w}x{want_h} like the first image of the split")]
    ImageSize {
        path: PathBuf,
        got_w: u32,
        got_h: u32,
        want_w: u32,
        want_h: u32,
    },
    /// A camera no image could come from: its field of view outside (0, pi) or not finite,
    /// or a pose that is not a finite 4 x 4 matrix.
    #[error("impossible camera in {path}: {msg}")]
    Camera { path: PathBuf, msg: String },
    #[error("split file {0} has no frames")]
    EmptySplit(PathBuf),
    #[error("checkpoint {path}: {msg}")]
    Checkpoint { path: PathBuf, msg: String },
    #[error("checkpoint {path} is of another architecture: it holds {found}, expected {expected}")]
    Architecture {
        path: PathBuf,
        found: String,
        expected: String,
    },
    #[error("unknown scene {name:?}; known: {known}")]
    UnknownScene { name: String, known: String },
    #[error("invalid config: {0}")]
    Config(String),
    #[error("training diverged at step {step}: loss is {loss}")]
    Diverged { step: usize, loss: f32 },
    #[error("training stopped at step {step} when asked; its checkpoint resumes there")]
    Stopped { step: usize },
    #[error("training collapsed at step {step}: PSNR {psnr:.2} dB is within {margin:.1} dB of the all-white image's {white:.2} dB")]
    Collapsed {
        step: usize,
        psnr: f32,
        white: f32,
        margin: f32,
    },
}

/// Result alias of the crate.
pub type Result<T> = std::result::Result<T, NerfError>;

pub(crate) fn io_err(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> NerfError {
    let path = path.into();
    move |source| NerfError::Io { path, source }
}
