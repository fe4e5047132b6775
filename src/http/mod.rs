//! HTTP: the router, the one [`AppState`], extractors and problem bodies, metrics, the OpenAPI
//! document, and thin handlers (`handlers/`) that extract, call the [`StudyService`] and render
//! wire types (`convert`).

mod convert;
pub mod error;
mod extract;
mod handlers;
mod metrics;
pub mod openapi;
mod paging;

use std::path::PathBuf;
use std::sync::Arc;

use axum::Router;
use axum::middleware;
use axum::routing::{get, post};
use tokio::net::TcpListener;
use tower_http::limit::RequestBodyLimitLayer;
use tower_http::trace::TraceLayer;

use crate::app::StudyService;
use crate::storage::{Db, Durability};

use handlers::{model, ops, studies, trials};
pub use metrics::Metrics;

/// The largest request body accepted, in bytes.
pub const BODY_LIMIT: usize = 1 << 20;

/// What every handler shares.
#[derive(Clone)]
pub struct AppState {
    pub service: Arc<StudyService>,
    pub metrics: Arc<Metrics>,
}

impl AppState {
    pub fn new(db: Db) -> Self {
        Self {
            service: Arc::new(StudyService::new(db)),
            metrics: Arc::default(),
        }
    }
}

/// Builds the application router.
pub fn router(state: AppState) -> Router {
    Router::new()
        .route("/healthz", get(ops::healthz))
        .route("/metrics", get(ops::metrics))
        .route("/openapi.json", get(ops::openapi))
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
        .route("/v1/studies/{study_id}/best", get(model::best))
        .route("/v1/studies/{study_id}/predict", post(model::predict))
        .fallback(error::route_not_found)
        .layer(RequestBodyLimitLayer::new(BODY_LIMIT))
        .layer(middleware::from_fn(error::problem_bodies))
        .layer(TraceLayer::new_for_http())
        .layer(middleware::from_fn_with_state(
            state.clone(),
            metrics::count_requests,
        ))
        .with_state(state)
}

/// Where the server keeps its data.
#[derive(Debug, Clone)]
pub struct ServerConfig {
    /// The SQLite database file, created if missing.
    pub db: PathBuf,
    pub durability: Durability,
}

impl ServerConfig {
    pub fn new(db: impl Into<PathBuf>) -> Self {
        Self {
            db: db.into(),
            durability: Durability::default(),
        }
    }
}

/// Opens the database (applying migrations) and serves the API on `listener` until `shutdown`
/// resolves; in-flight requests finish first.
pub async fn serve(
    listener: TcpListener,
    config: ServerConfig,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> anyhow::Result<()> {
    let db = Db::open(&config.db, config.durability).await?;
    let app = router(AppState::new(db.clone()));
    axum::serve(listener, app)
        .with_graceful_shutdown(shutdown)
        .await?;
    db.close().await;
    Ok(())
}
