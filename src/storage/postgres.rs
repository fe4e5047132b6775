//! The PostgreSQL backend: its pool, migrations, study lock and dialect (see the module above).

use std::str::FromStr;
use std::sync::Arc;
use std::time::Duration;

use sqlx::postgres::{PgConnectOptions, PgConnection, PgPool, PgPoolOptions};
use sqlx::{Postgres, Transaction};
use tokio::sync::{OwnedSemaphorePermit, Semaphore};

use super::{Backoff, Durability, Held, Result, StorageError, StudyLock};
use crate::study::Id;

/// Connections one server keeps at most. A study's engine call holds one (its lock's
/// transaction) while the engine runs, and only one engine call per study runs in a server.
pub const MAX_CONNECTIONS: u32 = 16;

/// Study locks one server holds at once (each holds a connection, waiting for the advisory
/// lock or while its engine runs): half the pool, so that the lock holders' own reads (the
/// study, its trials, expired leases) and other requests always find a connection. With every
/// connection held by a lock, each holder would wait for a second one until the pool's acquire
/// timeout. More engine calls wait for a permit, without a connection.
pub const MAX_STUDY_LOCKS: usize = MAX_CONNECTIONS as usize / 2;

/// One pool, named twice so that the operations address it as the SQLite backend's pools, and
/// the permits of [`MAX_STUDY_LOCKS`].
#[derive(Clone, Debug)]
pub struct Pools {
    pub read: PgPool,
    pub write: PgPool,
    locks: Arc<Semaphore>,
}

impl Pools {
    pub async fn open(url: &str, durability: Durability) -> Result<Self> {
        let mut options = PgConnectOptions::from_str(url)?.application_name("ubo");
        if durability == Durability::Power {
            options = options.options([("synchronous_commit", "on")]);
        }
        let pool = PgPoolOptions::new()
            .max_connections(MAX_CONNECTIONS)
            .acquire_timeout(Duration::from_secs(30))
            .connect_with(options)
            .await?;
        // The migrator holds a session advisory lock while it runs, so replicas starting
        // together migrate once.
        sqlx::migrate!("./migrations/postgres").run(&pool).await?;
        Ok(Self {
            read: pool.clone(),
            write: pool,
            locks: Arc::new(Semaphore::new(MAX_STUDY_LOCKS)),
        })
    }
}

/// A transaction holding the transaction-level advisory lock of `study_id`: writes to one
/// study's trials that must not interleave (asks, imports, deletes) run one at a time across
/// all servers. Taken under one of the server's [`MAX_STUDY_LOCKS`] permits, held as long as
/// the transaction. Waited for by trying (`pg_try_advisory_xact_lock`) and sleeping between
/// tries ([`Backoff`]), not by `pg_advisory_xact_lock`: a request dropped while waiting (its client gone,
/// its time up) then gives its connection back at once, where a waiting statement kept it
/// until the lock came (each retry of a client that gave up took one more connection, until
/// the pool was empty and requests on other studies failed).
pub async fn begin_locked(pools: &Pools, study_id: Id) -> Result<Locked> {
    let permit = pools
        .locks
        .clone()
        .acquire_owned()
        .await
        .expect("the study locks' semaphore is never closed");
    let mut tx = pools.write.begin().await?;
    let mut backoff = Backoff::new();
    while !sqlx::query_scalar::<_, bool>("SELECT pg_try_advisory_xact_lock($1)")
        .bind(study_id)
        .fetch_one(&mut *tx)
        .await?
    {
        backoff.pause().await;
    }
    Ok(Locked {
        tx,
        _permit: permit,
    })
}

/// A study lock's transaction with its permit, both held until it commits or is dropped;
/// statements run on it as on a transaction (`&mut *locked`).
pub struct Locked {
    tx: Transaction<'static, Postgres>,
    _permit: OwnedSemaphorePermit,
}

impl Locked {
    /// Commits the transaction (releasing the advisory lock), then gives the permit back.
    pub async fn commit(self) -> std::result::Result<(), sqlx::Error> {
        self.tx.commit().await
    }
}

impl std::ops::Deref for Locked {
    type Target = PgConnection;

    fn deref(&self) -> &PgConnection {
        &self.tx
    }
}

impl std::ops::DerefMut for Locked {
    fn deref_mut(&mut self) -> &mut PgConnection {
        &mut self.tx
    }
}

/// The write transaction of the engine call `lock` was taken for: the one holding the lock,
/// with its permit.
pub async fn writer(_pools: &Pools, lock: StudyLock) -> Result<Locked> {
    match lock.held {
        Held::Postgres(locked) => Ok(locked),
        Held::Sqlite => Err(StorageError::Corrupt(
            "a SQLite study lock given to PostgreSQL".into(),
        )),
    }
}

/// The database clock's time now, as stored (RFC 3339, UTC, milliseconds, as SQLite's
/// strftime): the statement's start, like SQLite's 'now'.
macro_rules! postgres_now {
    () => {
        "to_char(statement_timestamp() AT TIME ZONE 'UTC', 'YYYY-MM-DD\"T\"HH24:MI:SS.MS\"Z\"')"
    };
}
pub(crate) use postgres_now as now;

/// The time the bound number of seconds `$p` (a placeholder) from now, as stored.
macro_rules! postgres_lease_from_now {
    ($p:literal) => {
        concat!(
            "to_char((statement_timestamp() + ",
            $p,
            "::float8 * interval '1 second') AT TIME ZONE 'UTC', 'YYYY-MM-DD\"T\"HH24:MI:SS.MS\"Z\"')"
        )
    };
}
pub(crate) use postgres_lease_from_now as lease_from_now;

/// Ends a `SELECT` that locks the rows it reads, skipping those another transaction holds.
macro_rules! postgres_lock_skipping_locked {
    () => {
        " FOR UPDATE SKIP LOCKED"
    };
}
pub(crate) use postgres_lock_skipping_locked as lock_skipping_locked;

/// `$column` is one of the ids of the JSON array bound to `$p`.
macro_rules! postgres_in_json_ids {
    ($column:literal, $p:literal) => {
        concat!(
            $column,
            " IN (SELECT value::bigint FROM json_array_elements_text(",
            $p,
            "::json))"
        )
    };
}
pub(crate) use postgres_in_json_ids as in_json_ids;
