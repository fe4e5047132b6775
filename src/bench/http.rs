//! `ubo bench http`: a load benchmark of the server on loopback.
//!
//! 1. Tell throughput: `tells` pending trials are stored directly, then `clients` concurrent
//!    HTTP clients tell them all; throughput = tells / wall time of the telling.
//! 2. Ask overhead: a 3-D study with the default (paper) settings gets `observations` imported
//!    trials; then each of `asks` timed asks is followed by an abandoning tell, so every ask sees
//!    the same n. The server reports the engine's time in `Server-Timing`; the added latency is
//!    the client's round trip minus that.
//!
//! `--db postgres://...` runs it on PostgreSQL, and `--replicas N` with N servers (each its own
//! pool and engine pool, in this process) on that one database: tells and asks go round-robin
//! to the servers, so with two every ask lands on a server whose engine the other moved on.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use serde::Serialize;
use tokio::net::TcpListener;
use ubo_client::Client;

use crate::cli::DurabilityArg;
use crate::http::{AppState, router};
use crate::storage::{AskedTrial, Db, Location};
use crate::study::TrialOrigin;
use crate::wire;

/// Options of the HTTP benchmark.
#[derive(Debug, Clone, clap::Args)]
pub struct HttpBenchArgs {
    /// Tells to time.
    #[arg(long, default_value_t = 5000)]
    pub tells: usize,
    /// Concurrent HTTP clients telling.
    #[arg(long, default_value_t = 16)]
    pub clients: usize,
    /// Observations in the model while asks are timed.
    #[arg(long, default_value_t = 160)]
    pub observations: usize,
    /// Asks to time (after one untimed warm-up ask, which runs the MCMC burn-in).
    #[arg(long, default_value_t = 20)]
    pub asks: usize,
    #[arg(long, value_enum, default_value_t = DurabilityArg::Process)]
    pub durability: DurabilityArg,
    /// The database: a PostgreSQL URL (its studies are left in it), or by default a SQLite
    /// file in a temporary directory.
    #[arg(long)]
    pub db: Option<Location>,
    /// Servers on the database (PostgreSQL only for more than one).
    #[arg(long, default_value_t = 1)]
    pub replicas: usize,
    /// Also write the JSON report to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// Quantiles of a set of durations, in milliseconds.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub median_ms: f64,
    pub p95_ms: f64,
    pub mean_ms: f64,
}

impl Summary {
    fn of(durations: &[Duration]) -> Self {
        let mut ms: Vec<f64> = durations.iter().map(|d| d.as_secs_f64() * 1e3).collect();
        ms.sort_by(f64::total_cmp);
        let at = |q: f64| ms[((ms.len() - 1) as f64 * q).round() as usize];
        Self {
            median_ms: at(0.5),
            p95_ms: at(0.95),
            mean_ms: ms.iter().sum::<f64>() / ms.len() as f64,
        }
    }
}

/// The benchmark's results.
#[derive(Debug, Clone, Serialize)]
pub struct HttpBenchReport {
    pub backend: String,
    pub replicas: usize,
    pub durability: String,
    pub clients: usize,
    pub tells: usize,
    pub tells_per_second: f64,
    pub tell_latency: Summary,
    pub observations: usize,
    pub asks: usize,
    pub ask_round_trip: Summary,
    pub ask_engine: Summary,
    pub ask_added: Summary,
}

/// Runs the benchmark and prints a table and the JSON report.
pub async fn run(args: HttpBenchArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.tells > 0 && args.clients > 0 && args.asks > 0 && args.replicas > 0,
        "counts must be positive"
    );
    let dir = std::env::temp_dir().join(format!("ubo-bench-{}", std::process::id()));
    let location = match &args.db {
        Some(location) => location.clone(),
        None => {
            std::fs::create_dir_all(&dir)?;
            Location::Sqlite(dir.join("bench.db"))
        }
    };
    anyhow::ensure!(
        args.replicas == 1 || matches!(location, Location::Postgres(_)),
        "SQLite is one server per database file: --replicas needs --db postgres://..."
    );
    let result = run_in(&args, &location).await;
    let _ = std::fs::remove_dir_all(&dir);
    let report = result?;
    print_table(&report);
    let json = serde_json::to_string_pretty(&report)?;
    println!("{json}");
    if let Some(path) = &args.json {
        std::fs::write(path, format!("{json}\n"))?;
    }
    Ok(())
}

async fn run_in(args: &HttpBenchArgs, location: &Location) -> anyhow::Result<HttpBenchReport> {
    let mut dbs = Vec::new();
    let mut servers = Vec::new();
    let mut clients = Vec::new();
    for _ in 0..args.replicas {
        let db = Db::open(location, args.durability.into()).await?;
        let listener = TcpListener::bind("127.0.0.1:0").await?;
        let base = format!("http://{}", listener.local_addr()?);
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let server = tokio::spawn(
            axum::serve(listener, router(AppState::new(db.clone())))
                .with_graceful_shutdown(async {
                    let _ = stopped.await;
                })
                .into_future(),
        );
        clients.push(Client::new(base)?);
        servers.push((stop, server));
        dbs.push(db);
    }
    let (tells_per_second, tell_latency) = bench_tells(args, &dbs[0], &clients).await?;
    let (round_trip, engine) = bench_asks(args, &clients).await?;
    let added: Vec<Duration> = round_trip
        .iter()
        .zip(&engine)
        .map(|(r, e)| r.saturating_sub(*e))
        .collect();
    for (stop, server) in servers {
        let _ = stop.send(());
        server.await??;
    }
    for db in dbs {
        db.close().await;
    }
    Ok(HttpBenchReport {
        backend: location.backend().to_owned(),
        replicas: args.replicas,
        durability: format!("{:?}", args.durability).to_lowercase(),
        clients: args.clients,
        tells: args.tells,
        tells_per_second,
        tell_latency: Summary::of(&tell_latency),
        observations: args.observations,
        asks: args.asks,
        ask_round_trip: Summary::of(&round_trip),
        ask_engine: Summary::of(&engine),
        ask_added: Summary::of(&added),
    })
}

fn study_request(name: &str, dims: usize, initial_design: u32) -> wire::StudyCreate {
    wire::StudyCreate {
        strategy: Some(wire::Strategy::Ubo),
        initial_design: Some(initial_design),
        seed: Some(1),
        ..wire::StudyCreate::new(
            name,
            (0..dims)
                .map(|i| wire::ParameterSpec {
                    name: format!("x{i}"),
                    low: 0.0,
                    high: 1.0,
                })
                .collect(),
        )
    }
}

/// A smooth test function on [0, 1]^d.
fn objective(x: &[f64]) -> f64 {
    x.iter()
        .enumerate()
        .map(|(i, v)| (3.0 * v + i as f64).sin() * (-(v - 0.4).powi(2)).exp())
        .sum()
}

/// A deterministic low-discrepancy point (additive recurrence), for trials the bench makes up.
fn point(i: usize, dims: usize) -> Vec<f64> {
    const ALPHAS: [f64; 4] = [
        0.618_033_988_7,
        0.754_877_666_2,
        0.569_840_290_9,
        0.445_041_867_9,
    ];
    (0..dims)
        .map(|d| ((i as f64 + 0.5) * ALPHAS[d % ALPHAS.len()]).fract())
        .collect()
}

async fn bench_tells(
    args: &HttpBenchArgs,
    db: &Db,
    clients: &[Client],
) -> anyhow::Result<(f64, Vec<Duration>)> {
    let study = clients[0]
        .create_study(&study_request("bench-tell", 3, 20))
        .await?;
    let pending: Vec<AskedTrial> = (0..args.tells)
        .map(|i| AskedTrial {
            origin: TrialOrigin::Acquisition,
            design_index: None,
            point: point(i, 3),
        })
        .collect();
    let mut ids = Vec::with_capacity(args.tells);
    for chunk in pending.chunks(500) {
        let lock = db.lock_study(study.id).await?;
        let stored = db.insert_asked(lock, None, chunk, 3600, None).await?;
        ids.extend(stored.into_iter().map(|t| (t.id, objective(&t.point))));
    }
    let ids = Arc::new(ids);
    let next = Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let start = Instant::now();
    let workers: Vec<_> = (0..args.clients)
        .map(|w| {
            let client = clients[w % clients.len()].clone();
            let (ids, next) = (ids.clone(), next.clone());
            tokio::spawn(async move {
                let mut latencies = Vec::new();
                loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some(&(trial, value)) = ids.get(i) else {
                        return anyhow::Ok(latencies);
                    };
                    let sent = Instant::now();
                    client
                        .tell(study.id, trial, wire::Outcome::Quality { value })
                        .await?;
                    latencies.push(sent.elapsed());
                }
            })
        })
        .collect();
    let mut latencies = Vec::with_capacity(args.tells);
    for worker in workers {
        latencies.extend(worker.await??);
    }
    let elapsed = start.elapsed();
    Ok((args.tells as f64 / elapsed.as_secs_f64(), latencies))
}

async fn bench_asks(
    args: &HttpBenchArgs,
    clients: &[Client],
) -> anyhow::Result<(Vec<Duration>, Vec<Duration>)> {
    let client = &clients[0];
    let study = client
        .create_study(&study_request("bench-ask", 3, 0))
        .await?;
    for i in 0..args.observations {
        let x = point(i, 3);
        let request = wire::ImportRequest {
            parameters: (0..3).map(|d| (format!("x{d}"), x[d])).collect(),
            outcome: wire::Outcome::Quality {
                value: objective(&x),
            },
        };
        client.import(study.id, &request).await?;
    }
    let mut round_trips = Vec::with_capacity(args.asks);
    let mut engine = Vec::with_capacity(args.asks);
    for i in 0..=args.asks {
        // Round-robin: with two servers each ask finds its engine moved on by the other.
        let client = &clients[i % clients.len()];
        let sent = Instant::now();
        let (asked, engine_time) = client
            .ask_timed(study.id, &wire::AskRequest::default())
            .await?;
        let round_trip = sent.elapsed();
        if i > 0 {
            round_trips.push(round_trip);
            engine.push(engine_time.unwrap_or_default());
        }
        // Abandoned, so that every ask sees the same data.
        for trial in &asked.trials {
            client
                .tell(study.id, trial.id, wire::Outcome::Abandoned {})
                .await?;
        }
    }
    Ok((round_trips, engine))
}

fn print_table(r: &HttpBenchReport) {
    println!(
        "ubo bench http (loopback, {} x{}, durability {})",
        r.backend, r.replicas, r.durability
    );
    println!(
        "{:<44} {:>10} {:>10} {:>10}",
        "measure", "median", "p95", "mean"
    );
    let row = |name: &str, s: &Summary| {
        println!(
            "{:<44} {:>8.3}ms {:>8.3}ms {:>8.3}ms",
            name, s.median_ms, s.p95_ms, s.mean_ms
        );
    };
    row(
        &format!("tell latency ({} clients)", r.clients),
        &r.tell_latency,
    );
    row(
        &format!("ask round trip (n = {})", r.observations),
        &r.ask_round_trip,
    );
    row("  of which engine (Server-Timing)", &r.ask_engine);
    row("  added by HTTP + storage", &r.ask_added);
    println!(
        "tell throughput: {:.0} tells/s ({} tells, {} clients)",
        r.tells_per_second, r.tells, r.clients
    );
}
