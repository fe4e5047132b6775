//! SQLite persistence of studies and trials (sqlx).
//!
//! One database file in WAL mode. Writes go through a pool of a single connection, so write
//! transactions of this process queue in order instead of failing with "database is locked";
//! reads use a separate pool and see every committed write. Migrations in `migrations/` are
//! embedded in the binary and applied by [`Db::open`].

mod points;
mod studies;
mod tokens;
mod trials;

use std::path::Path;
use std::str::FromStr;
use std::time::Duration;

use sqlx::SqlitePool;
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};

pub use studies::{NewStudy, StudyRecord};
pub use tokens::TokenRecord;
pub use trials::{AskedTrial, TellResult, TrialRecord};

/// How hard a commit works to survive crashes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Durability {
    /// `synchronous = NORMAL`: a commit survives the process being killed (SIGKILL, panic, OOM);
    /// the last commits before a power loss or kernel crash may roll back.
    #[default]
    Process,
    /// `synchronous = FULL`: every commit is fsynced; it also survives a power loss.
    Power,
}

/// Why storage failed.
#[derive(Debug, thiserror::Error)]
pub enum StorageError {
    #[error("database error: {0}")]
    Sqlx(#[from] sqlx::Error),
    #[error("database migration failed: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
    #[error("stored data is unreadable: {0}")]
    Corrupt(String),
}

pub type Result<T> = std::result::Result<T, StorageError>;

/// The database: a read pool and a single-connection write pool on one SQLite file.
#[derive(Clone, Debug)]
pub struct Db {
    read: SqlitePool,
    write: SqlitePool,
}

impl Db {
    /// Opens (creating if missing) the database at `path` and applies the migrations.
    pub async fn open(path: &Path, durability: Durability) -> Result<Self> {
        let synchronous = match durability {
            Durability::Process => SqliteSynchronous::Normal,
            Durability::Power => SqliteSynchronous::Full,
        };
        let options = SqliteConnectOptions::from_str("sqlite:")?
            .filename(path)
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(synchronous)
            .foreign_keys(true)
            .busy_timeout(Duration::from_secs(10));
        let write = SqlitePoolOptions::new()
            .max_connections(1)
            .connect_with(options.clone())
            .await?;
        sqlx::migrate!("./migrations").run(&write).await?;
        let read = SqlitePoolOptions::new()
            .max_connections(4)
            .connect_with(options.read_only(true))
            .await?;
        Ok(Self { read, write })
    }

    /// Closes both pools, checkpointing the write-ahead log.
    pub async fn close(&self) {
        self.read.close().await;
        self.write.close().await;
    }
}

/// Converts an integer column that the schema keeps non-negative.
fn unsigned(value: i64, column: &str) -> Result<u64> {
    u64::try_from(value).map_err(|_| StorageError::Corrupt(format!("{column} = {value}")))
}

/// Parses a JSON column.
fn from_json<T: serde::de::DeserializeOwned>(text: &str, column: &str) -> Result<T> {
    serde_json::from_str(text).map_err(|e| StorageError::Corrupt(format!("{column}: {e}")))
}

/// Renders a JSON column.
fn to_json<T: serde::Serialize>(value: &T) -> String {
    serde_json::to_string(value).expect("serialising plain data cannot fail")
}

impl Db {
    /// Checks that the database answers.
    pub async fn ping(&self) -> Result<()> {
        sqlx::query("SELECT 1").execute(&self.read).await?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::study::outcome::PenaltyScale;
    use crate::study::settings::SigmaPointBounds;

    /// A study stored before the engine stopped wasting trials keeps the behaviour it was
    /// created with: migration 0002 writes the settings that behaviour had.
    #[tokio::test]
    async fn a_study_stored_before_migration_2_keeps_its_behaviour() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("old.db");
        // The database as the first release left it: only migration 0001, one study.
        let first = dir.path().join("migrations");
        std::fs::create_dir(&first).unwrap();
        let name = "0001_studies_and_trials.sql";
        std::fs::copy(
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("migrations")
                .join(name),
            first.join(name),
        )
        .unwrap();
        let options = SqliteConnectOptions::from_str("sqlite:")
            .unwrap()
            .filename(&path)
            .create_if_missing(true);
        let pool = SqlitePool::connect_with(options).await.unwrap();
        sqlx::migrate::Migrator::new(first.as_path())
            .await
            .unwrap()
            .run(&pool)
            .await
            .unwrap();
        let legacy = r#"{"strategy":"ubo","input_noise":[0.03],"sigma_point_k":1.0,"initial_design":20,"observation_noise":0.0001,"collision_penalty":{"enabled":true,"lambda":0.1},"hyperparameters":{"mode":"mcmc","particles":10,"burn_in":100,"sweeps":1},"seed":7}"#;
        sqlx::query("INSERT INTO studies (name, parameters, settings) VALUES ('old', ?, ?)")
            .bind(r#"[{"name":"x","low":0.0,"high":1.0}]"#)
            .bind(legacy)
            .execute(&pool)
            .await
            .unwrap();
        pool.close().await;

        let db = Db::open(&path, Durability::Process).await.unwrap();
        let study = db.study(1).await.unwrap().expect("the old study");
        let s = &study.settings;
        assert_eq!(s.sigma_points, SigmaPointBounds::Unclipped);
        assert_eq!(s.min_separation, 0.0);
        assert_eq!(s.stagnation_jump, 0);
        assert_eq!(s.collision_penalty.scale, PenaltyScale::Absolute);
        assert_eq!((s.seed, s.initial_design), (7, 20));
        db.close().await;
    }
}

#[cfg(test)]
mod golden {
    use crate::study::engine::ChainState;
    use crate::study::{EngineSettings, Strategy};

    /// The settings JSON the `studies.settings` column holds for today's defaults. A change to
    /// the settings types that changes this text breaks every stored study: it needs a
    /// migration (as 0002 is for the fields it added), not an edit of this string.
    const SETTINGS: &str = r#"{"strategy":"ubo","input_noise":[0.03,0.03],"sigma_point_k":1.0,"sigma_points":"unclipped","initial_design":20,"observation_noise":0.0001,"collision_penalty":{"enabled":true,"lambda":0.1,"scale":"qualities"},"hyperparameters":{"mode":"mcmc","particles":10,"burn_in":100,"sweeps":1},"min_separation":0.5,"stagnation_jump":20,"seed":7}"#;

    /// The `studies.chain` column: the observation count and the particles' log
    /// hyperparameters, exact to the bit (serde_json's float_roundtrip).
    const CHAIN: &str =
        r#"{"observations":12,"particles":[[-1.2039728043259361,0.1,-0.30000000000000004]]}"#;

    #[test]
    fn stored_settings_json_is_pinned() {
        let settings = EngineSettings::defaults(2, Strategy::Ubo, 7);
        assert_eq!(super::to_json(&settings), SETTINGS);
        let read: EngineSettings = super::from_json(SETTINGS, "settings").unwrap();
        assert_eq!(read, settings);
        let fixed = r#"{"strategy":"bo","input_noise":[0.05],"sigma_point_k":2.0,"sigma_points":"clipped","initial_design":5,"observation_noise":0.01,"collision_penalty":{"enabled":false,"lambda":0.3,"scale":"absolute"},"hyperparameters":{"mode":"fixed","length_scales":[0.2],"signal_variance":1.5},"min_separation":0.0,"stagnation_jump":0,"seed":18446744073709551615}"#;
        let read: EngineSettings = super::from_json(fixed, "settings").unwrap();
        assert_eq!(super::to_json(&read), fixed);
        let map = r#"{"mode":"map"}"#;
        assert_eq!(
            super::to_json(&super::from_json::<crate::study::Hyperparameters>(map, "h").unwrap()),
            map
        );
    }

    #[test]
    fn stored_chain_json_is_pinned() {
        let chain = ChainState {
            observations: 12,
            particles: vec![vec![0.3f64.ln(), 0.1, 0.1 - 0.4]],
        };
        assert_eq!(super::to_json(&chain), CHAIN);
        let read: ChainState = super::from_json(CHAIN, "chain").unwrap();
        assert!(
            read.particles[0]
                .iter()
                .zip(&chain.particles[0])
                .all(|(a, b)| a.to_bits() == b.to_bits())
        );
    }
}
