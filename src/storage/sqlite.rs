//! The SQLite backend: its pools, migrations and dialect (see the module above).

use std::path::Path;
use std::str::FromStr;
use std::time::Duration;

use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{Sqlite, SqlitePool, Transaction};

use super::{Durability, Held, Result, StorageError, StudyLock};
use crate::study::Id;

/// A read pool and a single-connection write pool on one file.
#[derive(Clone, Debug)]
pub struct Pools {
    pub read: SqlitePool,
    pub write: SqlitePool,
}

impl Pools {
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
        sqlx::migrate!("./migrations/sqlite").run(&write).await?;
        let read = SqlitePoolOptions::new()
            .max_connections(4)
            .connect_with(options.read_only(true))
            .await?;
        Ok(Self { read, write })
    }
}

/// A write transaction on the study `study_id`. The single write connection already orders
/// every write of the one server on the file.
pub async fn begin_locked(pools: &Pools, _study_id: Id) -> Result<Transaction<'static, Sqlite>> {
    Ok(pools.write.begin().await?)
}

/// The write transaction of the engine call `lock` was taken for.
pub async fn writer(pools: &Pools, lock: StudyLock) -> Result<Transaction<'static, Sqlite>> {
    match lock.held {
        Held::Sqlite => begin_locked(pools, lock.study_id).await,
        Held::Postgres(_) => Err(StorageError::Corrupt(
            "a PostgreSQL study lock given to SQLite".into(),
        )),
    }
}

/// The database clock's time now, as stored (RFC 3339, UTC, milliseconds).
macro_rules! sqlite_now {
    () => {
        "strftime('%Y-%m-%dT%H:%M:%fZ', 'now')"
    };
}
pub(crate) use sqlite_now as now;

/// The time the bound number of seconds `$p` (a placeholder) from now, as stored.
macro_rules! sqlite_lease_from_now {
    ($p:literal) => {
        concat!(
            "strftime('%Y-%m-%dT%H:%M:%fZ', 'now', '+' || ",
            $p,
            " || ' seconds')"
        )
    };
}
pub(crate) use sqlite_lease_from_now as lease_from_now;

/// `$column` is one of the ids of the JSON array bound to `$p`.
macro_rules! sqlite_in_json_ids {
    ($column:literal, $p:literal) => {
        concat!($column, " IN (SELECT value FROM json_each(", $p, "))")
    };
}
pub(crate) use sqlite_in_json_ids as in_json_ids;
