//! Trials: created by ask or import, finished by tell, read back as model data.

use crate::study::Outcome;
use crate::study::engine::ChainState;
use crate::study::outcome::QualityRange;
use crate::study::trial::{Id, TrialOrigin, TrialState};

use super::studies::SAVE_CHAIN;
use super::{
    Backoff, Db, Result, StorageError, StudyLock, points, returned_row, to_json, unsigned,
    with_backend,
};

/// How long [`Db::expire_leases`] for one study looks again (see [`Backoff`]) for lapsed
/// leases that other statements hold.
const EXPIRY_WAIT: std::time::Duration = std::time::Duration::from_secs(2);

/// A stored trial. `point` is in the unit cube.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialRecord {
    pub id: Id,
    pub study_id: Id,
    pub state: TrialState,
    pub origin: TrialOrigin,
    pub design_index: Option<u32>,
    pub client_id: Option<String>,
    pub point: Vec<f64>,
    pub outcome: Option<Outcome>,
    pub created_at: String,
    pub finished_at: Option<String>,
    /// Until when a pending trial is held (RFC 3339, UTC, the database's clock).
    pub lease_expires_at: Option<String>,
}

/// A trial handed out by ask.
#[derive(Debug, Clone, PartialEq)]
pub struct AskedTrial {
    pub origin: TrialOrigin,
    pub design_index: Option<u32>,
    pub point: Vec<f64>,
}

/// The result of telling a trial.
#[derive(Debug, Clone, PartialEq)]
pub enum TellResult {
    /// The trial was pending (or expired) and now has this outcome.
    Told(TrialRecord),
    /// The trial had been told before; it is returned unchanged.
    AlreadyFinished(TrialRecord),
    /// The study has no such trial.
    NotFound,
}

/// `SELECT <trial columns> FROM trials` followed by the given clauses.
macro_rules! select_trials {
    ($($tail:tt)*) => {
        concat!(
            "SELECT id, study_id, state, origin, design_index, client_id, point, \
             outcome, quality, contacts, reason, created_at, finished_at, lease_expires_at \
             FROM trials ",
            $($tail)*
        )
    };
}

/// `RETURNING <trial columns>`, to close an INSERT or UPDATE.
macro_rules! returning_trial {
    () => {
        " RETURNING id, study_id, state, origin, design_index, client_id, point, \
         outcome, quality, contacts, reason, created_at, finished_at, lease_expires_at"
    };
}

#[derive(sqlx::FromRow)]
struct TrialRow {
    id: i64,
    study_id: i64,
    state: String,
    origin: String,
    design_index: Option<i64>,
    client_id: Option<String>,
    point: Vec<u8>,
    outcome: Option<String>,
    quality: Option<f64>,
    contacts: Option<i64>,
    reason: Option<String>,
    created_at: String,
    finished_at: Option<String>,
    lease_expires_at: Option<String>,
}

/// An outcome as the columns (outcome, quality, contacts, reason).
struct OutcomeColumns<'a> {
    kind: &'static str,
    quality: Option<f64>,
    contacts: Option<i64>,
    reason: Option<&'a str>,
}

impl<'a> OutcomeColumns<'a> {
    fn of(outcome: &'a Outcome) -> Self {
        let none = |kind| Self {
            kind,
            quality: None,
            contacts: None,
            reason: None,
        };
        match outcome {
            // SQLite reads a stored -0.0 back as 0.0 (REAL affinity); so do both backends.
            Outcome::Quality { value } => Self {
                quality: Some(*value + 0.0),
                ..none("quality")
            },
            Outcome::Collision { contacts } => Self {
                contacts: Some(i64::from(*contacts)),
                ..none("collision")
            },
            Outcome::Failed { reason } => Self {
                reason: Some(reason),
                ..none("failed")
            },
            Outcome::Abandoned => none("abandoned"),
        }
    }
}

fn corrupt(what: impl std::fmt::Display) -> StorageError {
    StorageError::Corrupt(what.to_string())
}

impl TrialRow {
    fn outcome(&self) -> Result<Option<Outcome>> {
        let Some(kind) = self.outcome.as_deref() else {
            return Ok(None);
        };
        let missing = |column| corrupt(format!("trial {}: {kind} without {column}", self.id));
        let outcome = match kind {
            "quality" => Outcome::Quality {
                value: self.quality.ok_or_else(|| missing("quality"))?,
            },
            "collision" => {
                let contacts = self.contacts.ok_or_else(|| missing("contacts"))?;
                Outcome::Collision {
                    contacts: u32::try_from(contacts).map_err(|_| missing("valid contacts"))?,
                }
            }
            "failed" => Outcome::Failed {
                reason: self.reason.clone().unwrap_or_default(),
            },
            "abandoned" => Outcome::Abandoned,
            other => return Err(corrupt(format!("trial {}: outcome {other}", self.id))),
        };
        Ok(Some(outcome))
    }

    fn into_record(self) -> Result<TrialRecord> {
        let outcome = self.outcome()?;
        Ok(TrialRecord {
            id: self.id,
            study_id: self.study_id,
            state: TrialState::parse(&self.state)
                .ok_or_else(|| corrupt(format!("trial state {}", self.state)))?,
            origin: TrialOrigin::parse(&self.origin)
                .ok_or_else(|| corrupt(format!("trial origin {}", self.origin)))?,
            design_index: self
                .design_index
                .map(|i| unsigned(i, "design_index").map(|i| i as u32))
                .transpose()?,
            client_id: self.client_id,
            point: points::decode(&self.point)?,
            outcome,
            created_at: self.created_at,
            finished_at: self.finished_at,
            lease_expires_at: self.lease_expires_at,
        })
    }
}

fn records(rows: Vec<TrialRow>) -> Result<Vec<TrialRecord>> {
    rows.into_iter().map(TrialRow::into_record).collect()
}

impl Db {
    /// Stores the trials handed out by one ask, each leased for `lease_seconds` from now, and
    /// the chain state of the fit that chose them, in one transaction: the one of `lock`, which
    /// is released at its commit.
    pub async fn insert_asked(
        &self,
        lock: StudyLock,
        client_id: Option<&str>,
        trials: &[AskedTrial],
        lease_seconds: u32,
        chain: Option<&ChainState>,
    ) -> Result<Vec<TrialRecord>> {
        let study_id = lock.study_id;
        let rows: Vec<TrialRow> = with_backend!(self, |pools, d| {
            let mut tx = d::writer(pools, lock).await?;
            let mut rows = Vec::with_capacity(trials.len());
            for trial in trials {
                let row: TrialRow = sqlx::query_as(concat!(
                    "INSERT INTO trials (study_id, state, origin, design_index, client_id, point,
                                         lease_expires_at)
                     VALUES ($1, 'pending', $2, $3, $4, $5, ",
                    d::lease_from_now!("$6"),
                    ")",
                    returning_trial!()
                ))
                .bind(study_id)
                .bind(trial.origin.as_str())
                .bind(trial.design_index.map(i64::from))
                .bind(client_id)
                .bind(points::encode(&trial.point))
                .bind(i64::from(lease_seconds))
                .fetch_one(&mut *tx)
                .await?;
                rows.push(row);
            }
            if let Some(chain) = chain {
                sqlx::query(SAVE_CHAIN)
                    .bind(to_json(chain))
                    .bind(study_id)
                    .execute(&mut *tx)
                    .await?;
            }
            tx.commit().await?;
            rows
        });
        records(rows)
    }

    /// Stores a trial told without ask under the study's `lock` (taken before its trials were
    /// counted), and releases it. `point` is in the unit cube.
    pub async fn import(
        &self,
        lock: StudyLock,
        point: &[f64],
        outcome: &Outcome,
    ) -> Result<TrialRecord> {
        let study_id = lock.study_id;
        let columns = OutcomeColumns::of(outcome);
        let row: TrialRow = with_backend!(self, |pools, d| {
            // Under the study's lock: the trials of a study commit in id order.
            let mut tx = d::writer(pools, lock).await?;
            let row = sqlx::query_as(concat!(
                "INSERT INTO trials (study_id, state, origin, point, outcome, quality, contacts,
                                     reason, finished_at)
                 VALUES ($1, $2, 'imported', $3, $4, $5, $6, $7, ",
                d::now!(),
                ")",
                returning_trial!()
            ))
            .bind(study_id)
            .bind(TrialState::of(outcome).as_str())
            .bind(points::encode(point))
            .bind(columns.kind)
            .bind(columns.quality)
            .bind(columns.contacts)
            .bind(columns.reason)
            .fetch_one(&mut *tx)
            .await?;
            tx.commit().await?;
            row
        });
        row.into_record()
    }

    /// Finishes a pending or expired trial with `outcome` (a late tell is accepted, see
    /// [`crate::study::lease`]); a finished trial is returned unchanged.
    pub async fn tell(&self, study_id: Id, trial_id: Id, outcome: &Outcome) -> Result<TellResult> {
        let columns = OutcomeColumns::of(outcome);
        let told: Vec<TrialRow> = with_backend!(self, |pools, d| {
            sqlx::query_as(concat!(
                "UPDATE trials SET state = $1, outcome = $2, quality = $3, contacts = $4,
                     reason = $5, finished_at = ",
                d::now!(),
                ", lease_expires_at = NULL
                 WHERE id = $6 AND study_id = $7 AND state IN ('pending', 'expired')",
                returning_trial!()
            ))
            .bind(TrialState::of(outcome).as_str())
            .bind(columns.kind)
            .bind(columns.quality)
            .bind(columns.contacts)
            .bind(columns.reason)
            .bind(trial_id)
            .bind(study_id)
            .fetch_all(&pools.write)
            .await?
        });
        if let Some(row) = returned_row(told) {
            return Ok(TellResult::Told(row.into_record()?));
        }
        Ok(match self.trial(study_id, trial_id).await? {
            Some(trial) => TellResult::AlreadyFinished(trial),
            None => TellResult::NotFound,
        })
    }

    /// Extends a pending trial's lease to `lease_seconds` from now. The trial as it is after the
    /// call, and whether the lease was extended (false: not pending), or none without such a
    /// trial.
    pub async fn heartbeat(
        &self,
        study_id: Id,
        trial_id: Id,
        lease_seconds: u32,
    ) -> Result<Option<(TrialRecord, bool)>> {
        let rows: Vec<TrialRow> = with_backend!(self, |pools, d| {
            sqlx::query_as(concat!(
                "UPDATE trials SET lease_expires_at = ",
                d::lease_from_now!("$1"),
                " WHERE id = $2 AND study_id = $3 AND state = 'pending' AND lease_expires_at > ",
                d::now!(),
                returning_trial!()
            ))
            .bind(i64::from(lease_seconds))
            .bind(trial_id)
            .bind(study_id)
            .fetch_all(&pools.write)
            .await?
        });
        if let Some(row) = returned_row(rows) {
            return Ok(Some((row.into_record()?, true)));
        }
        Ok(self.trial(study_id, trial_id).await?.map(|t| (t, false)))
    }

    /// Expires the pending trials whose lease has run out, of one study or of all; returns how
    /// many. Study by study, each in one statement that first takes its trials' row locks in
    /// trial order, skipping rows another statement holds (on PostgreSQL: `FOR UPDATE SKIP
    /// LOCKED`; SQLite has one writer): a statement then waits only for the study's row (each
    /// trial's state change bumps its study's version), never for a trial while holding a
    /// study, so expiries running at once on several servers, asks, tells, heartbeats and
    /// deletes cannot deadlock (one statement over all studies, or rows locked in another
    /// statement's order, did). A skipped row is held briefly by another expiry, a tell, a
    /// heartbeat or a delete's transaction; for one study the call looks again until none is
    /// left, so that once it returns no pending trial of the study has a lapsed lease (an ask
    /// reads the pending trials and the budget right after it; reads of one study call it too),
    /// unless a row stays held past [`EXPIRY_WAIT`] (2 s, logged: the ask then goes on with
    /// the trial as pending). The sweep over all studies, and the study list, do not wait.
    pub async fn expire_leases(&self, study_id: Option<Id>) -> Result<u64> {
        let Some(id) = study_id else {
            let studies: Vec<Id> = with_backend!(self, |pools, d| {
                sqlx::query_scalar(concat!(
                    "SELECT DISTINCT study_id FROM trials
                     WHERE state = 'pending' AND lease_expires_at <= ",
                    d::now!(),
                    " ORDER BY study_id"
                ))
                .fetch_all(&pools.read)
                .await?
            });
            let mut expired = 0;
            for id in studies {
                expired += self.expire_study_leases(id).await?;
            }
            return Ok(expired);
        };
        let mut expired = self.expire_study_leases(id).await?;
        let mut backoff = Backoff::new();
        let give_up = std::time::Instant::now() + EXPIRY_WAIT;
        while self.lapsed_leases(id).await? {
            if std::time::Instant::now() >= give_up {
                tracing::warn!(
                    study = id,
                    "a lapsed lease stayed held past {EXPIRY_WAIT:?}"
                );
                break;
            }
            backoff.pause().await;
            expired += self.expire_study_leases(id).await?;
        }
        Ok(expired)
    }

    /// One pass of [`Self::expire_leases`] over the study `id`: the rows it could lock.
    async fn expire_study_leases(&self, id: Id) -> Result<u64> {
        Ok(with_backend!(self, |pools, d| {
            sqlx::query(concat!(
                "UPDATE trials SET state = 'expired', finished_at = lease_expires_at
                 WHERE state = 'pending' AND id IN (
                     SELECT id FROM trials
                     WHERE study_id = $1 AND state = 'pending' AND lease_expires_at <= ",
                d::now!(),
                " ORDER BY id",
                d::lock_skipping_locked!(),
                ")"
            ))
            .bind(id)
            .execute(&pools.write)
            .await?
            .rows_affected()
        }))
    }

    /// Whether the study `id` has a pending trial whose lease ran out (as committed).
    async fn lapsed_leases(&self, id: Id) -> Result<bool> {
        Ok(with_backend!(self, |pools, d| {
            sqlx::query_scalar::<_, bool>(concat!(
                "SELECT EXISTS (SELECT 1 FROM trials
                 WHERE study_id = $1 AND state = 'pending' AND lease_expires_at <= ",
                d::now!(),
                ")"
            ))
            .bind(id)
            .fetch_one(&pools.read)
            .await?
        }))
    }

    /// The trial `trial_id` of study `study_id`, if it exists.
    pub async fn trial(&self, study_id: Id, trial_id: Id) -> Result<Option<TrialRecord>> {
        let row: Option<TrialRow> = with_backend!(self, |pools, d| {
            sqlx::query_as(select_trials!("WHERE id = $1 AND study_id = $2"))
                .bind(trial_id)
                .bind(study_id)
                .fetch_optional(&pools.read)
                .await?
        });
        row.map(TrialRow::into_record).transpose()
    }

    /// One page of a study's trials in trial order, optionally only those in `state`, and the
    /// number of all such trials.
    pub async fn trials(
        &self,
        study_id: Id,
        state: Option<TrialState>,
        limit: u32,
        offset: u64,
    ) -> Result<(Vec<TrialRecord>, u64)> {
        let state = state.map(TrialState::as_str);
        let (rows, total): (Vec<TrialRow>, i64) = with_backend!(self, |pools, d| {
            let rows = sqlx::query_as(select_trials!(
                "WHERE study_id = $1 AND ($2 IS NULL OR state = $2) ORDER BY id LIMIT $3 OFFSET $4"
            ))
            .bind(study_id)
            .bind(state)
            .bind(i64::from(limit))
            .bind(offset as i64)
            .fetch_all(&pools.read)
            .await?;
            let total = sqlx::query_scalar(
                "SELECT COUNT(*) FROM trials WHERE study_id = $1 AND ($2 IS NULL OR state = $2)",
            )
            .bind(study_id)
            .bind(state)
            .fetch_one(&pools.read)
            .await?;
            (rows, total)
        });
        Ok((records(rows)?, unsigned(total, "count")?))
    }

    /// The pending trials of one client of a study, in trial order.
    pub async fn client_pending(&self, study_id: Id, client_id: &str) -> Result<Vec<TrialRecord>> {
        let rows: Vec<TrialRow> = with_backend!(self, |pools, d| {
            sqlx::query_as(select_trials!(
                "WHERE study_id = $1 AND client_id = $2 AND state = 'pending' ORDER BY id"
            ))
            .bind(study_id)
            .bind(client_id)
            .fetch_all(&pools.read)
            .await?
        });
        records(rows)
    }

    /// The trials of a study created after trial `after`, and those among `watched` (trials
    /// that were pending), in trial order: all that can have changed since a look at the
    /// trials up to `after`.
    pub async fn trials_changed(
        &self,
        study_id: Id,
        after: Id,
        watched: &[Id],
    ) -> Result<Vec<TrialRecord>> {
        let rows: Vec<TrialRow> = with_backend!(self, |pools, d| {
            sqlx::query_as(select_trials!(
                "WHERE study_id = $1 AND (id > $2 OR ",
                d::in_json_ids!("id", "$3"),
                ") ORDER BY id"
            ))
            .bind(study_id)
            .bind(after)
            .bind(to_json(&watched))
            .fetch_all(&pools.read)
            .await?
        });
        records(rows)
    }

    /// The lowest and highest quality told to a study: the scale of its collision penalty.
    pub async fn quality_range(&self, study_id: Id) -> Result<QualityRange> {
        let (low, high): (Option<f64>, Option<f64>) = with_backend!(self, |pools, d| {
            sqlx::query_as(
                "SELECT MIN(quality), MAX(quality) FROM trials
                 WHERE study_id = $1 AND state = 'completed' AND outcome = 'quality'",
            )
            .bind(study_id)
            .fetch_one(&pools.read)
            .await?
        });
        Ok(QualityRange::of(low.into_iter().chain(high)))
    }

    /// The number of trials in each state, over all studies.
    pub async fn trials_by_state(&self) -> Result<Vec<(TrialState, u64)>> {
        let rows: Vec<(String, i64)> = with_backend!(self, |pools, d| {
            sqlx::query_as("SELECT state, COUNT(*) FROM trials GROUP BY state")
                .fetch_all(&pools.read)
                .await?
        });
        rows.into_iter()
            .map(|(state, n)| {
                let state = TrialState::parse(&state).ok_or_else(|| corrupt(state))?;
                Ok((state, unsigned(n, "count")?))
            })
            .collect()
    }
}
