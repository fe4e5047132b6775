//! HTTP: the router, the one [`AppState`], extractors and problem bodies, metrics, the OpenAPI
//! document, and thin handlers (`handlers/`) that extract, call the [`StudyService`] and render
//! wire types (`convert`).

pub mod access;
mod auth;
mod convert;
mod dashboard;
mod deadline;
pub mod error;
mod extract;
mod handlers;
pub mod listen;
mod metrics;
pub mod openapi;
mod paging;
mod schema_bounds;

use std::sync::Arc;
use std::time::Duration;

use axum::Router;
use axum::middleware;
use axum::routing::{get, post};
use tokio::net::TcpListener;
use tower_http::limit::RequestBodyLimitLayer;
use tower_http::timeout::TimeoutLayer;
use tower_http::trace::TraceLayer;

use crate::app::{EngineLimits, Gate, StudyService};
use crate::storage::{Db, Durability, Location};

pub use access::Access;
use handlers::{model, ops, studies, tokens, trials};
pub use listen::ConnectionLimits;
pub use metrics::Metrics;

/// The largest request body accepted, in bytes (the dashboard's `api.js` holds the same
/// number, to split its predictions).
pub const BODY_LIMIT: usize = 1 << 20;

/// What bounds a request.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RequestLimits {
    /// A request's body must arrive within this.
    pub body_read_timeout: Duration,
    /// A whole request must be answered within this (past the engine's own limit).
    pub request_timeout: Duration,
}

impl Default for RequestLimits {
    fn default() -> Self {
        Self {
            body_read_timeout: Duration::from_secs(30),
            request_timeout: Duration::from_secs(300),
        }
    }
}

/// What every handler shares.
#[derive(Clone)]
pub struct AppState {
    pub service: Arc<StudyService>,
    pub gate: Arc<Gate>,
    pub metrics: Arc<Metrics>,
    pub access: Arc<Access>,
    pub limits: RequestLimits,
}

impl AppState {
    /// The state of a server on `db` with the default limits and an open access policy (for
    /// servers talking to themselves, such as the benchmarks).
    pub fn new(db: Db) -> Self {
        Self {
            gate: Arc::new(Gate::new(db.clone(), true)),
            service: Arc::new(StudyService::new(db, EngineLimits::default())),
            metrics: Arc::default(),
            access: Arc::new(Access::open()),
            limits: RequestLimits::default(),
        }
    }
}

/// Builds the application router.
pub fn router(state: AppState) -> Router {
    Router::new()
        .route("/healthz", get(ops::healthz))
        .route("/metrics", get(ops::metrics))
        .route("/openapi.json", get(ops::openapi))
        .route("/", get(dashboard::index))
        .route("/studies/{study_id}", get(dashboard::study))
        .route("/assets/{file}", get(dashboard::asset))
        .route("/v1/studies", post(studies::create).get(studies::list))
        .route(
            "/v1/studies/{study_id}",
            get(studies::get).delete(studies::delete),
        )
        .route("/v1/studies/{study_id}/progress", get(studies::progress))
        .route("/v1/studies/{study_id}/ask", post(trials::ask))
        .route(
            "/v1/studies/{study_id}/trials",
            get(trials::list).post(trials::import),
        )
        .route("/v1/studies/{study_id}/trials/{trial_id}", get(trials::get))
        .route(
            "/v1/studies/{study_id}/trials/{trial_id}/tell",
            post(trials::tell),
        )
        .route(
            "/v1/studies/{study_id}/trials/{trial_id}/heartbeat",
            post(trials::heartbeat),
        )
        .route("/v1/studies/{study_id}/best", get(model::best))
        .route("/v1/studies/{study_id}/predict", post(model::predict))
        .route("/v1/tokens", post(tokens::create).get(tokens::list))
        .route(
            "/v1/tokens/{token_id}",
            axum::routing::delete(tokens::revoke),
        )
        .route_layer(middleware::from_fn_with_state(
            state.clone(),
            auth::require_scope,
        ))
        .fallback(error::route_not_found)
        .layer(RequestBodyLimitLayer::new(BODY_LIMIT))
        .layer(middleware::from_fn_with_state(
            state.clone(),
            deadline::stamp,
        ))
        .layer(TimeoutLayer::with_status_code(
            axum::http::StatusCode::SERVICE_UNAVAILABLE,
            state.limits.request_timeout,
        ))
        .layer(middleware::from_fn_with_state(state.clone(), access::guard))
        .layer(middleware::from_fn(error::problem_bodies))
        .layer(TraceLayer::new_for_http())
        .layer(middleware::from_fn_with_state(
            state.clone(),
            metrics::count_requests,
        ))
        .with_state(state)
}

/// Where the server keeps its data and what bounds it. (Not `Debug`: it holds the bootstrap
/// token's secret.)
#[derive(Clone)]
pub struct ServerConfig {
    /// The database: a SQLite file (created if missing) or a PostgreSQL URL.
    pub db: Location,
    pub durability: Durability,
    /// Host names the server answers to besides the loopback ones (see [`Access`]).
    pub allowed_hosts: Vec<String>,
    /// Web origins that may call from a browser.
    pub cors_origins: Vec<String>,
    pub connections: ConnectionLimits,
    pub requests: RequestLimits,
    /// The longest one engine call may run.
    pub engine_timeout: Duration,
    /// Whether calls need no token while none was made (see [`Gate`]): true on a loopback
    /// address; elsewhere the server refuses to start without a token unless this is set.
    pub open_without_tokens: bool,
    /// An admin token to store at start if the database does not hold it yet.
    pub bootstrap_token: Option<String>,
}

impl ServerConfig {
    pub fn new(db: impl Into<Location>) -> Self {
        Self {
            db: db.into(),
            durability: Durability::default(),
            allowed_hosts: Vec::new(),
            cors_origins: Vec::new(),
            connections: ConnectionLimits::default(),
            requests: RequestLimits::default(),
            engine_timeout: crate::app::DEFAULT_ENGINE_TIMEOUT,
            open_without_tokens: true,
            bootstrap_token: None,
        }
    }
}

/// How often expired leases are swept for the metrics (the ask path expires a study's leases
/// itself, so correctness never waits for this). Every replica on a shared database sweeps;
/// a trial is expired once whoever gets there first (the others find it expired).
const SWEEP_EVERY: Duration = Duration::from_secs(5);

async fn sweep_leases(service: Arc<StudyService>) {
    let mut tick = tokio::time::interval(SWEEP_EVERY);
    loop {
        tick.tick().await;
        if let Err(e) = service.db().expire_leases(None).await {
            tracing::warn!(error = %e, "sweeping expired leases failed");
        }
    }
}

/// Opens the database (applying migrations) and serves the API on `listener` until `shutdown`
/// resolves; then running engine calls stop, in-flight requests get a short grace to finish,
/// and the database is closed.
pub async fn serve(
    listener: TcpListener,
    config: ServerConfig,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> anyhow::Result<()> {
    let _serving = config.db.serve_lock()?;
    let db = Db::open(&config.db, config.durability).await?;
    if let Some(secret) = &config.bootstrap_token {
        anyhow::ensure!(
            crate::tokens::well_formed(secret),
            "the bootstrap token is not a ubo token (ubo_ and 43 characters of URL-safe base64)"
        );
        let hash = crate::tokens::hash(secret);
        if db
            .ensure_token("bootstrap", crate::tokens::Scope::Admin, &hash)
            .await?
        {
            tracing::info!("bootstrap token stored");
        } else if let Some(at) = db.token_by_hash(&hash).await?.and_then(|t| t.revoked_at) {
            // Revoked for a reason (a leak, say): giving it again at start does not revive it.
            tracing::warn!(revoked_at = %at, "the bootstrap token was revoked; it stays revoked");
        }
    }
    if !config.open_without_tokens && !db.active_tokens_exist().await? {
        db.close().await;
        anyhow::bail!(
            "refusing to serve on {} without API tokens (revoked ones do not count): anyone who \
             can reach it could read, tell and delete every study. Make a token first \
             (`ubo token create --scope admin --db {}`), or give --bootstrap-token, or pass \
             --dangerously-allow-anyone",
            listener.local_addr()?,
            config.db
        );
    }
    let limits = EngineLimits {
        timeout: config.engine_timeout,
        ..EngineLimits::default()
    };
    let service = Arc::new(StudyService::new(db.clone(), limits));
    let state = AppState {
        gate: Arc::new(Gate::new(db.clone(), config.open_without_tokens)),
        service: service.clone(),
        metrics: Arc::default(),
        access: Arc::new(Access::new(
            listener.local_addr()?,
            &config.allowed_hosts,
            &config.cors_origins,
        )),
        limits: config.requests,
    };
    let sweeper = tokio::spawn(sweep_leases(service.clone()));
    // Only now, with every start-up check passed: a supervisor reading the log can trust it.
    tracing::info!(
        addr = %listener.local_addr()?,
        db = %config.db,
        durability = ?config.durability,
        "listening"
    );
    listen::serve(
        listener,
        router(state),
        config.connections,
        shutdown,
        || service.shut_down(),
    )
    .await;
    sweeper.abort();
    if tokio::time::timeout(Duration::from_secs(2), db.close())
        .await
        .is_err()
    {
        tracing::warn!("the database did not close in time; its write-ahead log stays");
    }
    Ok(())
}
