//! Persistence of studies, trials and tokens (sqlx), on SQLite or PostgreSQL.
//!
//! One seam, two backends: [`Db`] holds either a SQLite database or a PostgreSQL pool, and
//! every operation is written once (in `studies.rs`, `trials.rs`, `tokens.rs`) as a body that
//! [`with_backend!`] instantiates for each: the same `$N` SQL text, the same row structs. What
//! differs between the two is small and named, in [`sqlite`] and [`postgres`]: the clock
//! (`now!`, `lease_from_now!`), the list test `in_json_ids!`, and how a study is locked
//! ([`StudyLock`]).
//!
//! - SQLite: one database file in WAL mode. Writes go through a pool of a single connection, so
//!   write transactions of this process queue in order instead of failing with "database is
//!   locked"; reads use a separate pool and see every committed write. One server per file:
//!   a study's engine calls are serialised inside the process (the engine pool's slot lock),
//!   so [`StudyLock`] holds nothing.
//! - PostgreSQL: one pool; any number of servers on one database. [`StudyLock`] is a
//!   transaction holding the study's transaction-level advisory lock (see
//!   [`postgres::begin_locked`]), so the engine calls of a study
//!   (read pending points, fit, store the suggestions and the chain) and every insert of its
//!   trials run one at a time across all servers, and trial ids of a study commit in order.
//!
//! A write outside a transaction (a tell, a heartbeat, a token's creation or revocation, a
//! study's creation) reads its statement to the end, `fetch_all` then [`returned_row`], never
//! `fetch_one` or `fetch_optional`: see [`returned_row`].
//!
//! Every write that changes a study's trials (triggers on `trials`: a new trial, a state
//! change) or its chain bumps `studies.version` in the same statement; a server's cached engine
//! compares it with the version it last read (see `app::engines`). Migrations are embedded:
//! `migrations/sqlite/` and `migrations/postgres/`.

mod points;
pub(crate) mod postgres;
pub(crate) mod sqlite;
mod studies;
mod tokens;
mod trials;

use std::path::{Path, PathBuf};

pub use studies::{NewStudy, StudyRecord};
pub use tokens::TokenRecord;
pub use trials::{AskedTrial, TellResult, TrialRecord};

use crate::study::Id;

/// How hard a commit works to survive crashes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Durability {
    /// SQLite `synchronous = NORMAL`: a commit survives the process being killed (SIGKILL,
    /// panic, OOM); the last commits before a power loss or kernel crash may roll back. On
    /// PostgreSQL: the database server's own `synchronous_commit`.
    #[default]
    Process,
    /// SQLite `synchronous = FULL`: every commit is fsynced; it also survives a power loss. On
    /// PostgreSQL: `synchronous_commit = on` for the server's sessions.
    Power,
}

/// Where the data lives: a SQLite file, or a PostgreSQL database.
#[derive(Clone, PartialEq, Eq)]
pub enum Location {
    Sqlite(PathBuf),
    /// A `postgres://` or `postgresql://` URL.
    Postgres(String),
}

impl Location {
    /// Makes the database this process's to serve: a SQLite file gets its [`sqlite::ServerLock`]
    /// (refused while another server holds it); PostgreSQL needs none (any number of servers).
    pub fn serve_lock(&self) -> std::io::Result<Option<sqlite::ServerLock>> {
        match self {
            Self::Sqlite(path) => sqlite::ServerLock::take(path).map(Some),
            Self::Postgres(_) => Ok(None),
        }
    }

    /// `postgres://...` and `postgresql://...` name a PostgreSQL database; `sqlite:PATH`,
    /// `sqlite://PATH` and anything else a SQLite file.
    pub fn parse(text: &str) -> Self {
        if text.starts_with("postgres://") || text.starts_with("postgresql://") {
            return Self::Postgres(text.to_owned());
        }
        let path = text
            .strip_prefix("sqlite://")
            .or_else(|| text.strip_prefix("sqlite:"))
            .unwrap_or(text);
        Self::Sqlite(PathBuf::from(path))
    }

    /// The backend's name, for logs and reports.
    pub fn backend(&self) -> &'static str {
        match self {
            Self::Sqlite(_) => "sqlite",
            Self::Postgres(_) => "postgres",
        }
    }
}

impl std::str::FromStr for Location {
    type Err = std::convert::Infallible;
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        Ok(Self::parse(s))
    }
}

impl From<PathBuf> for Location {
    fn from(path: PathBuf) -> Self {
        Self::Sqlite(path)
    }
}

impl From<&Path> for Location {
    fn from(path: &Path) -> Self {
        Self::Sqlite(path.to_owned())
    }
}

impl From<&PathBuf> for Location {
    fn from(path: &PathBuf) -> Self {
        Self::Sqlite(path.clone())
    }
}

impl From<&str> for Location {
    fn from(text: &str) -> Self {
        Self::parse(text)
    }
}

impl From<String> for Location {
    fn from(text: String) -> Self {
        Self::parse(&text)
    }
}

/// The location as it can be logged: a PostgreSQL URL without its password, whether in the
/// user part (`user:secret@host`) or in the query (`?password=secret`).
impl std::fmt::Display for Location {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Sqlite(path) => write!(f, "{}", path.display()),
            Self::Postgres(url) => {
                let (scheme, rest) = url.split_once("://").unwrap_or(("postgres", url));
                let (rest, query) = rest
                    .split_once('?')
                    .map_or((rest, None), |(r, q)| (r, Some(q)));
                match rest.split_once('@') {
                    Some((user, host)) if user.contains(':') => {
                        let user = user.split_once(':').map_or(user, |(u, _)| u);
                        write!(f, "{scheme}://{user}:***@{host}")?;
                    }
                    _ => write!(f, "{scheme}://{rest}")?,
                }
                let Some(query) = query else {
                    return Ok(());
                };
                let pairs: Vec<String> = query
                    .split('&')
                    .map(|pair| match pair.split_once('=') {
                        Some((key, _)) if key.eq_ignore_ascii_case("password") => {
                            format!("{key}=***")
                        }
                        _ => pair.to_owned(),
                    })
                    .collect();
                write!(f, "?{}", pairs.join("&"))
            }
        }
    }
}

impl std::fmt::Debug for Location {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}({self})", self.backend())
    }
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

/// The database, on one of the two backends.
#[derive(Clone, Debug)]
pub struct Db {
    backend: Backend,
}

#[derive(Clone, Debug)]
enum Backend {
    Sqlite(sqlite::Pools),
    Postgres(postgres::Pools),
}

/// Runs `$body` on the database `$db` with `$pools` bound to the backend's pools (fields
/// `read` and `write`) and `$d` to the backend's dialect module (`sqlite` or `postgres`): one
/// body, compiled once per backend, so the SQL text and the row handling are written once.
macro_rules! with_backend {
    ($db:expr, |$pools:ident, $d:ident| $body:expr) => {
        match &$db.backend {
            $crate::storage::Backend::Sqlite($pools) => {
                #[allow(unused_imports)]
                use $crate::storage::sqlite as $d;
                $body
            }
            $crate::storage::Backend::Postgres($pools) => {
                #[allow(unused_imports)]
                use $crate::storage::postgres as $d;
                $body
            }
        }
    };
}
pub(crate) use with_backend;

/// A study held for one engine call: taken before the study's pending points are read, kept
/// while the engine fits and suggests, and given back to [`Db::insert_asked`] or
/// [`Db::save_chain`], which write under it and release it; dropping it releases it too.
/// On PostgreSQL a transaction holding the study's advisory lock; on SQLite nothing
/// (one server per file, which serialises a study's engine calls itself).
pub struct StudyLock {
    study_id: Id,
    held: Held,
}

enum Held {
    Sqlite,
    Postgres(postgres::Locked),
}

impl Db {
    /// Opens the database at `location` (a SQLite file is created if missing) and applies its
    /// backend's migrations.
    pub async fn open(location: &Location, durability: Durability) -> Result<Self> {
        let backend = match location {
            Location::Sqlite(path) => Backend::Sqlite(sqlite::Pools::open(path, durability).await?),
            Location::Postgres(url) => {
                Backend::Postgres(postgres::Pools::open(url, durability).await?)
            }
        };
        Ok(Self { backend })
    }

    /// The backend's name.
    pub fn backend(&self) -> &'static str {
        match self.backend {
            Backend::Sqlite(_) => "sqlite",
            Backend::Postgres(_) => "postgres",
        }
    }

    /// Closes the pools (on SQLite, checkpointing the write-ahead log).
    pub async fn close(&self) {
        with_backend!(self, |pools, d| {
            pools.read.close().await;
            pools.write.close().await;
        })
    }

    /// Checks that the database answers.
    pub async fn ping(&self) -> Result<()> {
        with_backend!(self, |pools, d| {
            sqlx::query("SELECT 1").execute(&pools.read).await?;
        });
        Ok(())
    }

    /// Holds the study `study_id` for one engine call (see [`StudyLock`]); waits while another
    /// server holds it.
    pub async fn lock_study(&self, study_id: Id) -> Result<StudyLock> {
        let held = match &self.backend {
            Backend::Sqlite(_) => Held::Sqlite,
            Backend::Postgres(pools) => {
                Held::Postgres(postgres::begin_locked(pools, study_id).await?)
            }
        };
        Ok(StudyLock { study_id, held })
    }
}

/// The pauses between tries for something another statement or server holds (a study's
/// advisory lock, a lapsed lease's row): 1 ms first, each twice the last, at most 20 ms.
pub(crate) struct Backoff {
    next: std::time::Duration,
}

impl Backoff {
    const FIRST: std::time::Duration = std::time::Duration::from_millis(1);
    const MAX: std::time::Duration = std::time::Duration::from_millis(20);

    pub(crate) fn new() -> Self {
        Self { next: Self::FIRST }
    }

    /// Sleeps for the next pause.
    pub(crate) async fn pause(&mut self) {
        tokio::time::sleep(self.next).await;
        self.next = (self.next * 2).min(Self::MAX);
    }
}

/// The row a single write statement returned (its `RETURNING` clause), from every row it
/// gave, which the caller read by running the statement to its end (`fetch_all`). Outside a
/// transaction SQLite commits a statement as it runs to its end; sqlx's `fetch_one` and
/// `fetch_optional` stop at the first row and drop what the rest reports, so a commit that
/// failed (a full disk) went unseen: the write was answered 2xx and lost (a reviewer's
/// tmpfs: five tells answered 200 that a restart showed pending).
fn returned_row<T>(rows: Vec<T>) -> Option<T> {
    rows.into_iter().next()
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

#[cfg(test)]
mod golden {
    use crate::math::hyperparameters::Chain;
    use crate::study::engine::{BurnIn, ChainState, UnfinishedFit};
    use crate::study::{EngineSettings, Strategy};

    /// The settings JSON the `studies.settings` column holds for today's defaults. A change to
    /// the settings types that changes this text breaks every stored study: it needs a
    /// migration (as 0002 and 0005 are for the fields they added) as well as an edit of
    /// this string.
    const SETTINGS: &str = r#"{"strategy":"ubo","input_noise":[0.03,0.03],"sigma_point_k":1.0,"sigma_points":"unclipped","initial_design":20,"observation_noise":0.0001,"collision_penalty":{"enabled":true,"lambda":0.1,"scale":"qualities"},"hyperparameters":{"mode":"mcmc","particles":10,"burn_in":100,"sweeps":1},"min_separation":0.5,"stagnation_jump":20,"prior_mean_depth":1.0,"seed":7}"#;

    /// The `studies.chain` column: the observation count and the particles' log
    /// hyperparameters, exact to the bit (serde_json's float_roundtrip).
    const CHAIN: &str =
        r#"{"observations":12,"particles":[[-1.2039728043259361,0.1,-0.30000000000000004]]}"#;

    /// The same with a fit on 13 observations that a stop left part-way: each particle's chain
    /// as it was left (a server that does not know `unfinished` reads the complete fit).
    const UNFINISHED: &str = r#"{"observations":12,"particles":[[-1.2039728043259361,0.1,-0.30000000000000004]],"unfinished":{"observations":13,"chains":[{"theta":[0.5,-0.25,2.0],"sweeps_left":40,"stream_position":18446744073709551615}]}}"#;

    /// The same with the last burn-in of the complete fit and of the part-way one (a state
    /// written before they were kept reads as burnt in on its fit's observations).
    const BURNT_IN: &str = r#"{"observations":12,"particles":[[-1.2039728043259361,0.1,-0.30000000000000004]],"unfinished":{"observations":13,"chains":[{"theta":[0.5,-0.25,2.0],"sweeps_left":40,"stream_position":18446744073709551615}],"burn_in":{"at":13,"swept_since":0}},"burn_in":{"at":6,"swept_since":6},"slice_widths":[0.25,0.5,1.5]}"#;

    #[test]
    fn a_logged_location_shows_no_password() {
        for (url, shown) in [
            (
                "postgres://ubo:s3cret@db:5432/ubo",
                "postgres://ubo:***@db:5432/ubo",
            ),
            (
                "postgres://ubo@db/ubo?sslmode=disable&password=s3cret",
                "postgres://ubo@db/ubo?sslmode=disable&password=***",
            ),
            ("postgres://db/ubo", "postgres://db/ubo"),
        ] {
            assert_eq!(super::Location::parse(url).to_string(), shown);
        }
    }

    #[test]
    fn stored_settings_json_is_pinned() {
        let settings = EngineSettings::defaults(2, Strategy::Ubo, 7);
        assert_eq!(super::to_json(&settings), SETTINGS);
        let read: EngineSettings = super::from_json(SETTINGS, "settings").unwrap();
        assert_eq!(read, settings);
        let fixed = r#"{"strategy":"bo","input_noise":[0.05],"sigma_point_k":2.0,"sigma_points":"clipped","initial_design":5,"observation_noise":0.01,"collision_penalty":{"enabled":false,"lambda":0.3,"scale":"absolute"},"hyperparameters":{"mode":"fixed","length_scales":[0.2],"signal_variance":1.5},"min_separation":0.0,"stagnation_jump":0,"prior_mean_depth":0.0,"seed":18446744073709551615}"#;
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
            unfinished: None,
            burn_in: None,
            slice_widths: None,
        };
        assert_eq!(super::to_json(&chain), CHAIN);
        let stopped = ChainState {
            unfinished: Some(UnfinishedFit {
                observations: 13,
                chains: vec![Chain {
                    theta: vec![0.5, -0.25, 2.0],
                    sweeps_left: 40,
                    stream_position: u64::MAX,
                }],
                burn_in: None,
            }),
            ..chain.clone()
        };
        assert_eq!(super::to_json(&stopped), UNFINISHED);
        let mut burnt_in = stopped.clone();
        burnt_in.burn_in = Some(BurnIn {
            at: 6,
            swept_since: 6,
        });
        burnt_in.slice_widths = Some(vec![0.25, 0.5, 1.5]);
        if let Some(u) = &mut burnt_in.unfinished {
            u.burn_in = Some(BurnIn {
                at: 13,
                swept_since: 0,
            });
        }
        assert_eq!(super::to_json(&burnt_in), BURNT_IN);
        assert_eq!(
            super::from_json::<ChainState>(BURNT_IN, "chain").unwrap(),
            burnt_in
        );
        assert_eq!(
            super::from_json::<ChainState>(UNFINISHED, "chain").unwrap(),
            stopped
        );
        let read: ChainState = super::from_json(CHAIN, "chain").unwrap();
        assert!(
            read.particles[0]
                .iter()
                .zip(&chain.particles[0])
                .all(|(a, b)| a.to_bits() == b.to_bits())
        );
    }
}
