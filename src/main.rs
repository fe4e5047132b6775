use std::path::PathBuf;

use clap::{Parser, Subcommand};
use tracing_subscriber::EnvFilter;

use ubo::cli::DurabilityArg;
use ubo::http::ServerConfig;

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
        /// SQLite database file; created, and migrated, at start.
        #[arg(long, env = "UBO_DB", default_value = "./ubo.db")]
        db: PathBuf,
        /// `process`: a told result survives the server being killed (SQLite synchronous=NORMAL);
        /// `power`: it also survives a power loss (synchronous=FULL, an fsync per commit).
        #[arg(long, env = "UBO_DURABILITY", value_enum, default_value_t = DurabilityArg::Process)]
        durability: DurabilityArg,
    },
    /// Benchmarks.
    Bench {
        #[command(subcommand)]
        bench: Bench,
    },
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
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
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

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    init_logging(cli.log_format);
    match cli.command {
        Command::Serve {
            addr,
            db,
            durability,
        } => {
            let listener = tokio::net::TcpListener::bind(&addr).await?;
            tracing::info!(addr = %listener.local_addr()?, db = %db.display(), ?durability, "listening");
            let config = ServerConfig {
                db,
                durability: durability.into(),
            };
            ubo::http::serve(listener, config, shutdown_signal()).await?;
        }
        Command::Bench { bench } => match bench {
            Bench::Http(args) => ubo::bench::http::run(args).await?,
            Bench::Engine(args) => {
                let report = tokio::task::spawn_blocking(move || {
                    let report = ubo::bench::engine::run(&args);
                    (report, args.json)
                })
                .await?;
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
