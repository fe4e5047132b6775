//! ubo: an ask/tell optimisation service built on unscented Bayesian optimisation.
//!
//! Layers, each depending only on the ones above it:
//! - [`math`]: Gaussian processes, kernels, hyperparameter sampling, acquisition functions and
//!   their maximiser. Pure and synchronous.
//! - [`study`]: the study rules: search spaces, trials, outcomes, the budget, settings, and the
//!   engine that turns a study's data into suggestions.
//! - [`storage`]: persistence on SQLite or PostgreSQL (sqlx), behind one seam.
//! - [`app`]: the application service (ask, tell, engines, observation logs) over storage.
//! - [`http`]: the REST API, on the public [`wire`] types; [`tokens`]: API tokens and their
//!   scopes; [`bench`]: the benchmarks.

pub mod app;
pub mod bench;
pub mod cli;
pub mod http;
pub mod math;
pub mod storage;
pub mod study;
pub mod tokens;
pub use ubo_wire as wire;
