//! The SQLite backend: its pools, migrations and dialect (see the module above).

use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::time::Duration;

use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{Sqlite, SqlitePool, Transaction};

use super::{Durability, Held, Result, StorageError, StudyLock};
use crate::study::Id;

/// The lock that makes a SQLite file one server's: an exclusive advisory lock (`flock`) on
/// `<file>.lock`, held while the server runs and released when it stops or dies (the file
/// stays; a later server locks it again), beside the file its path resolves to, so that two
/// paths to one file (a symlink) take one lock. A study's engine calls are serialised only
/// inside one process, so two servers on one file would hand out the same trials.
#[derive(Debug)]
pub struct ServerLock {
    _file: std::fs::File,
}

impl ServerLock {
    /// Takes the lock of the database file `path`; `WouldBlock` says which server holds it.
    pub fn take(path: &Path) -> std::io::Result<Self> {
        let mut name = resolved(path).into_os_string();
        name.push(".lock");
        let lock_path = PathBuf::from(name);
        let file = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&lock_path)?;
        match file.try_lock() {
            Ok(()) => Ok(Self { _file: file }),
            Err(std::fs::TryLockError::WouldBlock) => Err(std::io::Error::new(
                std::io::ErrorKind::WouldBlock,
                format!(
                    "another ubo server is serving {} (it holds {}): one server per SQLite \
                     file; for several, use PostgreSQL",
                    path.display(),
                    lock_path.display()
                ),
            )),
            Err(std::fs::TryLockError::Error(e)) => Err(e),
        }
    }
}

/// `path` with its symlinks resolved: the file's, or, before it exists, its directory's.
fn resolved(path: &Path) -> PathBuf {
    if let Ok(file) = std::fs::canonicalize(path) {
        return file;
    }
    let dir = match path.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => dir,
        _ => Path::new("."),
    };
    match (std::fs::canonicalize(dir), path.file_name()) {
        (Ok(dir), Some(name)) => dir.join(name),
        _ => path.to_path_buf(),
    }
}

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

/// Nothing: a SQLite file has one writer at a time, so no row is held by another.
macro_rules! sqlite_lock_skipping_locked {
    () => {
        ""
    };
}
pub(crate) use sqlite_lock_skipping_locked as lock_skipping_locked;

/// `$column` is one of the ids of the JSON array bound to `$p`.
macro_rules! sqlite_in_json_ids {
    ($column:literal, $p:literal) => {
        concat!($column, " IN (SELECT value FROM json_each(", $p, "))")
    };
}
pub(crate) use sqlite_in_json_ids as in_json_ids;
