//! Helpers shared by the study crate's tests.
#![allow(dead_code)]

use flexloop_study::{StudyError, StudyFile};
use std::path::PathBuf;

/// A study file of `tests/data`.
pub fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

/// The message of the `Invalid` error that loading and building `tests/data/NAME` gives (which
/// must name that file).
pub fn invalid_message(name: &str) -> String {
    match StudyFile::load(&data(name)).and_then(|f| f.build().map(|_| ())) {
        Err(StudyError::Invalid { path, message }) => {
            assert!(path.ends_with(name));
            message
        }
        other => panic!("{name}: expected Invalid, got {other:?}"),
    }
}
