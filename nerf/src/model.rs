//! A NeRF model: a coarse and a fine field of the same shape, and how they render.

use serde::{Deserialize, Serialize};

use crate::error::Result;
use crate::field::{Field, FieldConfig};

/// Sampling along rays.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RenderConfig {
    /// Coarse samples per ray (paper: 64).
    pub n_coarse: usize,
    /// Extra importance samples per ray for the fine network (paper: 128); the fine network
    /// is evaluated at `n_coarse + n_fine` depths.
    pub n_fine: usize,
    /// Rays per forward pass when rendering whole images.
    pub chunk: usize,
}

impl Default for RenderConfig {
    fn default() -> Self {
        Self {
            n_coarse: 64,
            n_fine: 128,
            chunk: 4096,
        }
    }
}

/// Coarse and fine fields.
#[derive(Clone, Debug, PartialEq)]
pub struct Model {
    pub coarse: Field,
    pub fine: Field,
}

impl Model {
    /// Two freshly initialised fields (seeds `seed` and `seed + 1`).
    pub fn new(config: FieldConfig, seed: u64) -> Result<Self> {
        Ok(Self {
            coarse: Field::new(config, seed)?,
            fine: Field::new(config, seed.wrapping_add(1))?,
        })
    }

    /// The two fields with their names, `coarse` first.
    pub fn fields(&self) -> [(&'static str, &Field); 2] {
        [("coarse", &self.coarse), ("fine", &self.fine)]
    }

    /// Mutable access to a field by name (`coarse` or `fine`).
    pub fn field_mut(&mut self, name: &str) -> Option<&mut Field> {
        match name {
            "coarse" => Some(&mut self.coarse),
            "fine" => Some(&mut self.fine),
            _ => None,
        }
    }
}
