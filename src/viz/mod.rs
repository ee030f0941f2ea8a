//! Pictures of runs, made from their snapshots and logs only: frames of plain geometry, the
//! offscreen wgpu renderer, the HTML report, and Rerun streaming (feature `rerun`).

pub mod caption;
pub mod frame;
#[cfg(feature = "rerun")]
mod live_sink;
pub mod render;
pub mod report;
#[cfg(feature = "rerun")]
pub mod stream;

pub use caption::Caption;
pub use frame::{
    ellipses_of, model_at_targets, stiffness_ellipses, Disc, Frame, Polyline, Rgba,
    StiffnessEllipse,
};
pub use render::{Image, Renderer, View, VizError};
#[cfg(feature = "rerun")]
pub use stream::{RerunRecorder, RerunSinks, RerunStream, RerunTarget};
