//! Study rules: search spaces, outcomes, settings and the engine that turns them into suggestions.

pub mod bench;
pub mod engine;
pub mod outcome;
pub mod separation;
pub mod settings;
pub mod space;
pub mod stagnation;

pub use engine::{Engine, Incumbent, Incumbents, Observation, Prediction, Suggestion};
pub use outcome::{CollisionPenalty, Outcome};
pub use settings::{EngineSettings, Hyperparameters, Strategy};
pub use space::{Parameter, Space};
