//! The public request and response types of the ubo REST API under `/v1`.
//!
//! Self-contained: a client (the `ubo-client` crate, the simulator, another language via
//! `openapi/openapi.json`) needs nothing else. Parameter values are in the user's units and keyed by parameter name;
//! `unit` fields are the same point in the unit cube, in the study's parameter order.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

mod decode;

/// Identifier of a study or a trial.
pub type Id = i64;

/// Parameter values by name, in the user's units.
pub type Assignment = BTreeMap<String, f64>;

/// The media type of every error body (RFC 9457).
pub const PROBLEM_CONTENT_TYPE: &str = "application/problem+json";

/// One named, bounded, continuous parameter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ParameterSpec {
    pub name: String,
    pub low: f64,
    pub high: f64,
}

/// Which acquisition function and incumbent a study uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Strategy {
    /// Unscented expected improvement and the unscented incumbent.
    Ubo,
    /// Plain expected improvement and the best observed value.
    Bo,
}

/// Input noise sigma_x in unit-cube units: one value for every parameter, or one per parameter.
// Decoded by hand (`decode.rs`), so that a bad entry is named by its own path.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
#[serde(untagged)]
pub enum InputNoise {
    Uniform(f64),
    PerParameter(Vec<f64>),
}

/// How large a collision's penalty is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum PenaltyScale {
    /// Scaled by the qualities seen: q_min - (q_max - q_min) (1 - exp(-lambda n)).
    Qualities,
    /// The paper's absolute form: -(1 - exp(-lambda n)).
    Absolute,
}

/// The collision penalty: a collision with n contacts enters the model as
/// q_min - (q_max - q_min) (1 - exp(-lambda n)) (scaled by the range of the qualities seen,
/// the default), or as the paper's -(1 - exp(-lambda n)) (`scale: absolute`), or as 0 when
/// disabled.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CollisionPenalty {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<bool>)]
    pub enabled: Option<bool>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<f64>)]
    pub lambda: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<PenaltyScale>)]
    pub scale: Option<PenaltyScale>,
}

/// Where the sigma points of a candidate near the box boundary lie.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum SigmaPointBounds {
    /// Free to leave the box (the method authors' code); the model extrapolates there.
    Unclipped,
    /// Clamped into the box, onto the face they cross.
    Clipped,
}

/// How the Gaussian process's kernel hyperparameters are chosen.
// Decoded field by field (`decode.rs`), so that a bad field is named by its own path.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
#[serde(tag = "mode", rename_all = "snake_case", deny_unknown_fields)]
pub enum Hyperparameters {
    /// Marginalised by slice sampling with `particles` chains; `burn_in` sweeps on the first fit
    /// and again each time the observations double, `sweeps` more per new observation otherwise.
    /// Absent numbers take the engine's defaults (the study shows them).
    Mcmc {
        #[serde(default, skip_serializing_if = "Option::is_none")]
        particles: Option<u32>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        burn_in: Option<u32>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        sweeps: Option<u32>,
    },
    /// The posterior mode.
    Map {},
    /// Fixed length-scales (unit-cube units, one per parameter) and signal variance.
    Fixed {
        length_scales: Vec<f64>,
        signal_variance: f64,
    },
}

/// A request to create a study. Everything but `name` and `parameters` has the paper's default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct StudyCreate {
    pub name: String,
    /// 1 to 16 parameters; point coordinates follow this order.
    pub parameters: Vec<ParameterSpec>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Strategy>)]
    pub strategy: Option<Strategy>,
    /// Default (paper) 0.03 for every parameter.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input_noise: Option<InputNoise>,
    /// The unscented transform's k; default 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma_point_k: Option<f64>,
    /// Sigma points at the boundary: `unclipped` (default) or `clipped`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma_points: Option<SigmaPointBounds>,
    /// Latin hypercube points served before any model-based point; default 20.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub initial_design: Option<u32>,
    /// The most trials ask may hand out (abandoned and expired ones excepted); none for no
    /// limit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub budget: Option<u32>,
    /// Seconds an asked trial is held without a heartbeat; default 600.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lease_seconds: Option<u32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub collision_penalty: Option<CollisionPenalty>,
    /// Standard deviation of the observation noise on the raw target scale; default 1e-4.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub observation_noise: Option<f64>,
    /// Default: MCMC with the engine's default particles, burn-in and sweeps.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hyperparameters: Option<Hyperparameters>,
    /// The smallest distance between a model-based suggestion and any observed or pending
    /// point, in standard deviations of the input noise (an ellipsoid); default 0.5. 0 allows
    /// replicates of observed points, for noisy observations.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_separation: Option<f64>,
    /// The reference library's stagnation guard: after more than this many consecutive
    /// model-based results within the observation noise of the previous one, the next point is
    /// random; default 20, 0 turns it off.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stagnation_jump: Option<u32>,
    /// The depth of the model's bowl-shaped prior mean, in standard deviations of the
    /// observed values: 0 at the box's centre, falling to -depth at its corners, so that far
    /// from every observation the interior is believed better than the faces; default 1, 0 is
    /// the paper's zero mean.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prior_mean_depth: Option<f64>,
    /// Seed of every random choice of the study; drawn at random when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// Free-form JSON object kept with the study.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub metadata: Option<serde_json::Value>,
}

impl StudyCreate {
    /// A request for a study over `parameters` with every other setting at its default.
    pub fn new(name: impl Into<String>, parameters: Vec<ParameterSpec>) -> Self {
        Self {
            name: name.into(),
            parameters,
            strategy: None,
            input_noise: None,
            sigma_point_k: None,
            sigma_points: None,
            initial_design: None,
            budget: None,
            lease_seconds: None,
            collision_penalty: None,
            observation_noise: None,
            hyperparameters: None,
            min_separation: None,
            stagnation_jump: None,
            prior_mean_depth: None,
            seed: None,
            metadata: None,
        }
    }
}

/// The resolved optimisation settings of a study.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct StudySettings {
    pub strategy: Strategy,
    /// sigma_x per parameter, in unit-cube units.
    pub input_noise: Vec<f64>,
    pub sigma_point_k: f64,
    pub sigma_points: SigmaPointBounds,
    pub initial_design: u32,
    pub observation_noise: f64,
    pub collision_penalty: CollisionPenalty,
    pub hyperparameters: Hyperparameters,
    pub min_separation: f64,
    pub stagnation_jump: u32,
    pub prior_mean_depth: f64,
    pub seed: u64,
    /// Seconds an asked trial is held without a heartbeat.
    pub lease_seconds: u32,
}

/// How far a study has come.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
pub struct Progress {
    pub pending: u64,
    pub completed: u64,
    pub failed: u64,
    pub abandoned: u64,
    /// Trials whose lease ran out before a tell.
    pub expired: u64,
    /// All trials, imported ones included.
    pub total: u64,
    /// Trials created by ask (imported ones excluded).
    pub asked: u64,
    #[schema(required = true)]
    pub budget: Option<u64>,
    /// Trials ask may still hand out; none without a budget.
    #[schema(required = true)]
    pub budget_left: Option<u64>,
}

/// A study.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Study {
    pub id: i64,
    pub name: String,
    pub parameters: Vec<ParameterSpec>,
    pub settings: StudySettings,
    #[schema(value_type = Object)]
    pub metadata: serde_json::Value,
    /// RFC 3339, UTC.
    pub created_at: String,
    pub progress: Progress,
}

/// Where a trial is in its life.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum TrialState {
    /// Asked, not yet told.
    Pending,
    /// Told a quality or a collision; in the model.
    Completed,
    /// Could not be evaluated because of its parameters; left out of the model.
    Failed,
    /// Given up for reasons unrelated to its parameters; never modelled, never re-suggested.
    Abandoned,
    /// Its lease ran out before a tell: no longer held, out of the budget and the model's
    /// fantasies, its point free again. A late tell is still accepted.
    Expired,
}

/// Where a trial's point came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum TrialOrigin {
    /// A Latin hypercube point of the initial design, handed out by ask.
    InitialDesign,
    /// The maximiser of the acquisition function, handed out by ask.
    Acquisition,
    /// A uniform random point, handed out by ask after the initial design while nothing is
    /// modelled yet (every earlier trial failed or is pending).
    Random,
    /// Told without ask.
    Imported,
}

/// The observed result of a trial.
// Decoded field by field (`decode.rs`), so that a bad field is named by its own path.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Outcome {
    /// A measured quality (finite), maximised as is.
    Quality { value: f64 },
    /// The hand collided with the object; `contacts` links and palm intersected it.
    Collision { contacts: u32 },
    /// The parameters made the trial impossible to evaluate; left out of the model.
    Failed { reason: String },
    /// Given up for reasons unrelated to the parameters; never modelled.
    Abandoned {},
}

/// One evaluation of the objective.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Trial {
    pub id: i64,
    pub study_id: i64,
    pub state: TrialState,
    pub origin: TrialOrigin,
    /// Index into the initial design, for initial-design trials.
    #[schema(required = true)]
    pub design_index: Option<u32>,
    /// The client that asked for it, if it gave an id.
    #[schema(required = true)]
    pub client_id: Option<String>,
    /// The point in the user's units.
    #[schema(value_type = BTreeMap<String, f64>)]
    pub parameters: Assignment,
    /// The point in the unit cube, in parameter order.
    pub unit: Vec<f64>,
    #[schema(required = true)]
    pub outcome: Option<Outcome>,
    /// What the trial contributes to the model (quality, or penalised collision); none when the
    /// trial is pending, failed or abandoned.
    #[schema(required = true)]
    pub target: Option<f64>,
    /// RFC 3339, UTC.
    pub created_at: String,
    #[schema(required = true)]
    pub finished_at: Option<String>,
    /// Until when the trial is held (RFC 3339, UTC, the server's clock): for a pending trial,
    /// when its lease runs out (a heartbeat extends it by the study's `lease_seconds`); for an
    /// expired one, when it ran out; null once told.
    #[schema(required = true)]
    pub lease_expires_at: Option<String>,
}

/// A request for new trials.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct AskRequest {
    /// How many trials, 1 to 64; default 1.
    #[serde(default = "default_count")]
    pub count: u32,
    /// Makes ask retry-safe: while this client holds unfinished trials, asking returns them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub client_id: Option<String>,
}

impl Default for AskRequest {
    fn default() -> Self {
        Self {
            count: default_count(),
            client_id: None,
        }
    }
}

fn default_count() -> u32 {
    1
}

/// The trials handed out by ask.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct AskResponse {
    pub trials: Vec<Trial>,
    /// True when these are the client's unfinished trials from an earlier ask.
    pub resumed: bool,
}

/// The outcome of an asked trial.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct TellRequest {
    pub outcome: Outcome,
}

/// A trial told without ask, for example an earlier evaluation imported into the study.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ImportRequest {
    /// Every parameter of the study, by name, inside its bounds.
    #[schema(value_type = BTreeMap<String, f64>)]
    pub parameters: Assignment,
    pub outcome: Outcome,
}

/// Paging of a list: `limit` items (1 to 1000, default 100) after skipping `offset`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct PageQuery {
    pub limit: Option<u32>,
    pub offset: Option<u64>,
}

/// Paging of the trials of a study, optionally only those in one state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct TrialQuery {
    pub state: Option<TrialState>,
    pub limit: Option<u32>,
    pub offset: Option<u64>,
}

/// One page of a list, in creation order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Page<T> {
    pub items: Vec<T>,
    /// Items in the whole list.
    pub total: u64,
    pub offset: u64,
    pub limit: u32,
}

/// An observed trial singled out as the current best.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Incumbent {
    pub trial_id: i64,
    #[schema(value_type = BTreeMap<String, f64>)]
    pub parameters: Assignment,
    pub unit: Vec<f64>,
    /// The trial's model target.
    pub target: f64,
    /// For the observed incumbent its target; for the unscented one u(x), the expected target
    /// under the input noise as the unscented transform estimates it.
    pub value: f64,
}

/// Both incumbents. The study's strategy names the one it recommends: `unscented` for UBO,
/// `observed` for BO.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Best {
    pub strategy: Strategy,
    /// Completed trials in the model.
    pub observations: u64,
    #[schema(required = true)]
    pub observed: Option<Incumbent>,
    #[schema(required = true)]
    pub unscented: Option<Incumbent>,
}

/// Points at which to evaluate the model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PredictRequest {
    /// 1 to 1000 points, each with every parameter of the study.
    #[schema(value_type = Vec<BTreeMap<String, f64>>)]
    pub points: Vec<Assignment>,
}

/// The model's prediction at one point, on the raw target scale.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct PointPrediction {
    #[schema(value_type = BTreeMap<String, f64>)]
    pub parameters: Assignment,
    pub unit: Vec<f64>,
    pub mean: f64,
    pub std: f64,
    /// Expected improvement over the strategy's incumbent value.
    pub ei: f64,
    /// Unscented expected improvement.
    pub uei: f64,
}

/// Predictions in the order of the points asked for.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct PredictResponse {
    pub predictions: Vec<PointPrediction>,
}

/// What an API token may do; each scope includes the ones before it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum TokenScope {
    /// Every GET, and predict.
    Read,
    /// Also ask, tell, heartbeat and import.
    Write,
    /// Also create and delete studies, and manage tokens.
    Admin,
}

/// A request for a new API token.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct TokenCreate {
    /// Who or what it is for (1 to 1000 characters).
    pub name: String,
    pub scope: TokenScope,
}

/// An API token, without its secret.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Token {
    pub id: i64,
    pub name: String,
    pub scope: TokenScope,
    /// RFC 3339, UTC.
    pub created_at: String,
    #[schema(required = true)]
    pub revoked_at: Option<String>,
}

/// A new token and its secret, shown this once: the server keeps only its hash.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct CreatedToken {
    pub token: Token,
    /// `ubo_` and 43 characters; send it as `Authorization: Bearer <secret>`.
    pub secret: String,
}

/// The answer of `GET /healthz`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
pub struct Health {
    pub status: String,
}

/// One thing wrong with a request.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
pub struct FieldError {
    /// JSON pointer (RFC 6901) into the request body, or the name of a query or path parameter.
    pub pointer: String,
    pub detail: String,
}

/// An error, as an RFC 9457 problem details object (`application/problem+json`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
pub struct Problem {
    /// A URI naming the kind of problem; relative to the API (`/problems/...`).
    #[serde(rename = "type")]
    pub kind: String,
    pub title: String,
    pub status: u16,
    pub detail: String,
    /// The request path.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub instance: Option<String>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub errors: Vec<FieldError>,
}
