//! The NeRF field: its shape, its layers described once, the positional encoding, the named
//! parameter store, and the dfdx forward pass on the reference layer.

pub mod encoding;
pub mod layers;
pub mod mlp;
pub mod params;
pub mod reference_layer;
pub mod shape;
pub mod transpose;

pub use mlp::*;
pub use shape::FieldConfig;
