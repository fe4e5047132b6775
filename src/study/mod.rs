//! Study rules: search spaces, trials and their outcomes, the budget, settings and their
//! defaults, and the engine that turns a study's data into suggestions. Each rule has one home
//! here; nothing in this layer does I/O.

pub mod counts;
pub mod engine;
pub mod lease;
pub mod outcome;
pub mod separation;
pub mod settings;
pub mod space;
pub mod stagnation;
pub mod text;
pub mod trial;

pub use counts::TrialCounts;
pub use engine::{Engine, Incumbent, Incumbents, Observation, Prediction, Suggestion};
pub use outcome::{CollisionPenalty, Outcome};
pub use settings::{EngineSettings, Hyperparameters, Strategy};
pub use space::{Parameter, Space};
pub use text::Violation;
pub use trial::{Id, TrialOrigin, TrialState};
