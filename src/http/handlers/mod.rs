//! The handlers, one file per group of routes: extract, call the service, render.

pub mod model;
pub mod ops;
pub mod studies;
pub mod tokens;
pub mod trials;
