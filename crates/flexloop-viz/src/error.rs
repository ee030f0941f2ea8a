//! Why a picture or a stream could not be made.

use thiserror::Error;

/// Why a picture could not be made.
#[derive(Debug, Error)]
pub enum VizError {
    /// No graphics adapter (install Mesa's software Vulkan: `mesa-vulkan-drivers`).
    #[error("no graphics adapter found ({0}); on a machine without a GPU install Mesa's software Vulkan (Debian: mesa-vulkan-drivers libvulkan1)")]
    NoAdapter(String),
    /// The device could not be opened.
    #[error("cannot open the graphics device: {0}")]
    Device(String),
    /// Reading the picture back failed.
    #[error("cannot read the picture back: {0}")]
    Readback(String),
    /// The frame is empty.
    #[error("nothing to draw")]
    Empty,
    /// The Rerun stream failed.
    #[error("Rerun: {0}")]
    Stream(String),
    /// A viewer address that is not one.
    #[error("Rerun: `{url}`: {reason}; use e.g. rerun+http://127.0.0.1:9876/proxy")]
    ViewerAddress {
        /// The address given.
        url: String,
        /// What is wrong with it.
        reason: String,
    },
    /// Nothing listens where the viewer should be.
    #[error("Rerun: nothing answers at {address} ({url}): {remedy}")]
    ViewerAbsent {
        /// `host:port`.
        address: String,
        /// The viewer's URL.
        url: String,
        /// What to do about it.
        remedy: &'static str,
    },
    /// The viewer could not be spawned.
    #[error(
        "Rerun: cannot spawn the viewer: {0} (install it with `pip install rerun-sdk==0.36.*`)"
    )]
    Spawn(String),
    /// The recording file could not be created.
    #[error("Rerun: {path}: {reason}")]
    RecordingFile {
        /// The file.
        path: String,
        /// Why.
        reason: String,
    },
    /// The PNG could not be written.
    #[error("cannot write {path}: {reason}")]
    Png {
        /// The file.
        path: String,
        /// Why.
        reason: String,
    },
}
