//! The shape of one field network (depth, width, skip, encoding frequencies) and its checks;
//! its layers are derived from it in [`super::layers`].

use serde::{Deserialize, Serialize};

use crate::error::{NerfError, Result};

/// Shape of one field network.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct FieldConfig {
    pub depth: usize,
    pub width: usize,
    /// Index of the layer that reads `[gamma(x), h]`; `None` for no skip.
    pub skip: Option<usize>,
    /// Frequencies of the position encoding (paper: 10).
    pub pos_freqs: usize,
    /// Frequencies of the direction encoding (paper: 4).
    pub dir_freqs: usize,
}

impl Default for FieldConfig {
    /// The paper's 8x256 field with the skip at layer 4.
    fn default() -> Self {
        Self {
            depth: 8,
            width: 256,
            skip: Some(4),
            pos_freqs: 10,
            dir_freqs: 4,
        }
    }
}

impl FieldConfig {
    /// A field of `depth` x `width` with the skip at `depth / 2` (none below depth 3).
    pub fn sized(depth: usize, width: usize) -> Self {
        Self {
            depth,
            width,
            skip: (depth >= 3).then_some(depth / 2),
            ..Self::default()
        }
    }

    /// Checks the shape is buildable.
    pub fn validate(&self) -> Result<()> {
        if self.depth == 0 || self.width < 2 || !self.width.is_multiple_of(2) {
            return Err(NerfError::Config(format!(
                "field depth {} / width {}: depth must be >= 1 and width even and >= 2",
                self.depth, self.width
            )));
        }
        if let Some(s) = self.skip {
            if s == 0 || s >= self.depth {
                return Err(NerfError::Config(format!(
                    "skip layer {s} must be in 1..{}",
                    self.depth
                )));
            }
        }
        Ok(())
    }

    /// A human-readable name of the shape, e.g. `8x64 skip 4`.
    pub fn describe(&self) -> String {
        match self.skip {
            Some(s) => format!(
                "{}x{} skip {s} (pe {}/{})",
                self.depth, self.width, self.pos_freqs, self.dir_freqs
            ),
            None => format!(
                "{}x{} (pe {}/{})",
                self.depth, self.width, self.pos_freqs, self.dir_freqs
            ),
        }
    }
}
