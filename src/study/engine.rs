//! The optimisation engine of one study: from settings and observations to the next points,
//! the incumbents and predictions. Synchronous and free of I/O; all points are in the unit cube.

use std::cell::Cell;
use std::sync::Arc;

use faer::{Mat, MatRef};
use rand::RngExt;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::separation::Separation;
use super::settings::{
    EngineSettings, Hyperparameters, SettingsError, SigmaPointBounds, Strategy, validate,
};
use crate::math::acquisition::SigmaPoints;
use crate::math::design::latin_hypercube;
use crate::math::gp::{GaussianProcess, LANES};
use crate::math::hyperparameters::{
    Chain, Interrupted, MapSearch, Posterior, Prior, SliceSettings, advance_chains, kernel_of,
    maximum_a_posteriori,
};
use crate::math::kernel::PairwiseDifferences;
use crate::math::lattice::ScreenedLattice;
use crate::math::maximise::{GlobalStage, MaximiserSettings, refine, screened_argmax, to_matrix};
use crate::math::mixture::Mixture;
use crate::math::prior_mean::PriorMean;
use crate::math::{mix_seed, seeded_rng};

/// One modelled observation: a unit-cube point and its model target (quality, or penalised
/// collision; see [`super::outcome::Outcome::target`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    pub x: Vec<f64>,
    pub y: f64,
}

/// The stages of a suggestion, each timed by a `tracing` span of this name at debug level
/// (target [`stage::TARGET`]), entered on the calling thread, one after another: a subscriber
/// can time them (`ubo bench engine --stages`); at the default log level they cost nothing.
pub mod stage {
    /// The spans' target: with `RUST_LOG=ubo::engine=debug` the server logs each stage's close
    /// with its busy time.
    pub const TARGET: &str = "ubo::engine";
    /// The hyperparameter update (the chains' sweeps, MCMC, or the posterior mode's search)
    /// and one GP per particle conditioned on the data: an advanced chain's GP is fitted where
    /// the chain ends, from the factorisation its last sweep left.
    pub const HYPERPARAMETERS: &str = "hyperparameters";
    /// The unscented outcome u(x) at every observation, for the unscented incumbent.
    pub const INCUMBENTS: &str = "incumbents";
    /// The pending points entered as fantasies (only for points asked while others pend).
    pub const FANTASIES: &str = "fantasies";
    /// The maximiser's global stage: the sigma lattice's and the Latin hypercube's values or
    /// bounds.
    pub const GLOBAL: &str = "global stage";
    /// Exact values where the global stage's bounds could reach a start.
    pub const SETTLE: &str = "settle";
    /// The compass searches from the best starts.
    pub const LOCAL: &str = "local stage";
    /// Every stage, in the order a suggestion runs them.
    pub const ALL: [&str; 6] = [
        HYPERPARAMETERS,
        INCUMBENTS,
        FANTASIES,
        GLOBAL,
        SETTLE,
        LOCAL,
    ];
}

/// Enters the span of a suggestion's stage (see [`stage`]).
macro_rules! stage_span {
    ($name:expr) => {
        tracing::debug_span!(target: stage::TARGET, $name).entered()
    };
}

/// Where a suggested point came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Origin {
    /// Point `index` of the Latin hypercube initial design.
    InitialDesign { index: usize },
    /// The maximiser of the acquisition function.
    Acquisition,
    /// A uniform random point: past the initial design with no modelled observation yet, or
    /// the stagnation guard's jump.
    Random,
}

/// What the engine is told about a study when it is asked for points.
#[derive(Debug, Clone, Copy)]
pub struct AskContext<'a> {
    /// How many points the study has handed out before (initial-design points are served
    /// while this is below the initial design's size).
    pub asked: usize,
    /// The modelled observations.
    pub observations: &'a [Observation],
    /// Points handed out and not yet told.
    pub pending: &'a [Vec<f64>],
    /// The stagnation guard fired (see [`super::stagnation`]): the first model-based point of
    /// this ask is a random jump.
    pub jump: bool,
}

impl<'a> AskContext<'a> {
    /// A context without a stagnation jump.
    pub fn new(asked: usize, observations: &'a [Observation], pending: &'a [Vec<f64>]) -> Self {
        Self {
            asked,
            observations,
            pending,
            jump: false,
        }
    }
}

/// A point proposed for evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Suggestion {
    pub x: Vec<f64>,
    pub origin: Origin,
}

/// An observed point singled out as the current best.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Incumbent {
    /// Index into the observations passed in.
    pub index: usize,
    pub x: Vec<f64>,
    /// For the observed incumbent: its target. For the unscented one: u(x) (paper eq. 8).
    pub value: f64,
}

/// Both incumbents: BO's best observed target and UBO's best unscented outcome.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Incumbents {
    pub observed: Option<Incumbent>,
    pub unscented: Option<Incumbent>,
}

/// The mixture's prediction at one point, on the raw target scale.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Prediction {
    pub mean: f64,
    pub std: f64,
    /// Expected improvement over the strategy's incumbent value.
    pub ei: f64,
    /// Unscented expected improvement (sigma-point average of EI).
    pub uei: f64,
}

/// The persistent part of the hyperparameter sampler: the chain's last state. Storage keeps it
/// so that a restarted server continues a study exactly where it stopped.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ChainState {
    /// Number of observations of the last complete fit.
    pub observations: usize,
    /// The particles of the last complete fit, each the log hyperparameters in sampler order
    /// (none before the first fit is complete).
    pub particles: Vec<Vec<f64>>,
    /// A fit that a stop (the server's time limit) left part-way: the next call on the same
    /// observations continues it; a call on other observations drops it and starts from the
    /// last complete fit, so that what a study suggests never depends on when a stop came.
    /// (A server that does not know this field sees the last complete fit, or none.)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub unfinished: Option<UnfinishedFit>,
    /// The chains' last burn-in (see [`advance_schedule`]; absent in states written before it
    /// was kept).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub burn_in: Option<BurnIn>,
    /// The slice sampler's bracket widths, fitted to the chains' spread at their last burn-in
    /// and used by every sweep until the next one (see [`SliceSettings::fitted`]; absent
    /// before the first burn-in that kept them: the default width).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slice_widths: Option<Vec<f64>>,
}

/// A fit stopped part-way (see [`ChainState::unfinished`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UnfinishedFit {
    /// Number of observations the fit is on.
    pub observations: usize,
    /// Each particle's chain as the stop left it (state, sweeps left, stream position).
    pub chains: Vec<Chain>,
    /// The complete fit's [`ChainState::burn_in`] (absent: the last complete fit's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub burn_in: Option<BurnIn>,
}

/// Where the chains were last burnt in, and how far they went since.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct BurnIn {
    /// Observations of the burn-in.
    pub at: usize,
    /// Sweeps each chain ran since.
    pub swept_since: usize,
}

impl BurnIn {
    /// A burn-in just run on `n` observations.
    pub fn on(n: usize) -> Self {
        Self {
            at: n,
            swept_since: 0,
        }
    }
}

/// The sweeps each chain of a complete fit on `fitted` observations owes a fit on `n > fitted`,
/// after the burn-in `last`, and the burn-in the fit leaves: every chain sweeps at least
/// `burn_in` times each time the observations double. `sweeps` per new observation, so that
/// observations told in a batch move the chains as far as the same observations told one at a
/// time, at most `max(burn_in, sweeps)`; and once the observations have doubled since the last
/// burn-in, whatever a burn-in's worth of sweeps still lacks, so that this fit is a burn-in.
/// One sweep per observation follows the posterior while the data grow slowly, not when they
/// jump (a burn-in on 5 observations, then 5 more: the mixture's standard deviation about 9
/// times the posterior's). The reference library burns in again at every relearn; this
/// schedule burns in about log2(n) times, each costing at most a burn-in on its observations,
/// and for observations told one at a time (`sweeps` 1) past about 2 `burn_in` the chains' own
/// sweeps suffice.
pub fn advance_schedule(
    fitted: usize,
    last: BurnIn,
    n: usize,
    burn_in: usize,
    sweeps: usize,
) -> (usize, BurnIn) {
    let per_observation = sweeps
        .saturating_mul(n.saturating_sub(fitted))
        .min(burn_in.max(sweeps));
    if n >= 2 * last.at.max(1) {
        let lacking = burn_in.saturating_sub(last.swept_since);
        (per_observation.max(lacking), BurnIn::on(n))
    } else {
        let swept_since = last.swept_since.saturating_add(per_observation);
        (
            per_observation,
            BurnIn {
                at: last.at,
                swept_since,
            },
        )
    }
}

impl ChainState {
    /// The chains' last burn-in; for a state written before it was kept, one on its last
    /// complete fit's observations.
    fn last_burn_in(&self) -> BurnIn {
        self.burn_in.unwrap_or(BurnIn::on(self.observations))
    }

    /// The chain sweeps an unfinished fit still owes (0 when there is none).
    pub fn sweeps_owed(&self) -> usize {
        self.unfinished
            .as_ref()
            .map_or(0, |u| u.chains.iter().map(|c| c.sweeps_left).sum())
    }

    /// The unfinished fit, if it is on `n` observations and has `particles` chains of `dims`
    /// inputs: the one a call on these observations takes up.
    fn unfinished_on(&self, n: usize, particles: usize, dims: usize) -> Option<&UnfinishedFit> {
        self.unfinished.as_ref().filter(|u| {
            u.observations == n
                && u.chains.len() == particles
                && u.chains.iter().all(|c| c.theta.len() == dims + 1)
        })
    }
}

/// Why an engine call failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EngineError {
    #[error("stored settings are invalid: {0}")]
    Settings(#[from] SettingsError),
    #[error("no hyperparameter sample gave a kernel matrix that could be factorised")]
    NoParticle,
    #[error("the engine broke its contract: {0}")]
    Contract(String),
    #[error("the engine panicked: {0}")]
    Panicked(String),
    /// The call was asked to stop (its time ran out, or the server is shutting down).
    #[error("the engine call was stopped before it finished")]
    Interrupted,
}

impl From<Interrupted> for EngineError {
    fn from(_: Interrupted) -> Self {
        EngineError::Interrupted
    }
}

/// Asked between the steps of a long engine call; once it answers true the call stops and
/// fails with [`EngineError::Interrupted`], keeping in the engine only work it completed: the
/// model once fitted, or a part-way fit's sweeps (see [`ChainState::unfinished`]).
pub type Stop = Arc<dyn Fn() -> bool + Send + Sync>;

/// Seed-stream tags, so that each use of randomness draws from its own stream.
const STREAM_DESIGN: u64 = 1;
const STREAM_CHAIN: u64 = 2;
const STREAM_MAXIMISER: u64 = 3;
const STREAM_RANDOM: u64 = 4;

/// The work, in multiply-adds of the forward substitutions (about n^2 / 2 per particle and
/// evaluation point at n rows), after which a batch of acquisition values asks the call's
/// [`Stop`] again: a fraction of a second, so that a deadline holds within about that even
/// where one batch is a Latin hypercube of 8,000 points in 16 dimensions at 1,000
/// observations (minutes of work in one piece). Ordinary batches take one piece.
const STOP_CHECK_WORK: usize = 1 << 30;

/// Observations whose unscented means are computed at a time while their bounds could reach
/// the best (see [`screened_argmax`]): in 3-D, 56 sigma points, about two of the GP's blocks
/// of [`LANES`] points.
const UNSCENTED_INCUMBENT_BATCH: usize = 8;

/// How many uniform draws a random point may take to land outside the separation of every
/// observed and pending point (each draw almost always does).
const RANDOM_DRAWS: usize = 64;

/// The engine of one study. It caches the fitted model between calls; everything it returns is a
/// deterministic function of its settings, the chain state it was restored with, and the
/// observations it is given.
pub struct Engine {
    dims: usize,
    settings: EngineSettings,
    chain: Option<ChainState>,
    design: Vec<Vec<f64>>,
    sigma: SigmaPoints,
    separation: Separation,
    maximiser: MaximiserSettings,
    fitted: Option<Fitted>,
    stop: Stop,
}

/// Outputs are standardised before modelling: y_std = (y - mean) / scale.
#[derive(Debug, Clone, Copy)]
struct Standardisation {
    mean: f64,
    scale: f64,
}

/// The model conditioned on one set of observations.
struct Fitted {
    key: u64,
    x: Mat<f64>,
    y: Vec<f64>,
    standardisation: Standardisation,
    noise_variance: f64,
    prior_mean: PriorMean,
    thetas: Vec<Vec<f64>>,
    mixture: Mixture,
    incumbents: Incumbents,
    /// The value EI improves on, standardised: the best observed y for BO, u(x_ubo) for UBO.
    improvement_target: f64,
}

fn observations_key(observations: &[Observation]) -> u64 {
    // FNV-1a over the bit patterns; only used to recognise an unchanged data set in memory.
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |v: u64| {
        h ^= v;
        h = h.wrapping_mul(0x0100_0000_01b3);
    };
    eat(observations.len() as u64);
    for o in observations {
        o.x.iter().for_each(|v| eat(v.to_bits()));
        eat(o.y.to_bits());
    }
    h
}

impl Engine {
    /// A new engine for a `dims`-dimensional study.
    pub fn new(dims: usize, settings: EngineSettings) -> Result<Self, SettingsError> {
        Self::restore(dims, settings, None)
    }

    /// An engine that continues a saved hyperparameter chain.
    pub fn restore(
        dims: usize,
        settings: EngineSettings,
        chain: Option<ChainState>,
    ) -> Result<Self, SettingsError> {
        validate(dims, &settings)?;
        let design = latin_hypercube(
            settings.initial_design,
            dims,
            &mut seeded_rng(&[settings.seed, STREAM_DESIGN]),
        );
        let sigma = SigmaPoints::new(&settings.input_noise, settings.sigma_point_k);
        let sigma = match settings.sigma_points {
            SigmaPointBounds::Unclipped => sigma,
            SigmaPointBounds::Clipped => sigma.clipped(),
        };
        let separation = Separation::new(&settings.input_noise, settings.min_separation);
        Ok(Self {
            dims,
            settings,
            chain,
            design,
            sigma,
            separation,
            maximiser: MaximiserSettings::default(),
            fitted: None,
            stop: Arc::new(|| false),
        })
    }

    /// Replaces the acquisition maximiser's effort (the default is the reference's).
    pub fn with_maximiser(mut self, maximiser: MaximiserSettings) -> Self {
        self.maximiser = maximiser;
        self
    }

    /// Sets what long calls ask between their steps (see [`Stop`]); by default they never stop.
    pub fn set_stop(&mut self, stop: Stop) {
        self.stop = stop;
    }

    pub fn dims(&self) -> usize {
        self.dims
    }

    pub fn settings(&self) -> &EngineSettings {
        &self.settings
    }

    /// The Latin hypercube initial design, in the order it is served.
    pub fn initial_design(&self) -> &[Vec<f64>] {
        &self.design
    }

    /// About the bytes the engine keeps between calls: its fitted model (one Cholesky factor
    /// per particle, so m n^2 / 2 numbers) and its inputs.
    pub fn heap_bytes(&self) -> usize {
        self.fitted.as_ref().map_or(0, |f| {
            f.mixture.heap_bytes() + (f.x.nrows() * f.x.ncols() + f.y.len()) * size_of::<f64>()
        })
    }

    /// The chain state to persist after a call that refitted the model, or that a stop failed
    /// part-way through a fit.
    pub fn chain_state(&self) -> Option<&ChainState> {
        self.chain.as_ref()
    }

    /// Proposes `count` points: initial-design points while `asked` is below the design's size,
    /// then the acquisition's maximiser (a random point instead when nothing is modelled yet,
    /// or for the first point after the stagnation guard fired). Pending points, and the
    /// earlier points of this batch, enter the model as fantasies at the mixture mean ("kriging
    /// believer"); no model-based or random point comes closer than the study's separation to
    /// them or to an observed point. A call that a stop fails keeps the work it completed (the
    /// chains' sweeps, the fitted model), so that the same call again continues it and gives
    /// the bits an unstopped call gives.
    pub fn suggest(
        &mut self,
        context: &AskContext<'_>,
        count: usize,
    ) -> Result<Vec<Suggestion>, EngineError> {
        self.keeping_completed_work(|engine| engine.suggest_batch(context, count))
    }

    /// Runs `call`; when it fails once its fit was complete, the fit is kept as the unfinished
    /// one on its observations (nothing left to sweep), and the last complete fit is the one
    /// from before the call, as when a stop comes during the fit. The next call on the same
    /// observations takes the fit up again; one on more observations starts from the same
    /// fit whenever the stop came.
    fn keeping_completed_work<R>(
        &mut self,
        call: impl FnOnce(&mut Self) -> Result<R, EngineError>,
    ) -> Result<R, EngineError> {
        let before = self.chain.clone();
        let result = call(self);
        if result.is_ok() {
            return result;
        }
        let Some(fit) = self
            .chain
            .take_if(|c| c.unfinished.is_none() && Some(&*c) != before.as_ref())
        else {
            return result;
        };
        self.chain = Some(ChainState {
            unfinished: Some(UnfinishedFit {
                observations: fit.observations,
                chains: fit
                    .particles
                    .into_iter()
                    .map(|theta| Chain::new(theta, 0))
                    .collect(),
                burn_in: fit.burn_in,
            }),
            ..before.unwrap_or_default()
        });
        result
    }

    fn suggest_batch(
        &mut self,
        context: &AskContext<'_>,
        count: usize,
    ) -> Result<Vec<Suggestion>, EngineError> {
        let AskContext {
            asked,
            observations,
            pending,
            mut jump,
        } = *context;
        let mut chosen: Vec<Vec<f64>> = pending.to_vec();
        let mut out = Vec::with_capacity(count);
        for index in asked..asked + count {
            let suggestion = if let Some(x) = self.design.get(index) {
                Suggestion {
                    x: x.clone(),
                    origin: Origin::InitialDesign { index },
                }
            } else if observations.is_empty() || jump {
                jump = false;
                Suggestion {
                    x: self.random_point(index, observations, &chosen),
                    origin: Origin::Random,
                }
            } else {
                Suggestion {
                    x: self.maximise_acquisition(index, observations, &chosen)?,
                    origin: Origin::Acquisition,
                }
            };
            chosen.push(suggestion.x.clone());
            out.push(suggestion);
        }
        Ok(out)
    }

    /// The points a suggestion must keep its separation from: `chosen` (pending and earlier in
    /// the batch) and, unless the study allows replicates, the observed points.
    fn kept_off<'a>(
        &self,
        observations: &'a [Observation],
        chosen: &'a [Vec<f64>],
    ) -> Vec<&'a [f64]> {
        let observed = observations
            .iter()
            .filter(|_| self.separation.keeps_off_observed())
            .map(|o| o.x.as_slice());
        chosen.iter().map(Vec::as_slice).chain(observed).collect()
    }

    /// A uniform random point, redrawn (up to [`RANDOM_DRAWS`] times) while it falls inside the
    /// separation of an observed or chosen point.
    fn random_point(
        &self,
        index: usize,
        observations: &[Observation],
        chosen: &[Vec<f64>],
    ) -> Vec<f64> {
        let kept_off = self.kept_off(observations, chosen);
        let mut rng = seeded_rng(&[self.settings.seed, STREAM_RANDOM, index as u64]);
        let mut x: Vec<f64> = Vec::new();
        for _ in 0..RANDOM_DRAWS {
            x = (0..self.dims).map(|_| rng.random::<f64>()).collect();
            if !kept_off.iter().any(|p| self.separation.too_close(p, &x)) {
                break;
            }
        }
        x
    }

    /// Both incumbents for these observations (none when there are none). A call that a stop
    /// fails keeps its completed work as [`Self::suggest`] does.
    pub fn incumbents(&mut self, observations: &[Observation]) -> Result<Incumbents, EngineError> {
        if observations.is_empty() {
            return Ok(Incumbents::default());
        }
        self.keeping_completed_work(|engine| {
            engine
                .fit(observations)
                .map(|fitted| fitted.incumbents.clone())
        })
    }

    /// The mixture's mean, standard deviation, EI and UEI at `points` (raw target scale), the
    /// stop asked between batches of points. Without observations there is no model and the
    /// result is empty. A call that a stop fails keeps its completed work as
    /// [`Self::suggest`] does.
    pub fn predict(
        &mut self,
        observations: &[Observation],
        points: &[Vec<f64>],
    ) -> Result<Vec<Prediction>, EngineError> {
        if observations.is_empty() || points.is_empty() {
            return Ok(Vec::new());
        }
        self.keeping_completed_work(|engine| engine.predict_fitted(observations, points))
    }

    fn predict_fitted(
        &mut self,
        observations: &[Observation],
        points: &[Vec<f64>],
    ) -> Result<Vec<Prediction>, EngineError> {
        let (sigma, stop) = (self.sigma.clone(), self.stop.clone());
        let fitted = self.fit(observations)?;
        let pts = to_matrix(points, fitted.x.ncols());
        let Standardisation { mean, scale } = fitted.standardisation;
        let target = fitted.improvement_target;
        let mixture = &fitted.mixture;
        // The variance, EI and UEI: a forward substitution (n^2 / 2) per particle and point,
        // for the point and each of its sigma points.
        let n = fitted.x.nrows();
        let work = (sigma.len() + 2) * mixture.particles().len() * n * n / 2;
        in_batches(pts.as_ref(), work, &stop, |rows| {
            let (mu, var) = mixture.predict(rows);
            let ei = mixture.expected_improvement(rows, target);
            let uei = mixture.unscented_expected_improvement(rows, &sigma, target);
            (0..rows.nrows())
                .map(|j| Prediction {
                    mean: mean + scale * mu[j],
                    std: scale * var[j].sqrt(),
                    ei: scale * ei[j],
                    uei: scale * uei[j],
                })
                .collect()
        })
    }

    /// The maximiser of the strategy's acquisition, given fantasies at `chosen`, outside the
    /// separation of `chosen` and of the observed points. When the separation leaves no
    /// candidate of the global stage (a box saturated with trials), the candidate farthest from
    /// all of them.
    fn maximise_acquisition(
        &mut self,
        index: usize,
        observations: &[Observation],
        chosen: &[Vec<f64>],
    ) -> Result<Vec<f64>, EngineError> {
        let dims = self.dims;
        let strategy = self.settings.strategy;
        let seed = self.settings.seed;
        let sigma = self.sigma.clone();
        let separation = self.separation.clone();
        let maximiser = self.maximiser;
        let kept_off: Vec<Vec<f64>> = self
            .kept_off(observations, chosen)
            .into_iter()
            .map(<[f64]>::to_vec)
            .collect();
        let call_stop = self.stop.clone();
        // Whether one of the maximiser's checks found the call stopped: every value asked for
        // from then on is minus infinity, so the point found would depend on when the stop came.
        let stopped = Cell::new(false);
        let stop = || {
            let now = call_stop();
            stopped.set(stopped.get() || now);
            now
        };
        let fitted = self.fit(observations)?;
        let target = fitted.improvement_target;
        let fantasised;
        let mixture = if chosen.is_empty() {
            &fitted.mixture
        } else {
            let _stage = stage_span!(stage::FANTASIES);
            fantasised = fitted.with_fantasies(chosen)?;
            &fantasised
        };
        let excluded = |x: &[f64]| kept_off.iter().any(|p| separation.too_close(p, x));
        let evaluations_per_point = match strategy {
            Strategy::Bo => 1,
            Strategy::Ubo => sigma.len(),
        };
        let rows = observations.len() + chosen.len();
        let work_per_point = evaluations_per_point * mixture.particles().len() * rows * rows / 2;
        let chunk = points_per_stop_check(work_per_point);
        // Excluded points are worth nothing, and so is every point once stopped (the local
        // search then ends in a few cheap rounds). Only the other points are computed, in
        // chunks between which `stop` is asked again: a point's value does not depend on the
        // batch it comes in.
        let mut acquisition = |batch: &[Vec<f64>]| -> Vec<f64> {
            let mut values = vec![f64::NEG_INFINITY; batch.len()];
            let open: Vec<usize> = (0..batch.len()).filter(|&i| !excluded(&batch[i])).collect();
            for part in open.chunks(chunk) {
                if stop() {
                    break;
                }
                let pts = Mat::from_fn(part.len(), dims, |r, k| batch[part[r]][k]);
                let computed = match strategy {
                    Strategy::Bo => mixture.expected_improvement(pts.as_ref(), target),
                    Strategy::Ubo => {
                        mixture.unscented_expected_improvement(pts.as_ref(), &sigma, target)
                    }
                };
                for (&i, v) in part.iter().zip(computed) {
                    values[i] = v;
                }
            }
            values
        };
        let mut rng = seeded_rng(&[
            seed,
            STREAM_MAXIMISER,
            index as u64,
            observations.len() as u64,
        ]);

        // Global stage: for UEI, first the sigma-point lattice (shared EI evaluations, screened
        // by bounds), topped up with Latin hypercube points to the full budget; then the
        // incumbents.
        let global = stage_span!(stage::GLOBAL);
        let budget = maximiser.global_per_dim * dims;
        let screened = mixture.upper_bounds_hold();
        let mut lattice = match strategy {
            Strategy::Ubo if screened => {
                ScreenedLattice::new(mixture, &sigma, target, budget * sigma.len(), &mut rng)
            }
            Strategy::Ubo | Strategy::Bo => None,
        };
        let mut stage = lattice
            .as_ref()
            .map_or_else(|| GlobalStage::new(dims), ScreenedLattice::stage);
        let top_up = budget.saturating_sub(stage.len());
        let more = latin_hypercube(top_up, dims, &mut rng);
        match strategy {
            Strategy::Bo if screened => {
                stage.extend_with_bounds(more, &mut |batch: &[Vec<f64>]| {
                    mixture.expected_improvement_bound(to_matrix(batch, dims).as_ref(), target)
                })
            }
            Strategy::Ubo | Strategy::Bo => stage.extend(more, &mut acquisition),
        }
        let incumbents: Vec<Vec<f64>> = [&fitted.incumbents.observed, &fitted.incumbents.unscented]
            .into_iter()
            .flatten()
            .map(|inc| inc.x.clone())
            .collect();
        stage.extend(incumbents, &mut acquisition);
        drop(global);
        let settle = stage_span!(stage::SETTLE);
        // Only the lattice's nodes (UEI) or the Latin hypercube's points (EI) hold bounds.
        stage.settle(
            maximiser.local_starts,
            &excluded,
            |stage, indices| match lattice.as_mut() {
                _ if stop() => vec![f64::NEG_INFINITY; indices.len()],
                Some(lattice) => lattice.exact(indices),
                None => acquisition(
                    &indices
                        .iter()
                        .map(|&i| stage.point(i).to_vec())
                        .collect::<Vec<_>>(),
                ),
            },
        );
        drop(settle);
        let _local = stage_span!(stage::LOCAL);
        let refined = refine(&mut acquisition, &stage, dims, &maximiser, &excluded);
        // A maximiser cut short fails the call, as a stop during the fit does; one that finished
        // before the stop came keeps its point.
        if stopped.get() {
            return Err(EngineError::Interrupted);
        }
        Ok(match refined {
            Some((x, _)) => x,
            None => stage.farthest_from(&kept_off, |a, b| separation.scaled_distance(a, b)),
        })
    }

    /// The model for `observations`, refitted only when they changed.
    fn fit(&mut self, observations: &[Observation]) -> Result<&Fitted, EngineError> {
        let key = observations_key(observations);
        let fitted = match self.fitted.take() {
            Some(f) if f.key == key => f,
            _ => self.condition(key, observations)?,
        };
        Ok(self.fitted.insert(fitted))
    }

    fn condition(&mut self, key: u64, observations: &[Observation]) -> Result<Fitted, EngineError> {
        let n = observations.len();
        let x = Mat::from_fn(n, self.dims, |i, k| observations[i].x[k]);
        let raw: Vec<f64> = observations.iter().map(|o| o.y).collect();
        let standardisation = standardise(&raw);
        let y: Vec<f64> = raw
            .iter()
            .map(|v| (v - standardisation.mean) / standardisation.scale)
            .collect();
        let noise_variance = (self.settings.observation_noise / standardisation.scale).powi(2);
        let prior_mean = PriorMean::bowl(self.settings.prior_mean_depth);
        let residuals = prior_mean.residuals(x.as_ref(), &y);
        let diffs = PairwiseDifferences::new(x.as_ref());
        let posterior = Posterior {
            diffs: &diffs,
            y: &residuals,
            noise_variance,
            prior: Prior::default(),
        };
        let conditioned = Conditioned {
            diffs: &diffs,
            x: x.as_ref(),
            y: &y,
            noise_variance,
            prior_mean,
        };
        let (thetas, mixture) = {
            let _stage = stage_span!(stage::HYPERPARAMETERS);
            self.hyperparameters(&posterior, &conditioned)?
        };

        let observed_best = argmax(&raw);
        let (unscented_best, unscented_value) = {
            let _stage = stage_span!(stage::INCUMBENTS);
            // A mean costs a kernel row (n d) per particle and sigma point; its bound about
            // half of that. Exact means only at the observations whose bounds reach the best.
            let work = self.sigma.len() * mixture.particles().len() * n * self.dims;
            let exact = |rows: &[usize]| {
                if (self.stop)() {
                    return Err(EngineError::Interrupted);
                }
                let points = Mat::from_fn(rows.len(), self.dims, |r, k| x[(rows[r], k)]);
                in_batches(points.as_ref(), work, &self.stop, |block| {
                    mixture.unscented_mean(block, &self.sigma)
                })
            };
            let bounds = if mixture.upper_bounds_hold() {
                in_batches(x.as_ref(), work / 2, &self.stop, |rows| {
                    mixture.unscented_mean_bound(rows, &self.sigma)
                })?
            } else {
                // Every bound infinite: every value is computed, in batches.
                vec![f64::INFINITY; n]
            };
            screened_argmax(&bounds, UNSCENTED_INCUMBENT_BATCH, exact)?
                .expect("at least one observation")
        };
        let incumbents = Incumbents {
            observed: Some(Incumbent {
                index: observed_best,
                x: observations[observed_best].x.clone(),
                value: raw[observed_best],
            }),
            unscented: Some(Incumbent {
                index: unscented_best,
                x: observations[unscented_best].x.clone(),
                value: standardisation.mean + standardisation.scale * unscented_value,
            }),
        };
        let improvement_target = match self.settings.strategy {
            Strategy::Bo => y[observed_best],
            Strategy::Ubo => unscented_value,
        };
        Ok(Fitted {
            key,
            x,
            y,
            standardisation,
            noise_variance,
            prior_mean,
            thetas,
            mixture,
            incumbents,
            improvement_target,
        })
    }

    /// The hyperparameter particles for the data of `posterior`, advancing the saved chain
    /// when the data grew since it was last advanced (or finishing a fit a stop left
    /// unfinished), and the mixture of their GPs. An advanced chain's GP is fitted in the
    /// chain's own task (where a chain that swept in this call has its last factorisation at
    /// hand, see [`advance_chains`]); the others, in parallel afterwards. A stop during the
    /// sweeps keeps those done beside the last complete fit (see [`ChainState::unfinished`])
    /// and fails the call.
    fn hyperparameters(
        &mut self,
        posterior: &Posterior<'_>,
        conditioned: &Conditioned<'_>,
    ) -> Result<(Vec<Vec<f64>>, Mixture), EngineError> {
        let n = conditioned.y.len();
        let stop = self.stop.clone();
        let seed = mix_seed(&[self.settings.seed, STREAM_CHAIN, n as u64]);
        let start = posterior.prior.centre(self.dims);
        let usable = |c: &ChainState, m: usize| {
            c.particles.len() == m && c.particles.iter().all(|t| t.len() == self.dims + 1)
        };
        let (thetas, advanced) = match &self.settings.hyperparameters {
            Hyperparameters::Fixed {
                length_scales,
                signal_variance,
            } => {
                let mut t: Vec<f64> = length_scales.iter().map(|l| l.ln()).collect();
                t.push(signal_variance.ln());
                let thetas = vec![t];
                let mixture = conditioned.mixture_of(&thetas)?;
                return Ok((thetas, mixture));
            }
            Hyperparameters::Mcmc {
                particles,
                burn_in,
                sweeps,
            } => {
                let saved = self.chain.as_ref().filter(|c| usable(c, *particles));
                // The widths every sweep of this fit uses, whether it runs now or resumes after
                // a stop: the last complete fit's.
                let slice_widths = saved
                    .and_then(|c| c.slice_widths.clone())
                    .filter(|w| w.len() == self.dims + 1);
                let slice = slice_widths.clone().map_or_else(
                    || SliceSettings::uniform(self.dims + 1),
                    SliceSettings::with_widths,
                );
                // The chains this fit runs, and the burn-in it leaves: an unfinished fit on
                // these observations continued; otherwise the last complete fit advanced as
                // `advance_schedule` says (not at all when it is on these observations), or,
                // before the first, `burn_in` sweeps from the prior's centre.
                let resumed = self
                    .chain
                    .as_ref()
                    .and_then(|c| c.unfinished_on(n, *particles, self.dims))
                    .map(|u| {
                        let last = saved.map(ChainState::last_burn_in);
                        (u.chains.clone(), u.burn_in.or(last))
                    });
                let chains = resumed.or_else(|| match saved {
                    Some(c) if c.observations == n => None,
                    Some(c) => {
                        let (owed, after) = advance_schedule(
                            c.observations,
                            c.last_burn_in(),
                            n,
                            *burn_in,
                            *sweeps,
                        );
                        let chains = c
                            .particles
                            .iter()
                            .map(|theta| Chain::new(theta.clone(), owed))
                            .collect();
                        Some((chains, Some(after)))
                    }
                    None => {
                        let chains = vec![Chain::new(start, *burn_in); *particles];
                        Some((chains, Some(BurnIn::on(n))))
                    }
                });
                if let Some((mut chains, burnt_in)) = chains {
                    let owed: usize = chains.iter().map(|c| c.sweeps_left).sum();
                    let advanced =
                        advance_chains(posterior, &mut chains, &slice, seed, &*stop, |theta| {
                            conditioned.fit(theta)
                        });
                    match advanced {
                        Ok(fitted) => {
                            let thetas: Vec<Vec<f64>> =
                                chains.into_iter().map(|c| c.theta).collect();
                            // A burn-in fits the widths the sweeps until the next one use.
                            let slice_widths = if burnt_in == Some(BurnIn::on(n)) {
                                let (lo, hi) = posterior.bounds(self.dims);
                                Some(SliceSettings::fitted(&thetas, &lo, &hi).widths)
                            } else {
                                slice_widths
                            };
                            self.chain = Some(ChainState {
                                observations: n,
                                particles: thetas.clone(),
                                unfinished: None,
                                burn_in: burnt_in,
                                slice_widths,
                            });
                            (thetas, Some(fitted))
                        }
                        // The sweeps done, if any, are kept beside the last complete fit; the
                        // call fails.
                        Err(stopped) => {
                            if owed > chains.iter().map(|c| c.sweeps_left).sum() {
                                let last = self.chain.take();
                                self.chain = Some(ChainState {
                                    unfinished: Some(UnfinishedFit {
                                        observations: n,
                                        chains,
                                        burn_in: burnt_in,
                                    }),
                                    ..last.unwrap_or_default()
                                });
                            }
                            return Err(stopped.into());
                        }
                    }
                } else {
                    let thetas = saved.map(|c| c.particles.clone()).unwrap_or_default();
                    (thetas, None)
                }
            }
            Hyperparameters::Map => {
                let set_aside = self
                    .chain
                    .as_ref()
                    .and_then(|c| c.unfinished_on(n, 1, self.dims))
                    .map(|u| u.chains[0].theta.clone());
                let thetas = match &self.chain {
                    _ if set_aside.is_some() => set_aside.into_iter().collect(),
                    Some(c) if usable(c, 1) && c.observations == n => c.particles.clone(),
                    other => {
                        let (from, search) = other
                            .as_ref()
                            .filter(|c| usable(c, 1))
                            .map_or((start, MapSearch::COLD), |c| {
                                (c.particles[0].clone(), MapSearch::WARM)
                            });
                        vec![maximum_a_posteriori(
                            posterior, &from, search, seed, &*stop,
                        )?]
                    }
                };
                self.chain = Some(ChainState {
                    observations: n,
                    particles: thetas.clone(),
                    unfinished: None,
                    burn_in: None,
                    slice_widths: None,
                });
                (thetas, None)
            }
        };
        let mixture = match advanced {
            Some(particles) => Conditioned::mixture(particles)?,
            None => conditioned.mixture_of(&thetas)?,
        };
        Ok((thetas, mixture))
    }
}

impl Fitted {
    /// The mixture conditioned also on `pending` points, each observed at the mixture mean.
    fn with_fantasies(&self, pending: &[Vec<f64>]) -> Result<Mixture, EngineError> {
        let d = self.x.ncols();
        let p = to_matrix(pending, d);
        let believed = self.mixture.mean(p.as_ref());
        let n = self.x.nrows();
        let x = Mat::from_fn(n + pending.len(), d, |i, k| {
            if i < n { self.x[(i, k)] } else { p[(i - n, k)] }
        });
        let y: Vec<f64> = self.y.iter().copied().chain(believed).collect();
        let conditioned = Conditioned {
            diffs: &PairwiseDifferences::new(x.as_ref()),
            x: x.as_ref(),
            y: &y,
            noise_variance: self.noise_variance,
            prior_mean: self.prior_mean,
        };
        conditioned.mixture_of(&self.thetas)
    }
}

/// A data set as every particle's GP sees it (standardised outputs, their pairwise
/// differences, the noise and the prior mean).
struct Conditioned<'a> {
    diffs: &'a PairwiseDifferences,
    x: MatRef<'a, f64>,
    y: &'a [f64],
    noise_variance: f64,
    prior_mean: PriorMean,
}

impl Conditioned<'_> {
    /// The GP of the hyperparameter sample `theta`; none where its Gram matrix cannot be
    /// factorised.
    fn fit(&self, theta: &[f64]) -> Option<GaussianProcess> {
        GaussianProcess::fit_with(
            self.diffs,
            self.x,
            self.y,
            kernel_of(theta),
            self.noise_variance,
            self.prior_mean,
        )
        .ok()
    }

    /// The mixture of the GPs `fit` gave, one per sample; a sample without one is left out.
    fn mixture(particles: Vec<Option<GaussianProcess>>) -> Result<Mixture, EngineError> {
        Mixture::new(particles.into_iter().flatten().collect()).ok_or(EngineError::NoParticle)
    }

    /// The mixture of one GP per hyperparameter sample in `thetas`, fitted in parallel.
    fn mixture_of(&self, thetas: &[Vec<f64>]) -> Result<Mixture, EngineError> {
        Self::mixture(thetas.par_iter().map(|t| self.fit(t)).collect())
    }
}

/// How many points of `work_per_point` make about [`STOP_CHECK_WORK`] (at least one).
fn points_per_stop_check(work_per_point: usize) -> usize {
    (STOP_CHECK_WORK / work_per_point.max(1)).max(1)
}

/// `predict` over the rows of `points` in batches of about [`STOP_CHECK_WORK`] (given the
/// work of one point in its units), failing with [`EngineError::Interrupted`] when `stop`
/// answers true before a batch after the first: a long prediction (the incumbents' unscented
/// means at many observations, a predict request of many points) stops within about one
/// batch. A point's prediction does not depend on the rows predicted with it (see
/// `GaussianProcess::predict_blocks`), so batches keep the bits of one call.
fn in_batches<T>(
    points: MatRef<'_, f64>,
    work_per_point: usize,
    stop: &Stop,
    mut predict: impl FnMut(MatRef<'_, f64>) -> Vec<T>,
) -> Result<Vec<T>, EngineError> {
    let n = points.nrows();
    // Whole blocks of the GP's vectorised predictions (a short block costs a full one).
    let batch = points_per_stop_check(work_per_point);
    let batch = if batch >= LANES {
        batch / LANES * LANES
    } else {
        batch
    };
    let mut out = Vec::with_capacity(n);
    for start in (0..n).step_by(batch) {
        if start > 0 && stop() {
            return Err(EngineError::Interrupted);
        }
        out.extend(predict(points.subrows(start, batch.min(n - start))));
    }
    Ok(out)
}

/// Mean and standard deviation of the outputs. A data set whose spread is within the rounding
/// of its own values (64 ulps of its largest |y|), or not a normal float, is constant and keeps
/// scale 1. The floor is relative, so that qualities told in any unit are standardised alike
/// (an absolute floor of 1e-12 made qualities of size 1e-13 a constant). The observation noise
/// is the study's own setting, in the qualities' units: it must follow them.
fn standardise(y: &[f64]) -> Standardisation {
    let n = y.len() as f64;
    let mean = y.iter().sum::<f64>() / n;
    let spread = (y.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
    let size = y.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    let scale = if spread.is_normal() && spread > 64.0 * f64::EPSILON * size {
        spread
    } else {
        1.0
    };
    Standardisation { mean, scale }
}

/// Index of the largest value (the first of equals).
fn argmax(values: &[f64]) -> usize {
    values
        .iter()
        .enumerate()
        .fold(0, |best, (i, v)| if *v > values[best] { i } else { best })
}

#[cfg(test)]
mod tests {
    use super::{BurnIn, advance_schedule, standardise};

    #[test]
    fn chains_sweep_per_new_observation_and_a_burn_in_each_time_the_data_double() {
        let at = |at, swept_since| BurnIn { at, swept_since };
        // (fitted, last burn-in, n, burn_in, sweeps) -> (sweeps owed, the burn-in after)
        let one = advance_schedule(40, at(30, 10), 41, 100, 1);
        assert_eq!(one, (1, at(30, 11)));
        let batch = advance_schedule(40, at(30, 10), 44, 100, 1);
        assert_eq!(batch, (4, at(30, 14)), "a batch of four: four sweeps");
        assert_eq!(
            advance_schedule(40, at(30, 0), 44, 100, 3),
            (12, at(30, 12))
        );
        let capped = advance_schedule(50, at(30, 0), 59, 5, 1);
        assert_eq!(capped, (5, at(30, 5)), "at most max(burn_in, sweeps)");
        assert_eq!(advance_schedule(50, at(30, 0), 59, 5, 8), (8, at(30, 8)));
        // Doubled since the last burn-in: what a burn-in's worth still lacks.
        assert_eq!(advance_schedule(5, at(5, 0), 10, 100, 1), (100, at(10, 0)));
        let told_one_by_one = advance_schedule(63, at(32, 31), 64, 100, 1);
        assert_eq!(told_one_by_one, (69, at(64, 0)));
        let enough = advance_schedule(255, at(128, 127), 256, 100, 1);
        assert_eq!(enough, (1, at(256, 0)), "the chains swept enough");
        assert_eq!(advance_schedule(1, at(1, 0), 2, 100, 1), (100, at(2, 0)));
        // Never fewer sweeps at a doubling than the observations alone give.
        assert_eq!(advance_schedule(50, at(30, 0), 60, 5, 8), (8, at(60, 0)));
        assert_eq!(advance_schedule(50, at(30, 0), 60, 0, 1), (1, at(60, 0)));
        // `sweeps: 0`: the chains move only when they burn in.
        assert_eq!(advance_schedule(6, at(5, 0), 9, 100, 0), (0, at(5, 0)));
        assert_eq!(advance_schedule(9, at(5, 0), 10, 100, 0), (100, at(10, 0)));
    }

    #[test]
    fn outputs_are_scaled_alike_in_any_unit() {
        let y = [0.3, -1.2, 0.05, 2.5, 0.0];
        let unit = standardise(&y);
        for factor in [1e-13, 1e-100, 1e13] {
            let scaled: Vec<f64> = y.iter().map(|v| v * factor).collect();
            let s = standardise(&scaled);
            assert!(
                (s.scale / (unit.scale * factor) - 1.0).abs() < 1e-12,
                "factor {factor}: scale {} against {}",
                s.scale,
                unit.scale * factor
            );
        }
        // y around 1e15 that differ by hundreds: a spread, not rounding.
        let large: Vec<f64> = y.iter().map(|v| 1e15 + 100.0 * v).collect();
        assert!((standardise(&large).scale / (100.0 * unit.scale) - 1.0).abs() < 1e-6);
    }

    #[test]
    fn constant_outputs_keep_scale_one() {
        for y in [
            vec![0.1; 7],
            vec![0.0; 3],
            vec![1e-323, 1e-323, 5e-324],
            vec![-4e9; 5],
        ] {
            assert_eq!(standardise(&y).scale, 1.0, "{y:?}");
        }
    }
}
