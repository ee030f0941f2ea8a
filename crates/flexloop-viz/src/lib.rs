//! Pictures of runs, made from their snapshots and logs only: frames of plain geometry and their
//! captions, SVG plots, the offscreen wgpu renderer (feature `render`) and Rerun streaming, live
//! or to `.rrd` (feature `rerun`).

pub mod caption;
mod error;
pub mod frame;
#[cfg(feature = "rerun")]
mod live_sink;
pub mod plot;
#[cfg(feature = "render")]
pub mod render;
#[cfg(feature = "rerun")]
pub mod stream;

pub use caption::Caption;
pub use error::VizError;
pub use frame::{
    ellipses_of, model_at_targets, stiffness_ellipses, Disc, Frame, Polyline, Rgba,
    StiffnessEllipse,
};
#[cfg(feature = "render")]
pub use render::{Image, Renderer, View};
#[cfg(feature = "rerun")]
pub use stream::{RerunRecorder, RerunSinks, RerunStream, RerunTarget};
