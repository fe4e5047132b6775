//! The engine pool: the in-memory engines, one per study, each behind its own async mutex. The
//! engine calls of one study run one at a time (so asks are serialised), other studies proceed
//! in parallel; the least recently used idle engines are dropped beyond a capacity.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crate::storage::{Db, StudyLock, StudyRecord};
use crate::study::engine::{ChainState, EngineError};
use crate::study::{Engine, Id};

use super::error::AppError;
use super::observations::{ObservationLog, StudyData};

/// The engine of one study and its observation log; built from the database (settings, saved
/// chain, trials) on first use, and dropped again if an engine call fails, so that the next
/// call starts from stored state.
///
/// Several servers may share the database (PostgreSQL): every use reads the study's row, and
/// when its version moved since the last look, the slot catches up: an engine whose chain is
/// not the stored one (another server fitted since) is dropped and rebuilt from the stored
/// chain, and the log is brought up to date. Engine calls of a study run under its
/// [`crate::storage::StudyLock`], so nobody changes the chain during one.
#[derive(Default)]
pub struct EngineSlot {
    /// The study as last read.
    study: Option<Arc<StudyRecord>>,
    engine: Option<Engine>,
    log: ObservationLog,
    /// The study version the log was last brought up to.
    logged: Option<i64>,
    /// Set when the study is deleted, for callers that were waiting for the slot.
    deleted: bool,
}

/// What bounds an engine call: a time limit, the server's shutdown, and how many calls run at
/// once.
#[derive(Debug, Clone)]
pub struct EngineLimits {
    pub timeout: Duration,
    /// Set when the server shuts down: every running call stops at its next step.
    pub shutdown: Arc<AtomicBool>,
    /// The server's engine calls: at most [`MAX_RUNNING_ENGINE_CALLS`] run at once.
    pub calls: Arc<EngineCalls>,
}

/// The permits of the engine calls that run at once, and how many calls wait for one.
#[derive(Debug)]
pub struct EngineCalls {
    permits: Arc<tokio::sync::Semaphore>,
    waiting: AtomicUsize,
}

impl Default for EngineCalls {
    fn default() -> Self {
        Self {
            permits: Arc::new(tokio::sync::Semaphore::new(MAX_RUNNING_ENGINE_CALLS)),
            waiting: AtomicUsize::new(0),
        }
    }
}

impl EngineCalls {
    /// A permit to run one call, waited for until `by`; none when `by` came first.
    async fn permit(&self, by: Instant) -> Option<tokio::sync::OwnedSemaphorePermit> {
        // Counted as waiting until the wait ends, however it ends (a request dropped while it
        // waits, too).
        struct Waiting<'a>(&'a AtomicUsize);
        impl Drop for Waiting<'_> {
            fn drop(&mut self) {
                self.0.fetch_sub(1, Ordering::Relaxed);
            }
        }
        self.waiting.fetch_add(1, Ordering::Relaxed);
        let _waiting = Waiting(&self.waiting);
        let permit = tokio::time::timeout_at(by.into(), self.permits.clone().acquire_owned()).await;
        Some(
            permit
                .ok()?
                .expect("the engine calls' semaphore is never closed"),
        )
    }

    /// The calls running now.
    pub fn running(&self) -> usize {
        MAX_RUNNING_ENGINE_CALLS - self.permits.available_permits()
    }

    /// The calls waiting for a permit now.
    pub fn waiting(&self) -> usize {
        self.waiting.load(Ordering::Relaxed)
    }
}

/// Engine calls one server runs at once, over all studies; more wait for a permit, within their
/// request's time. Each call already uses every core (its chains and candidates in parallel),
/// so more at once would not finish sooner, but each holds its study's model in memory (up to
/// a few hundred megabytes for 1000 observations and 64 particles): unbounded, concurrent
/// calls on many studies could exhaust the machine's memory.
pub const MAX_RUNNING_ENGINE_CALLS: usize = 8;

/// The least time an engine call is started with when its request's own limit leaves less:
/// below it the call answers 503 at once rather than start and stop.
pub const MIN_ENGINE_TIME: Duration = Duration::from_millis(100);

/// The default time limit of one engine call.
pub const DEFAULT_ENGINE_TIMEOUT: Duration = Duration::from_secs(120);

impl Default for EngineLimits {
    fn default() -> Self {
        Self {
            timeout: DEFAULT_ENGINE_TIMEOUT,
            shutdown: Arc::default(),
            calls: Arc::default(),
        }
    }
}

/// The result of one engine call.
pub struct EngineRun<R> {
    pub value: R,
    /// The chain state after the call, when the call refitted the model: to be persisted.
    pub refit: Option<ChainState>,
    pub elapsed: Duration,
}

impl EngineSlot {
    /// Drops the engine and the observation log, so that the next call rebuilds them from the
    /// database.
    pub fn reset(&mut self) {
        self.study = None;
        self.engine = None;
        self.log = ObservationLog::default();
        self.logged = None;
    }

    /// About the bytes the slot's engine keeps (see [`Engine::heap_bytes`]).
    pub fn heap_bytes(&self) -> usize {
        self.engine.as_ref().map_or(0, Engine::heap_bytes)
    }

    /// Marks the study deleted: later calls through this slot find no study.
    pub fn mark_deleted(&mut self) {
        self.reset();
        self.deleted = true;
    }

    /// The study as stored now. When its version moved since the last look (a write here or on
    /// another server), an engine whose chain is not the stored one is dropped, so that the
    /// next call restores it from the stored chain; a study deleted elsewhere is gone here too
    /// (the slot emptied, not marked deleted: a study asked for before it was created is found
    /// once it is).
    pub async fn study(&mut self, db: &Db, id: Id) -> Result<Arc<StudyRecord>, AppError> {
        if self.deleted {
            return Err(AppError::StudyNotFound(id));
        }
        let Some(stored) = db.study(id).await? else {
            self.reset();
            return Err(AppError::StudyNotFound(id));
        };
        if let Some(study) = &self.study
            && study.version == stored.version
        {
            return Ok(study.clone());
        }
        if let Some(engine) = &self.engine
            && engine.chain_state() != stored.chain.as_ref()
        {
            tracing::debug!(
                study = id,
                "the stored chain moved on: engine rebuilt from it"
            );
            self.engine = None;
        }
        let study = Arc::new(stored);
        self.study = Some(study.clone());
        Ok(study)
    }

    /// The study's observation log, brought up to date from the database when `study` (as
    /// [`Self::study`] read it) has another version than the log has seen.
    pub async fn log(&mut self, db: &Db, study: &StudyRecord) -> Result<&ObservationLog, AppError> {
        if self.logged != Some(study.version) {
            if let Err(e) = self.log.refresh(db, study).await {
                self.reset();
                return Err(e.into());
            }
            self.logged = Some(study.version);
        }
        Ok(&self.log)
    }

    /// [`Self::log`]'s data, ready for the engine.
    pub async fn data(&mut self, db: &Db, study: &StudyRecord) -> Result<StudyData, AppError> {
        Ok(self.log(db, study).await?.data(&study.settings))
    }

    /// Runs `call` on the study's engine on the blocking thread pool, stopped once it runs past
    /// `limits.timeout` or `answer_by` (the request's own limit: a call that waited behind the
    /// study's others gets what is left of it), the server shuts down or the request is
    /// dropped, and hands `lock` back
    /// for storing the result. A failed call drops the engine, so that the next call rebuilds
    /// it from stored state; one that a time limit or a shutdown stopped first stores the chain
    /// state it advanced (releasing `lock`), so that the next call continues the fit instead of
    /// starting it again (see [`crate::study::engine::ChainState::unfinished`]). A dropped
    /// request's progress is lost.
    pub async fn run<R: Send + 'static>(
        &mut self,
        db: &Db,
        lock: StudyLock,
        study: &StudyRecord,
        limits: &EngineLimits,
        answer_by: Instant,
        call: impl FnOnce(&mut Engine) -> Result<R, EngineError> + Send + 'static,
    ) -> Result<(EngineRun<R>, StudyLock), AppError> {
        let waited_too_long = || AppError::EngineTimeout {
            study_id: study.id,
            allowed: std::time::Duration::ZERO,
            by_request: true,
            kept: None,
        };
        let permit = limits
            .calls
            .permit(answer_by)
            .await
            .ok_or_else(waited_too_long)?;
        let started = Instant::now();
        let deadline = (started + limits.timeout).min(answer_by);
        let left = answer_by.saturating_duration_since(started);
        if left < MIN_ENGINE_TIME && left < limits.timeout {
            // The request's time (all but) ran out while it waited for the slot or a permit: a
            // call started now would stop at once, and its failure would drop the warm engine.
            return Err(waited_too_long());
        }
        let mut engine = match self.engine.take() {
            Some(engine) => engine,
            None => Engine::restore(
                study.space.dims(),
                study.settings.clone(),
                study.chain.clone(),
            )
            .map_err(|e| AppError::SettingsOutOfBounds {
                study_id: study.id,
                reason: e.to_string(),
            })?,
        };
        let shutdown = limits.shutdown.clone();
        // A request dropped while its engine call runs (the client went away, or the request's
        // own time limit) stops the call too, rather than leaving it to run without an owner.
        let abandoned = Abandoned::default();
        let dropped = abandoned.0.clone();
        engine.set_stop(Arc::new(move || {
            shutdown.load(Ordering::Relaxed)
                || dropped.load(Ordering::Relaxed)
                || Instant::now() >= deadline
        }));
        let before = engine.chain_state().cloned();
        let joined = tokio::task::spawn_blocking(move || {
            // Held by the computation itself: a call whose request went away holds it until it
            // has stopped.
            let _running = permit;
            let start = Instant::now();
            let value = call(&mut engine);
            (engine, value, start.elapsed())
        })
        .await;
        let (mut engine, value, elapsed) = match joined {
            Ok((engine, Ok(value), elapsed)) => (engine, value, elapsed),
            Ok((engine, Err(EngineError::Interrupted), _)) => {
                self.reset();
                let progress = engine.chain_state().filter(|c| Some(*c) != before.as_ref());
                let kept = match progress {
                    Some(chain) => match db.save_chain(lock, Some(chain)).await {
                        Ok(()) => Some(chain.sweeps_owed()),
                        Err(e) => {
                            tracing::warn!(study = study.id, error = %e, "a stopped fit's progress was not saved");
                            None
                        }
                    },
                    None => None,
                };
                if limits.shutdown.load(Ordering::Relaxed) {
                    return Err(AppError::ShuttingDown);
                }
                let allowed = deadline.saturating_duration_since(started);
                let by_request = allowed < limits.timeout;
                tracing::warn!(
                    study = study.id,
                    ?allowed,
                    by_request,
                    ?kept,
                    "engine call timed out"
                );
                return Err(AppError::EngineTimeout {
                    study_id: study.id,
                    allowed,
                    by_request,
                    kept,
                });
            }
            Ok((_, Err(e), _)) => {
                tracing::error!(study = study.id, error = %e, "engine call failed");
                self.reset();
                return Err(e.into());
            }
            Err(e) => {
                tracing::error!(study = study.id, error = %e, "engine call panicked");
                self.reset();
                return Err(EngineError::Panicked(panic_message(e)).into());
            }
        };
        let after = engine.chain_state().cloned();
        engine.set_stop(Arc::new(|| false));
        self.engine = Some(engine);
        let run = EngineRun {
            value,
            refit: if after != before { after } else { None },
            elapsed,
        };
        Ok((run, lock))
    }
}

/// Set when dropped: an engine call whose request went away asks it at its next step.
#[derive(Default)]
struct Abandoned(Arc<AtomicBool>);

impl Drop for Abandoned {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Relaxed);
    }
}

fn panic_message(error: tokio::task::JoinError) -> String {
    match error.try_into_panic() {
        Ok(payload) => payload
            .downcast_ref::<&str>()
            .map(|s| (*s).to_owned())
            .or_else(|| payload.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "panic".to_owned()),
        Err(e) => e.to_string(),
    }
}

/// How many studies keep their engine in memory; beyond this the least recently used idle ones
/// are dropped (a dropped engine is rebuilt from the database, saved chain included, so its
/// suggestions do not change). One engine at n = 160 with 10 particles holds about 2.5 MB.
pub const ENGINE_POOL_CAPACITY: usize = 128;

/// The bytes the idle engines may keep together; beyond this the least recently used idle ones
/// are dropped too. The largest engine a study can make (1,000 trials, 64 particles) holds
/// about 256 MB, so 128 of them would need 32 GB; this keeps eight such, or hundreds of
/// ordinary ones.
pub const ENGINE_POOL_BYTES: usize = 2 << 30;

/// The engine slots of the studies used recently.
pub struct EnginePool {
    slots: Mutex<Slots>,
    capacity: usize,
    bytes: usize,
}

#[derive(Default)]
struct Slots {
    /// Each slot with the tick of its last use.
    by_study: HashMap<Id, (Arc<tokio::sync::Mutex<EngineSlot>>, u64)>,
    tick: u64,
}

impl Default for EnginePool {
    fn default() -> Self {
        Self::with_capacity(ENGINE_POOL_CAPACITY)
    }
}

impl EnginePool {
    /// A cache keeping at most `capacity` idle engines, of at most [`ENGINE_POOL_BYTES`].
    pub fn with_capacity(capacity: usize) -> Self {
        Self::with_limits(capacity, ENGINE_POOL_BYTES)
    }

    /// A cache keeping at most `capacity` idle engines, holding at most `bytes` together.
    pub fn with_limits(capacity: usize, bytes: usize) -> Self {
        Self {
            slots: Mutex::new(Slots::default()),
            capacity: capacity.max(1),
            bytes,
        }
    }

    /// The slot of `study`, created empty on first use.
    pub fn slot(&self, study: Id) -> Arc<tokio::sync::Mutex<EngineSlot>> {
        let mut slots = self.slots.lock().expect("engine cache lock");
        slots.tick += 1;
        let tick = slots.tick;
        let entry = slots.by_study.entry(study).or_default();
        entry.1 = tick;
        let slot = entry.0.clone();
        slots.evict_idle(self.capacity, self.bytes);
        slot
    }

    /// Studies whose engine slot is in memory.
    pub fn len(&self) -> usize {
        self.slots.lock().expect("engine cache lock").by_study.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Drops the engine of a deleted study.
    pub fn forget(&self, study: Id) {
        self.slots
            .lock()
            .expect("engine cache lock")
            .by_study
            .remove(&study);
    }
}

impl Slots {
    /// Drops least recently used slots nobody holds until at most `capacity` remain and the
    /// idle engines hold at most `bytes` (slots in use stay, so a request never loses its
    /// engine mid-call).
    fn evict_idle(&mut self, capacity: usize, bytes: usize) {
        let mut idle: Vec<(u64, Id, usize)> = self
            .by_study
            .iter()
            .filter(|(_, (slot, _))| Arc::strong_count(slot) == 1)
            .filter_map(|(id, (slot, tick))| {
                let held = slot.try_lock().ok()?.heap_bytes();
                Some((*tick, *id, held))
            })
            .collect();
        idle.sort_unstable();
        let mut count = self.by_study.len();
        let mut held: usize = idle.iter().map(|(_, _, b)| b).sum();
        for (_, id, bytes_of) in idle {
            if count <= capacity && held <= bytes {
                break;
            }
            self.by_study.remove(&id);
            count -= 1;
            held -= bytes_of;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn least_recently_used_idle_slots_are_dropped() {
        let cache = EnginePool::with_capacity(2);
        let held = cache.slot(1);
        drop(cache.slot(2));
        drop(cache.slot(3)); // 3 slots > 2: the oldest idle one (2) goes, 1 is held
        assert_eq!(cache.len(), 2);
        let again = cache.slot(1);
        assert!(Arc::ptr_eq(&held, &again), "a held slot is kept");
        drop((held, again));
        drop(cache.slot(3));
        drop(cache.slot(4)); // now 1 is the least recently used idle slot
        let slots = cache.slots.lock().unwrap();
        let mut ids: Vec<Id> = slots.by_study.keys().copied().collect();
        ids.sort_unstable();
        assert_eq!(ids, vec![3, 4]);
    }

    #[test]
    fn idle_engines_beyond_the_byte_budget_are_dropped() {
        use crate::study::{EngineSettings, Observation, Strategy};
        let fitted = || {
            let observations: Vec<Observation> = (0..30)
                .map(|i| {
                    let x = vec![(i as f64 * 0.37) % 1.0, (i as f64 * 0.61) % 1.0];
                    let y = (6.0 * x[0]).sin() + x[1];
                    Observation { x, y }
                })
                .collect();
            let mut engine = Engine::new(2, EngineSettings::paper(2, Strategy::Ubo, 1)).unwrap();
            engine.incumbents(&observations).unwrap();
            engine
        };
        let size = fitted().heap_bytes();
        // Ten particles' packed factors of 30 observations, at least.
        assert!(size >= 10 * 30 * 31 / 2 * 8, "{size}");
        let pool = EnginePool::with_limits(100, 2 * size + size / 2);
        for id in 1..=3 {
            pool.slot(id).try_lock().unwrap().engine = Some(fitted());
        }
        assert_eq!(
            pool.len(),
            3,
            "two idle engines are within two and a half engines' bytes"
        );
        drop(pool.slot(4)); // three idle engines are over the budget: the oldest goes
        let slots = pool.slots.lock().unwrap();
        let mut ids: Vec<Id> = slots.by_study.keys().copied().collect();
        ids.sort_unstable();
        assert_eq!(ids, vec![2, 3, 4]);
    }
}
