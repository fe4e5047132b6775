//! `ubo bench`: the engine's time per suggestion and the HTTP server's throughput and latency.

pub mod engine;
pub mod functions;
pub mod http;
