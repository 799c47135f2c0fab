//! Hierarchical volume rendering: depths along rays (stratified and importance), compositing
//! onto white and its backward, and the renderer that runs the coarse and fine fields.

pub mod composite;
pub mod density_ball;
pub mod renderer;
pub mod sampling;
