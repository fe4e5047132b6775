//! `grasp-sim`: an iCub-like robot hand closing on a glass, a bottle and a mug, with
//! collision counts and grasp-wrench-space quality, after the paper's Simox setup
//! (Castanheira et al., 3-D unscented Bayesian optimisation of safe grasps, Sec. 4-5).
//!
//! Geometry ([`hand`], [`objects`]) is separate from the quality measure ([`quality`]),
//! the trial procedure ([`trial`]) and the dynamic scene ([`scene`]).
//!
//! ```no_run
//! use grasp_sim::{ObjectKind, Offset, Simulator};
//! let sim = Simulator::new(ObjectKind::Glass);
//! let b = sim.bounds();
//! let out = sim.trial(Offset::new(0.0, 0.0, 10.0), 7);
//! println!("{} {}", out.quality, serde_json::to_string(&out).unwrap());
//! # let _ = b;
//! ```

// index loops read better than iterator chains in the small fixed-size numerics here
#![allow(clippy::needless_range_loop)]

pub mod bench;
pub mod client;
pub mod demo;
pub mod experiment;
pub mod hand;
#[cfg(feature = "local-server")]
pub mod local_server;
pub mod objects;
pub mod optimize;
pub mod quality;
pub mod render;
pub mod rng;
pub mod scene;
pub mod server;
pub mod trial;

pub use objects::{Bounds, GraspObject, ObjectKind};
pub use quality::{ConeModel, GraspQuality, QualityParams};
pub use trial::{Measure, Observation, Offset, SimConfig, Simulator, TrialOutcome};
