//! Studies: their definition, settings, chain state and trial counts.

use crate::study::counts::TrialCounts;
use crate::study::engine::ChainState;
use crate::study::trial::{Id, TrialOrigin, TrialState};
use crate::study::{EngineSettings, Parameter, Space};

use super::{
    Db, Result, StorageError, StudyLock, from_json, returned_row, to_json, unsigned, with_backend,
};

/// A study to create; its space and settings are already validated.
#[derive(Debug, Clone)]
pub struct NewStudy {
    pub name: String,
    pub space: Space,
    pub settings: EngineSettings,
    pub budget: Option<u64>,
    /// Seconds an asked trial is held without a heartbeat.
    pub lease_seconds: u32,
    pub metadata: serde_json::Value,
}

/// A stored study.
#[derive(Debug, Clone)]
pub struct StudyRecord {
    pub id: Id,
    pub name: String,
    pub space: Space,
    pub settings: EngineSettings,
    pub budget: Option<u64>,
    pub lease_seconds: u32,
    pub metadata: serde_json::Value,
    pub chain: Option<ChainState>,
    pub created_at: String,
    /// Bumped by every write that changes the study's trials, chain or settings.
    pub version: i64,
}

#[derive(sqlx::FromRow)]
struct StudyRow {
    id: i64,
    name: String,
    parameters: String,
    settings: String,
    budget: Option<i64>,
    lease_seconds: i64,
    metadata: String,
    chain: Option<String>,
    created_at: String,
    version: i64,
}

/// The columns of [`StudyRow`] of studies `s`.
macro_rules! study_columns {
    () => {
        "s.id, s.name, s.parameters, s.settings, s.budget, s.lease_seconds, s.metadata, s.chain, \
         s.created_at, s.version"
    };
}

impl StudyRow {
    fn into_record(self) -> Result<StudyRecord> {
        let parameters: Vec<Parameter> = from_json(&self.parameters, "studies.parameters")?;
        let space = Space::new(parameters)
            .map_err(|e| StorageError::Corrupt(format!("studies.parameters: {e}")))?;
        Ok(StudyRecord {
            id: self.id,
            name: self.name,
            space,
            settings: from_json(&self.settings, "studies.settings")?,
            budget: self
                .budget
                .map(|b| unsigned(b, "studies.budget"))
                .transpose()?,
            lease_seconds: u32::try_from(self.lease_seconds).map_err(|_| {
                StorageError::Corrupt(format!("studies.lease_seconds = {}", self.lease_seconds))
            })?,
            metadata: from_json(&self.metadata, "studies.metadata")?,
            chain: self
                .chain
                .as_deref()
                .map(|c| from_json(c, "studies.chain"))
                .transpose()?,
            created_at: self.created_at,
            version: self.version,
        })
    }
}

/// One (study, state, origin, count) group of trials.
type CountRow = (i64, String, String, i64);

/// Adds a stored (state, origin, count) group to `counts`.
fn add_count(counts: &mut TrialCounts, state: &str, origin: &str, n: i64) -> Result<()> {
    let state = TrialState::parse(state)
        .ok_or_else(|| StorageError::Corrupt(format!("trial state {state}")))?;
    let origin = TrialOrigin::parse(origin)
        .ok_or_else(|| StorageError::Corrupt(format!("trial origin {origin}")))?;
    counts.add(state, origin, unsigned(n, "count")?);
    Ok(())
}

impl Db {
    /// Stores a new study and returns it.
    pub async fn create_study(&self, study: &NewStudy) -> Result<StudyRecord> {
        let ids: Vec<i64> = with_backend!(self, |pools, d| {
            sqlx::query_scalar(
                "INSERT INTO studies (name, parameters, settings, budget, lease_seconds, metadata)
                 VALUES ($1, $2, $3, $4, $5, $6) RETURNING id",
            )
            .bind(&study.name)
            .bind(to_json(&study.space.parameters()))
            .bind(to_json(&study.settings))
            .bind(study.budget.map(|b| b as i64))
            .bind(i64::from(study.lease_seconds))
            .bind(to_json(&study.metadata))
            .fetch_all(&pools.write)
            .await?
        });
        let id = returned_row(ids)
            .ok_or_else(|| StorageError::Corrupt("a study insert returned no row".into()))?;
        self.study(id)
            .await?
            .ok_or_else(|| StorageError::Corrupt(format!("study {id} vanished after insert")))
    }

    /// The study `id`, if it exists.
    pub async fn study(&self, id: Id) -> Result<Option<StudyRecord>> {
        let row: Option<StudyRow> = with_backend!(self, |pools, d| {
            sqlx::query_as(concat!(
                "SELECT ",
                study_columns!(),
                " FROM studies s WHERE s.id = $1"
            ))
            .bind(id)
            .fetch_optional(&pools.read)
            .await?
        });
        row.map(StudyRow::into_record).transpose()
    }

    /// How many trials the study `id` has, by state and origin.
    pub async fn counts(&self, id: Id) -> Result<TrialCounts> {
        let rows: Vec<(String, String, i64)> = with_backend!(self, |pools, d| {
            sqlx::query_as(
                "SELECT state, origin, COUNT(*) FROM trials WHERE study_id = $1
                 GROUP BY state, origin",
            )
            .bind(id)
            .fetch_all(&pools.read)
            .await?
        });
        let mut counts = TrialCounts::default();
        for (state, origin, n) in rows {
            add_count(&mut counts, &state, &origin, n)?;
        }
        Ok(counts)
    }

    /// One page of studies in creation order with their trial counts, and the number of all
    /// studies.
    pub async fn studies(
        &self,
        limit: u32,
        offset: u64,
    ) -> Result<(Vec<(StudyRecord, TrialCounts)>, u64)> {
        let (rows, counted, total): (Vec<StudyRow>, Vec<CountRow>, i64) =
            with_backend!(self, |pools, d| {
                let rows: Vec<StudyRow> = sqlx::query_as(concat!(
                    "SELECT ",
                    study_columns!(),
                    " FROM studies s ORDER BY s.id LIMIT $1 OFFSET $2"
                ))
                .bind(i64::from(limit))
                .bind(offset as i64)
                .fetch_all(&pools.read)
                .await?;
                let (first, last) = match (rows.first(), rows.last()) {
                    (Some(f), Some(l)) => (f.id, l.id),
                    _ => (0, -1),
                };
                let counted = sqlx::query_as(
                    "SELECT study_id, state, origin, COUNT(*) FROM trials
                     WHERE study_id BETWEEN $1 AND $2 GROUP BY study_id, state, origin",
                )
                .bind(first)
                .bind(last)
                .fetch_all(&pools.read)
                .await?;
                let total = sqlx::query_scalar("SELECT COUNT(*) FROM studies")
                    .fetch_one(&pools.read)
                    .await?;
                (rows, counted, total)
            });
        let mut studies = Vec::with_capacity(rows.len());
        for row in rows {
            let mut counts = TrialCounts::default();
            for (_, state, origin, n) in counted.iter().filter(|c| c.0 == row.id) {
                add_count(&mut counts, state, origin, *n)?;
            }
            studies.push((row.into_record()?, counts));
        }
        Ok((studies, unsigned(total, "count")?))
    }

    /// Deletes a study and its trials; false when there was no such study. Waits for the
    /// study's running engine call on any server (its [`super::StudyLock`]). The trials go
    /// first, then the study's row: a tell takes its trial's row, then the study's (its state
    /// change bumps the study's version), so a delete that took the study's row first and
    /// then its trials (the cascade) could deadlock with it on PostgreSQL.
    pub async fn delete_study(&self, id: Id) -> Result<bool> {
        let lock = self.lock_study(id).await?;
        let deleted = with_backend!(self, |pools, d| {
            let mut tx = d::writer(pools, lock).await?;
            sqlx::query("DELETE FROM trials WHERE study_id = $1")
                .bind(id)
                .execute(&mut *tx)
                .await?;
            let done = sqlx::query("DELETE FROM studies WHERE id = $1")
                .bind(id)
                .execute(&mut *tx)
                .await?;
            tx.commit().await?;
            done.rows_affected()
        });
        Ok(deleted > 0)
    }

    /// Saves the hyperparameter chain of a study after a fit (or a fit a stop left part-way),
    /// when it changed, and releases the study's lock.
    pub async fn save_chain(&self, lock: StudyLock, chain: Option<&ChainState>) -> Result<()> {
        let Some(chain) = chain else {
            return Ok(());
        };
        let id = lock.study_id;
        with_backend!(self, |pools, d| {
            let mut tx = d::writer(pools, lock).await?;
            sqlx::query(SAVE_CHAIN)
                .bind(to_json(chain))
                .bind(id)
                .execute(&mut *tx)
                .await?;
            tx.commit().await?;
        });
        Ok(())
    }
}

/// Stores a study's chain, bumping its version.
pub(super) const SAVE_CHAIN: &str =
    "UPDATE studies SET chain = $1, version = version + 1 WHERE id = $2";
