use clap::{Parser, Subcommand};
use tracing_subscriber::EnvFilter;

use ubo::cli::DurabilityArg;
use ubo::http::{ConnectionLimits, RequestLimits, ServerConfig};
use ubo::storage::Location;

#[derive(Parser)]
#[command(
    name = "ubo",
    version,
    about = "Unscented Bayesian optimisation ask/tell server"
)]
struct Cli {
    /// Log format on stderr.
    #[arg(long, env = "UBO_LOG_FORMAT", value_enum, default_value_t = LogFormat::Text, global = true)]
    log_format: LogFormat,
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum LogFormat {
    Text,
    Json,
}

#[derive(Subcommand)]
enum Command {
    /// Run the HTTP server.
    Serve {
        /// Address to listen on.
        #[arg(long, env = "UBO_ADDR", default_value = "127.0.0.1:8080")]
        addr: String,
        /// The database: a SQLite file (a path or sqlite:PATH; created, and migrated, at start)
        /// or a PostgreSQL URL (postgres://user:password@host:port/database; migrated at start;
        /// any number of servers may share it).
        #[arg(
            long,
            env = "UBO_DB",
            hide_env_values = true,
            default_value = "./ubo.db"
        )]
        db: Location,
        /// `process`: a told result survives the server being killed (SQLite synchronous=NORMAL;
        /// on PostgreSQL the database server's synchronous_commit); `power`: it also survives a
        /// power loss (SQLite synchronous=FULL, an fsync per commit; PostgreSQL
        /// synchronous_commit=on).
        #[arg(long, env = "UBO_DURABILITY", value_enum, default_value_t = DurabilityArg::Process)]
        durability: DurabilityArg,
        #[command(flatten)]
        limits: Limits,
        #[command(flatten)]
        auth: Auth,
    },
    /// API tokens, in the server's database.
    Token {
        /// The server's database: a SQLite file or a PostgreSQL URL.
        #[arg(
            long,
            env = "UBO_DB",
            hide_env_values = true,
            default_value = "./ubo.db",
            global = true
        )]
        db: Location,
        #[command(subcommand)]
        command: TokenCommand,
    },
    /// Benchmarks.
    Bench {
        #[command(subcommand)]
        bench: Bench,
    },
}

/// Who needs a token.
#[derive(clap::Args)]
struct Auth {
    /// An admin token (ubo_ and 43 characters) made at start if the database does not hold it
    /// yet, so that a deployment can hand the same secret to the server and its clients.
    #[arg(long, env = "UBO_BOOTSTRAP_TOKEN", hide_env_values = true)]
    bootstrap_token: Option<String>,
    /// Serve on a non-loopback address with no API token: anyone who can reach the port can
    /// read, tell and delete every study.
    #[arg(long)]
    dangerously_allow_anyone: bool,
}

#[derive(Subcommand)]
enum TokenCommand {
    /// Makes a token and prints it, once (the database keeps only its hash).
    Create {
        /// read (GETs and predict), write (also ask, tell, heartbeat, import) or admin (also
        /// create and delete studies and tokens).
        #[arg(long, value_parser = ["read", "write", "admin"])]
        scope: String,
        /// Who or what it is for.
        #[arg(long, default_value = "token")]
        name: String,
    },
    /// Lists the tokens (never their secrets).
    List,
    /// Revokes a token: calls with it answer 401 from then on.
    Revoke {
        /// The token's id (see `ubo token list`).
        id: i64,
    },
}

/// Who may call and how long anything may take.
#[derive(clap::Args)]
struct Limits {
    /// A host name the server answers to (repeatable). On a loopback address it answers to
    /// localhost, 127.0.0.1 and [::1] (and these), against DNS rebinding; elsewhere, given
    /// any, only to these.
    #[arg(
        long = "allowed-host",
        env = "UBO_ALLOWED_HOSTS",
        value_delimiter = ','
    )]
    allowed_hosts: Vec<String>,
    /// A web origin (scheme://host[:port]) whose pages may call the API from a browser
    /// (repeatable); by default cross-origin calls are refused.
    #[arg(long = "cors-origin", env = "UBO_CORS_ORIGINS", value_delimiter = ',')]
    cors_origins: Vec<String>,
    /// Seconds a client has to send a request's headers.
    #[arg(long, env = "UBO_HEADER_TIMEOUT", default_value_t = 10.0)]
    header_timeout: f64,
    /// Seconds a client has to send a request's body.
    #[arg(long, env = "UBO_BODY_TIMEOUT", default_value_t = 30.0)]
    body_timeout: f64,
    /// Seconds within which every request is answered (else 503 answer-timeout); an engine call
    /// stops by it too.
    #[arg(long, env = "UBO_REQUEST_TIMEOUT", default_value_t = 300.0)]
    request_timeout: f64,
    /// Seconds one engine call (the suggestions of an ask, a refit for best or predict) may
    /// run; past it the call stops and the request answers 503 engine-timeout.
    #[arg(long, env = "UBO_ENGINE_TIMEOUT", default_value_t = 120.0)]
    engine_timeout: f64,
    /// Connections served at once; more wait in the listen queue.
    #[arg(long, env = "UBO_MAX_CONNECTIONS", default_value_t = 512)]
    max_connections: usize,
}

/// Seconds as a duration (at least a millisecond, at most a day).
fn seconds(s: f64) -> std::time::Duration {
    std::time::Duration::from_secs_f64(if s.is_finite() {
        s.clamp(1e-3, 86_400.0)
    } else {
        1.0
    })
}

#[derive(Subcommand)]
enum Bench {
    /// HTTP load benchmark on loopback: tell throughput and the latency an ask adds to the
    /// engine.
    Http(ubo::bench::http::HttpBenchArgs),
    /// Engine benchmark: the time of one full suggestion (hyperparameter update plus
    /// acquisition maximisation) for d = 3 at growing observation counts.
    Engine(ubo::bench::engine::EngineBenchArgs),
}

fn init_logging(format: LogFormat) {
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    // A span's close is logged with its busy time: at debug level for target ubo::engine, the
    // stages of every suggestion (see ubo::study::engine::stage).
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_span_events(tracing_subscriber::fmt::format::FmtSpan::CLOSE)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()));
    match format {
        LogFormat::Text => builder.init(),
        LogFormat::Json => builder.json().init(),
    }
}

/// Resolves on SIGINT or SIGTERM.
async fn shutdown_signal() {
    let interrupt = tokio::signal::ctrl_c();
    #[cfg(unix)]
    {
        let mut terminate =
            tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
                .expect("install the SIGTERM handler");
        tokio::select! {
            _ = interrupt => {}
            _ = terminate.recv() => {}
        }
    }
    #[cfg(not(unix))]
    let _ = interrupt.await;
    tracing::info!("shutting down");
}

/// `ubo token ...`.
async fn token(db: &Location, command: TokenCommand) -> anyhow::Result<()> {
    let db = ubo::storage::Db::open(db, ubo::storage::Durability::Process).await?;
    match command {
        TokenCommand::Create { scope, name } => {
            let scope = ubo::tokens::Scope::parse(&scope).expect("clap checked the scope");
            let token = ubo::tokens::generate();
            let record = db.create_token(&name, scope, &token.hash).await?;
            eprintln!(
                "token {} ('{}', {} scope); its secret, shown this once:",
                record.id,
                record.name,
                scope.as_str()
            );
            println!("{}", token.secret);
        }
        TokenCommand::List => {
            println!(
                "{:>4}  {:<6}  {:<24}  {:<24}  name",
                "id", "scope", "created", "revoked"
            );
            for t in db.tokens().await? {
                println!(
                    "{:>4}  {:<6}  {:<24}  {:<24}  {}",
                    t.id,
                    t.scope.as_str(),
                    t.created_at,
                    t.revoked_at.as_deref().unwrap_or("-"),
                    t.name
                );
            }
        }
        TokenCommand::Revoke { id } => match db.revoke_token(id).await? {
            Some(t) => eprintln!("token {} ('{}') revoked", t.id, t.name),
            None => anyhow::bail!("there is no token {id}"),
        },
    }
    db.close().await;
    Ok(())
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    init_logging(cli.log_format);
    match cli.command {
        Command::Serve {
            addr,
            db,
            durability,
            limits,
            auth,
        } => {
            let listener = tokio::net::TcpListener::bind(&addr).await?;
            let loopback = listener.local_addr()?.ip().is_loopback();
            let config = ServerConfig {
                durability: durability.into(),
                allowed_hosts: limits.allowed_hosts,
                cors_origins: limits.cors_origins,
                connections: ConnectionLimits {
                    header_read_timeout: seconds(limits.header_timeout),
                    max_connections: limits.max_connections.max(1),
                    ..ConnectionLimits::default()
                },
                requests: RequestLimits {
                    body_read_timeout: seconds(limits.body_timeout),
                    request_timeout: seconds(limits.request_timeout),
                },
                engine_timeout: seconds(limits.engine_timeout),
                open_without_tokens: loopback || auth.dangerously_allow_anyone,
                bootstrap_token: auth.bootstrap_token,
                ..ServerConfig::new(db)
            };
            ubo::http::serve(listener, config, shutdown_signal()).await?;
        }
        Command::Token { db, command } => token(&db, command).await?,
        Command::Bench { bench } => match bench {
            Bench::Http(args) => ubo::bench::http::run(args).await?,
            Bench::Engine(args) => {
                use ubo::bench::engine::BenchData;
                let data = match (&args.db, args.study) {
                    (Some(db), Some(study)) => BenchData::stored(db, study).await?,
                    _ => BenchData::synthetic(&args)?,
                };
                let report = tokio::task::spawn_blocking(move || {
                    ubo::bench::engine::run(&args, &data).map(|report| (report, args.json))
                })
                .await??;
                ubo::bench::engine::print(&report.0);
                if let Some(path) = report.1 {
                    std::fs::write(path, serde_json::to_string_pretty(&report.0)?)?;
                }
                println!("{}", serde_json::to_string(&report.0)?);
            }
        },
    }
    Ok(())
}
