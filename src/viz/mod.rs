//! Pictures of simulation states: a frame of plain geometry and an offscreen wgpu renderer.

pub mod frame;
pub mod render;
pub mod report;
pub mod stream;

pub use frame::{Disc, Frame, Polyline, Rgba};
pub use render::{Image, Renderer, View, VizError};
pub use stream::{RerunStream, RerunTarget};
