//! Trials: created by ask or import, finished by tell, read back as model data.

use crate::study::Outcome;
use crate::study::engine::ChainState;
use crate::study::outcome::QualityRange;
use crate::study::trial::{Id, TrialOrigin, TrialState};

use super::{Db, Result, StorageError, points, to_json, unsigned};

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
    ($($tail:literal),*) => {
        concat!(
            "SELECT id, study_id, state, origin, design_index, client_id, point, \
             outcome, quality, contacts, reason, created_at, finished_at, lease_expires_at \
             FROM trials ",
            $($tail),*
        )
    };
}

/// The database clock's time now, as stored (RFC 3339, UTC, milliseconds).
macro_rules! now {
    () => {
        "strftime('%Y-%m-%dT%H:%M:%fZ', 'now')"
    };
}

/// The time a bound number of seconds from now, as stored.
macro_rules! lease_from_now {
    () => {
        "strftime('%Y-%m-%dT%H:%M:%fZ', 'now', '+' || ? || ' seconds')"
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
            Outcome::Quality { value } => Self {
                quality: Some(*value),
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
    /// the chain state of the fit that chose them, in one transaction.
    pub async fn insert_asked(
        &self,
        study_id: Id,
        client_id: Option<&str>,
        trials: &[AskedTrial],
        lease_seconds: u32,
        chain: Option<&ChainState>,
    ) -> Result<Vec<TrialRecord>> {
        let mut tx = self.write.begin().await?;
        let mut rows = Vec::with_capacity(trials.len());
        for trial in trials {
            let row = sqlx::query_as::<_, TrialRow>(concat!(
                "INSERT INTO trials (study_id, state, origin, design_index, client_id, point,
                                     lease_expires_at)
                 VALUES (?, 'pending', ?, ?, ?, ?, ",
                lease_from_now!(),
                ")",
                returning_trial!()
            ))
            .bind(study_id)
            .bind(trial.origin.as_str())
            .bind(trial.design_index.map(i64::from))
            .bind(client_id)
            .bind(points::encode(&trial.point))
            .bind(lease_seconds)
            .fetch_one(&mut *tx)
            .await?;
            rows.push(row);
        }
        if let Some(chain) = chain {
            sqlx::query("UPDATE studies SET chain = ? WHERE id = ?")
                .bind(to_json(chain))
                .bind(study_id)
                .execute(&mut *tx)
                .await?;
        }
        tx.commit().await?;
        records(rows)
    }

    /// Stores a trial told without ask. `point` is in the unit cube.
    pub async fn import(
        &self,
        study_id: Id,
        point: &[f64],
        outcome: &Outcome,
    ) -> Result<TrialRecord> {
        let columns = OutcomeColumns::of(outcome);
        let row = sqlx::query_as::<_, TrialRow>(concat!(
            "INSERT INTO trials (study_id, state, origin, point, outcome, quality, contacts, reason,
                                 finished_at)
             VALUES (?, ?, 'imported', ?, ?, ?, ?, ?, ",
            now!(),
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
        .fetch_one(&self.write)
        .await?;
        row.into_record()
    }

    /// Finishes a pending or expired trial with `outcome` (a late tell is accepted, see
    /// [`crate::study::lease`]); a finished trial is returned unchanged.
    pub async fn tell(&self, study_id: Id, trial_id: Id, outcome: &Outcome) -> Result<TellResult> {
        let columns = OutcomeColumns::of(outcome);
        let told = sqlx::query_as::<_, TrialRow>(concat!(
            "UPDATE trials SET state = ?, outcome = ?, quality = ?, contacts = ?, reason = ?,
                 finished_at = ",
            now!(),
            ", lease_expires_at = NULL
             WHERE id = ? AND study_id = ? AND state IN ('pending', 'expired')",
            returning_trial!()
        ))
        .bind(TrialState::of(outcome).as_str())
        .bind(columns.kind)
        .bind(columns.quality)
        .bind(columns.contacts)
        .bind(columns.reason)
        .bind(trial_id)
        .bind(study_id)
        .fetch_optional(&self.write)
        .await?;
        if let Some(row) = told {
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
        let row = sqlx::query_as::<_, TrialRow>(concat!(
            "UPDATE trials SET lease_expires_at = ",
            lease_from_now!(),
            " WHERE id = ? AND study_id = ? AND state = 'pending' AND lease_expires_at > ",
            now!(),
            returning_trial!()
        ))
        .bind(lease_seconds)
        .bind(trial_id)
        .bind(study_id)
        .fetch_optional(&self.write)
        .await?;
        if let Some(row) = row {
            return Ok(Some((row.into_record()?, true)));
        }
        Ok(self.trial(study_id, trial_id).await?.map(|t| (t, false)))
    }

    /// Expires the pending trials whose lease has run out, of one study or of all; returns how
    /// many.
    pub async fn expire_leases(&self, study_id: Option<Id>) -> Result<u64> {
        let done = sqlx::query(concat!(
            "UPDATE trials SET state = 'expired', finished_at = lease_expires_at
             WHERE state = 'pending' AND lease_expires_at <= ",
            now!(),
            " AND (? IS NULL OR study_id = ?)"
        ))
        .bind(study_id)
        .bind(study_id)
        .execute(&self.write)
        .await?;
        Ok(done.rows_affected())
    }

    /// The trial `trial_id` of study `study_id`, if it exists.
    pub async fn trial(&self, study_id: Id, trial_id: Id) -> Result<Option<TrialRecord>> {
        sqlx::query_as::<_, TrialRow>(select_trials!("WHERE id = ? AND study_id = ?"))
            .bind(trial_id)
            .bind(study_id)
            .fetch_optional(&self.read)
            .await?
            .map(TrialRow::into_record)
            .transpose()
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
        let rows = sqlx::query_as::<_, TrialRow>(select_trials!(
            "WHERE study_id = ? AND (? IS NULL OR state = ?) ORDER BY id LIMIT ? OFFSET ?"
        ))
        .bind(study_id)
        .bind(state)
        .bind(state)
        .bind(i64::from(limit))
        .bind(offset as i64)
        .fetch_all(&self.read)
        .await?;
        let total: i64 = sqlx::query_scalar(
            "SELECT COUNT(*) FROM trials WHERE study_id = ? AND (? IS NULL OR state = ?)",
        )
        .bind(study_id)
        .bind(state)
        .bind(state)
        .fetch_one(&self.read)
        .await?;
        Ok((records(rows)?, unsigned(total, "count")?))
    }

    /// The pending trials of one client of a study, in trial order.
    pub async fn client_pending(&self, study_id: Id, client_id: &str) -> Result<Vec<TrialRecord>> {
        let rows = sqlx::query_as::<_, TrialRow>(select_trials!(
            "WHERE study_id = ? AND client_id = ? AND state = 'pending' ORDER BY id"
        ))
        .bind(study_id)
        .bind(client_id)
        .fetch_all(&self.read)
        .await?;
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
        let rows = sqlx::query_as::<_, TrialRow>(select_trials!(
            "WHERE study_id = ? AND (id > ? OR id IN (SELECT value FROM json_each(?))) ORDER BY id"
        ))
        .bind(study_id)
        .bind(after)
        .bind(to_json(&watched))
        .fetch_all(&self.read)
        .await?;
        records(rows)
    }

    /// The lowest and highest quality told to a study: the scale of its collision penalty.
    pub async fn quality_range(&self, study_id: Id) -> Result<QualityRange> {
        let (low, high): (Option<f64>, Option<f64>) = sqlx::query_as(
            "SELECT MIN(quality), MAX(quality) FROM trials
             WHERE study_id = ? AND state = 'completed' AND outcome = 'quality'",
        )
        .bind(study_id)
        .fetch_one(&self.read)
        .await?;
        Ok(QualityRange::of(low.into_iter().chain(high)))
    }

    /// The number of trials in each state, over all studies.
    pub async fn trials_by_state(&self) -> Result<Vec<(TrialState, u64)>> {
        let rows: Vec<(String, i64)> =
            sqlx::query_as("SELECT state, COUNT(*) FROM trials GROUP BY state")
                .fetch_all(&self.read)
                .await?;
        rows.into_iter()
            .map(|(state, n)| {
                let state = TrialState::parse(&state).ok_or_else(|| corrupt(state))?;
                Ok((state, unsigned(n, "count")?))
            })
            .collect()
    }
}
