//! Pictures of simulation states: a frame of plain geometry and an offscreen wgpu renderer.

pub mod frame;
mod live_sink;
pub mod render;
pub mod report;
pub mod stream;

pub use frame::{
    ellipses_of, object_outlines, stiffness_ellipses, Disc, Frame, Polyline, Rgba, StiffnessEllipse,
};
pub use render::{Image, Renderer, View, VizError};
pub use stream::{RerunSinks, RerunStream, RerunTarget};
