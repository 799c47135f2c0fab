//! Scenes and cameras: the Blender/nerf_synthetic scenes on disk, scenes known in closed
//! form, camera orbits, the rays of a pixel, and PNG output.

pub mod analytic;
pub mod image;
pub mod orbit;
pub mod ray;
pub mod scene;
