//! The design search (in progress).
