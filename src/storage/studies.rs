//! Studies: their definition, settings, chain state and trial counts.

use crate::study::engine::ChainState;
use crate::study::{EngineSettings, Parameter, Space};
use crate::wire::Id;

use super::{Db, Result, StorageError, from_json, to_json, unsigned};

/// A study to create; its space and settings are already validated.
#[derive(Debug, Clone)]
pub struct NewStudy {
    pub name: String,
    pub space: Space,
    pub settings: EngineSettings,
    pub budget: Option<u64>,
    pub metadata: serde_json::Value,
}

/// How many trials a study has, by state and origin.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TrialCounts {
    pub pending: u64,
    pub completed: u64,
    pub failed: u64,
    pub abandoned: u64,
    /// Trials created by ask.
    pub asked: u64,
    /// Trials created by ask and not abandoned: what the budget counts.
    pub asked_not_abandoned: u64,
}

impl TrialCounts {
    pub fn total(&self) -> u64 {
        self.pending + self.completed + self.failed + self.abandoned
    }
}

/// A stored study.
#[derive(Debug, Clone)]
pub struct StudyRecord {
    pub id: Id,
    pub name: String,
    pub space: Space,
    pub settings: EngineSettings,
    pub budget: Option<u64>,
    pub metadata: serde_json::Value,
    pub chain: Option<ChainState>,
    pub created_at: String,
}

#[derive(sqlx::FromRow)]
struct StudyRow {
    id: i64,
    name: String,
    parameters: String,
    settings: String,
    budget: Option<i64>,
    metadata: String,
    chain: Option<String>,
    created_at: String,
}

#[derive(sqlx::FromRow)]
struct CountsRow {
    pending: i64,
    completed: i64,
    failed: i64,
    abandoned: i64,
    asked: i64,
    asked_not_abandoned: i64,
}

#[derive(sqlx::FromRow)]
struct StudyWithCountsRow {
    #[sqlx(flatten)]
    study: StudyRow,
    #[sqlx(flatten)]
    counts: CountsRow,
}

/// The aggregates of [`CountsRow`] over trials `t`.
macro_rules! count_columns {
    () => {
        "COUNT(CASE WHEN t.state = 'pending' THEN 1 END) AS pending,
         COUNT(CASE WHEN t.state = 'completed' THEN 1 END) AS completed,
         COUNT(CASE WHEN t.state = 'failed' THEN 1 END) AS failed,
         COUNT(CASE WHEN t.state = 'abandoned' THEN 1 END) AS abandoned,
         COUNT(CASE WHEN t.origin != 'imported' THEN 1 END) AS asked,
         COUNT(CASE WHEN t.origin != 'imported' AND t.state != 'abandoned' THEN 1 END)
             AS asked_not_abandoned"
    };
}

/// The columns of [`StudyRow`] of studies `s`.
macro_rules! study_columns {
    () => {
        "s.id, s.name, s.parameters, s.settings, s.budget, s.metadata, s.chain, s.created_at"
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
            metadata: from_json(&self.metadata, "studies.metadata")?,
            chain: self
                .chain
                .as_deref()
                .map(|c| from_json(c, "studies.chain"))
                .transpose()?,
            created_at: self.created_at,
        })
    }
}

impl CountsRow {
    fn into_counts(self) -> Result<TrialCounts> {
        Ok(TrialCounts {
            pending: unsigned(self.pending, "pending")?,
            completed: unsigned(self.completed, "completed")?,
            failed: unsigned(self.failed, "failed")?,
            abandoned: unsigned(self.abandoned, "abandoned")?,
            asked: unsigned(self.asked, "asked")?,
            asked_not_abandoned: unsigned(self.asked_not_abandoned, "asked_not_abandoned")?,
        })
    }
}

impl Db {
    /// Stores a new study and returns it.
    pub async fn create_study(&self, study: &NewStudy) -> Result<StudyRecord> {
        let id: i64 = sqlx::query_scalar(
            "INSERT INTO studies (name, parameters, settings, budget, metadata)
             VALUES (?, ?, ?, ?, ?) RETURNING id",
        )
        .bind(&study.name)
        .bind(to_json(&study.space.parameters()))
        .bind(to_json(&study.settings))
        .bind(study.budget.map(|b| b as i64))
        .bind(to_json(&study.metadata))
        .fetch_one(&self.write)
        .await?;
        self.study(id)
            .await?
            .ok_or_else(|| StorageError::Corrupt(format!("study {id} vanished after insert")))
    }

    /// The study `id`, if it exists.
    pub async fn study(&self, id: Id) -> Result<Option<StudyRecord>> {
        sqlx::query_as::<_, StudyRow>(concat!(
            "SELECT ",
            study_columns!(),
            " FROM studies s WHERE s.id = ?"
        ))
        .bind(id)
        .fetch_optional(&self.read)
        .await?
        .map(StudyRow::into_record)
        .transpose()
    }

    /// How many trials the study `id` has, by state and origin.
    pub async fn counts(&self, id: Id) -> Result<TrialCounts> {
        sqlx::query_as::<_, CountsRow>(concat!(
            "SELECT ",
            count_columns!(),
            " FROM trials t WHERE t.study_id = ?"
        ))
        .bind(id)
        .fetch_one(&self.read)
        .await?
        .into_counts()
    }

    /// One page of studies in creation order with their trial counts, and the number of all
    /// studies.
    pub async fn studies(
        &self,
        limit: u32,
        offset: u64,
    ) -> Result<(Vec<(StudyRecord, TrialCounts)>, u64)> {
        let rows = sqlx::query_as::<_, StudyWithCountsRow>(concat!(
            "SELECT ",
            study_columns!(),
            ", ",
            count_columns!(),
            " FROM studies s LEFT JOIN trials t ON t.study_id = s.id
              GROUP BY s.id ORDER BY s.id LIMIT ? OFFSET ?"
        ))
        .bind(i64::from(limit))
        .bind(offset as i64)
        .fetch_all(&self.read)
        .await?;
        let total: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM studies")
            .fetch_one(&self.read)
            .await?;
        let studies = rows
            .into_iter()
            .map(|row| Ok((row.study.into_record()?, row.counts.into_counts()?)))
            .collect::<Result<_>>()?;
        Ok((studies, unsigned(total, "count")?))
    }

    /// Deletes a study and its trials; false when there was no such study.
    pub async fn delete_study(&self, id: Id) -> Result<bool> {
        let done = sqlx::query("DELETE FROM studies WHERE id = ?")
            .bind(id)
            .execute(&self.write)
            .await?;
        Ok(done.rows_affected() > 0)
    }

    /// Saves the hyperparameter chain of a study after a fit.
    pub async fn save_chain(&self, id: Id, chain: &ChainState) -> Result<()> {
        sqlx::query("UPDATE studies SET chain = ? WHERE id = ?")
            .bind(to_json(chain))
            .bind(id)
            .execute(&self.write)
            .await?;
        Ok(())
    }
}
