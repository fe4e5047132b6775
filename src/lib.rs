//! ubo: an ask/tell optimisation service built on unscented Bayesian optimisation.
//!
//! Layers, each depending only on the ones above it:
//! - [`math`]: Gaussian processes, kernels, hyperparameter sampling, acquisition functions and
//!   their maximiser. Pure and synchronous.
//! - `study`: search spaces, trials, outcomes and the rules that turn them into model data.
//! - `storage` and [`http`]: SQLite persistence and the REST API.

pub mod http;
pub mod math;
pub mod storage;
pub mod study;
pub mod wire;
