//! A throwaway PostgreSQL server for the tests: one per test binary, started on first use
//! (initdb into a temporary directory, then pg_ctl start on a free loopback port, with fsync
//! off), as `nobody` when the tests run as root (PostgreSQL refuses root). A watchdog process
//! stops it and removes its directory once the test binary has exited, however it exits.
//! Every test server gets a database of its own in it.
//!
//! The binaries come from `UBO_TEST_PG_BIN`, else from `PATH` (`initdb` and `pg_ctl`), else
//! from the newest `/usr/lib/postgresql/*/bin` (Debian's `postgresql` package). Without them
//! the PostgreSQL variants of the tests print why and pass, unless `UBO_TEST_REQUIRE_PG=1`.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicUsize, Ordering};

use sqlx::Connection;

/// A running server.
pub struct Cluster {
    /// `postgres://ubo@127.0.0.1:PORT`, without a database.
    pub base: String,
}

static CLUSTER: OnceLock<Result<Cluster, String>> = OnceLock::new();

/// The server of this test binary, started on first use, or why there is none.
pub fn cluster() -> Result<&'static Cluster, &'static str> {
    CLUSTER.get_or_init(start).as_ref().map_err(|e| e.as_str())
}

/// Where initdb and pg_ctl are.
fn bin_dir() -> Option<PathBuf> {
    let has_both = |dir: &Path| dir.join("initdb").is_file() && dir.join("pg_ctl").is_file();
    if let Some(dir) = std::env::var_os("UBO_TEST_PG_BIN") {
        return Some(PathBuf::from(dir)).filter(|d| has_both(d));
    }
    if let Some(path) = std::env::var_os("PATH")
        && let Some(dir) = std::env::split_paths(&path).find(|d| has_both(d))
    {
        return Some(dir);
    }
    let mut versions: Vec<(u32, PathBuf)> = std::fs::read_dir("/usr/lib/postgresql")
        .ok()?
        .filter_map(|e| {
            let e = e.ok()?;
            let version = e.file_name().to_str()?.parse().ok()?;
            Some((version, e.path().join("bin")))
        })
        .filter(|(_, bin)| has_both(bin))
        .collect();
    versions.sort();
    versions.pop().map(|(_, bin)| bin)
}

fn running_as_root() -> bool {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            let line = s.lines().find(|l| l.starts_with("Uid:"))?.to_owned();
            line.split_whitespace().nth(2).map(|uid| uid == "0")
        })
        .unwrap_or(false)
}

/// `program` run as the server's user: `nobody` under root, else the current user.
fn as_server_user(program: &Path, root: bool) -> Command {
    if root {
        let mut command = Command::new("runuser");
        command.args(["-u", "nobody", "--"]).arg(program);
        command
    } else {
        Command::new(program)
    }
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

fn start() -> Result<Cluster, String> {
    let bin = bin_dir().ok_or(
        "PostgreSQL not found: no initdb and pg_ctl on PATH, in UBO_TEST_PG_BIN or under \
         /usr/lib/postgresql/*/bin (on Debian: apt-get install postgresql)",
    )?;
    let root = running_as_root();
    let stamp = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos();
    let dir = std::env::temp_dir().join(format!("ubo-test-pg-{}-{stamp}", std::process::id()));
    std::fs::create_dir(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let fail = |what: &str, out: std::io::Result<std::process::Output>| -> String {
        match out {
            Ok(out) => format!(
                "{what} failed: {}{}",
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            ),
            Err(e) => format!("{what} could not run: {e}"),
        }
    };
    if root {
        let out = Command::new("chown").arg("nobody").arg(&dir).output();
        if !out.as_ref().is_ok_and(|o| o.status.success()) {
            return Err(fail("chown nobody", out));
        }
    }
    let data = dir.join("data");
    let out = as_server_user(&bin.join("initdb"), root)
        .current_dir(&dir)
        .arg("-D")
        .arg(&data)
        .args([
            "-A",
            "trust",
            "-U",
            "ubo",
            "-E",
            "UTF8",
            "--locale=C.UTF-8",
            "--no-sync",
        ])
        .output();
    if !out.as_ref().is_ok_and(|o| o.status.success()) {
        return Err(fail("initdb", out));
    }
    // The watchdog: once this process is gone, stop the server and remove its directory.
    let stop_as = if root { "runuser -u nobody --" } else { "" };
    let script = format!(
        "while kill -0 {pid} 2>/dev/null; do sleep 0.5; done; \
         {stop_as} '{pg_ctl}' -D '{data}' -m immediate -w stop >/dev/null 2>&1; rm -rf '{dir}'",
        pid = std::process::id(),
        pg_ctl = bin.join("pg_ctl").display(),
        data = data.display(),
        dir = dir.display(),
    );
    let mut last = String::new();
    for _ in 0..3 {
        let port = free_port();
        let options = format!(
            "-p {port} -k {} -c listen_addresses=127.0.0.1 -c fsync=off \
             -c synchronous_commit=off -c full_page_writes=off -c max_connections=400",
            dir.display()
        );
        let out = as_server_user(&bin.join("pg_ctl"), root)
            .current_dir(&dir)
            .arg("-D")
            .arg(&data)
            .arg("-l")
            .arg(dir.join("server.log"))
            .args(["-w", "-t", "30", "-o", &options, "start"])
            .stdin(Stdio::null())
            .output();
        if out.as_ref().is_ok_and(|o| o.status.success()) {
            use std::os::unix::process::CommandExt;
            Command::new("sh")
                .args(["-c", &script])
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .process_group(0)
                .spawn()
                .map_err(|e| format!("the watchdog could not start: {e}"))?;
            return Ok(Cluster {
                base: format!("postgres://ubo@127.0.0.1:{port}"),
            });
        }
        last = fail("pg_ctl start", out);
        last.push_str(&std::fs::read_to_string(dir.join("server.log")).unwrap_or_default());
    }
    let _ = std::fs::remove_dir_all(&dir);
    Err(last)
}

/// A new empty database on the server: its URL.
pub async fn fresh_database(cluster: &Cluster) -> String {
    static NEXT: AtomicUsize = AtomicUsize::new(0);
    let name = format!("t{}", NEXT.fetch_add(1, Ordering::Relaxed));
    let mut admin = sqlx::PgConnection::connect(&format!("{}/postgres", cluster.base))
        .await
        .expect("connect to the test PostgreSQL");
    sqlx::query(sqlx::AssertSqlSafe(format!("CREATE DATABASE {name}")))
        .execute(&mut admin)
        .await
        .expect("CREATE DATABASE");
    admin.close().await.ok();
    format!("{}/{name}", cluster.base)
}
