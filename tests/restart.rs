//! The `ubo` binary killed with SIGKILL in the middle of a study and started again on the same
//! database: nothing told is lost, and the study continues exactly as if it had not stopped.
//! And what else reads the database a server left: the migrations of an old schema, and
//! `ubo bench engine --db`.

#[macro_use]
mod common;

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use common::{Backend, Binary};
use serde_json::{Value, json};
use ubo::wire::{AskResponse, Id, Page, Study, Trial, TrialState};

/// Asks and tells `n` trials of a study, returning their points.
async fn run(server: &Binary, study: Id, n: usize) -> Vec<Vec<f64>> {
    let mut points = Vec::new();
    for _ in 0..n {
        let asked: AskResponse = server
            .post(&format!("/v1/studies/{study}/ask"), json!({}))
            .await;
        let trial = &asked.trials[0];
        let path = format!("/v1/studies/{study}/trials/{}/tell", trial.id);
        let outcome = json!({"outcome": {"kind": "quality", "value": objective(&trial.unit)}});
        let _: Trial = server.post(&path, outcome).await;
        points.push(trial.unit.clone());
    }
    points
}

fn objective(x: &[f64]) -> f64 {
    (6.0 * x[0]).sin() + (-(x[1] - 0.3).powi(2) * 8.0).exp()
}

fn study_body(name: &str) -> Value {
    json!({
        "name": name,
        "parameters": [{"name": "a", "low": -1, "high": 1}, {"name": "b", "low": 0, "high": 2}],
        "initial_design": 4,
        // A short MCMC chain: the restarted engine must pick it up where it stopped.
        "hyperparameters": {"mode": "mcmc", "particles": 3, "burn_in": 20, "sweeps": 2},
        "seed": 42
    })
}

on_both_backends!(a_killed_server_loses_nothing_and_continues_the_study, #[tokio::test]);

async fn a_killed_server_loses_nothing_and_continues_the_study(backend: Backend) {
    let dir = tempfile::tempdir().unwrap();
    let db = backend.fresh_db(dir.path()).await;

    let first = Binary::start(&db, &[]).await;
    let reference: Study = first.post("/v1/studies", study_body("uninterrupted")).await;
    let interrupted: Study = first.post("/v1/studies", study_body("interrupted")).await;
    // The reference study makes the same calls without a restart in between.
    let mut expected = run(&first, reference.id, 6).await;
    let reference_held: AskResponse = first
        .post(
            &format!("/v1/studies/{}/ask", reference.id),
            json!({"client_id": "arm"}),
        )
        .await;
    let path = format!(
        "/v1/studies/{}/trials/{}/tell",
        reference.id, reference_held.trials[0].id
    );
    let _: Trial = first
        .post(&path, json!({"outcome": {"kind": "abandoned"}}))
        .await;
    expected.push(reference_held.trials[0].unit.clone());
    expected.extend(run(&first, reference.id, 3).await);

    let mut points = run(&first, interrupted.id, 6).await;
    // One more trial asked and left pending when the server dies.
    let held: AskResponse = first
        .post(
            &format!("/v1/studies/{}/ask", interrupted.id),
            json!({"client_id": "arm"}),
        )
        .await;
    first.kill();

    let second = Binary::start(&db, &[]).await;
    let study: Study = second.get(&format!("/v1/studies/{}", interrupted.id)).await;
    assert_eq!(
        (
            study.progress.completed,
            study.progress.pending,
            study.progress.asked
        ),
        (6, 1, 7)
    );
    let trials: Page<Trial> = second
        .get(&format!("/v1/studies/{}/trials", interrupted.id))
        .await;
    for (trial, point) in trials.items.iter().zip(&points) {
        assert_eq!(&trial.unit, point);
        assert_eq!(trial.target, Some(objective(point)), "trial {}", trial.id);
    }
    // The pending trial survived too, and its client gets it back.
    let resumed: AskResponse = second
        .post(
            &format!("/v1/studies/{}/ask", interrupted.id),
            json!({"client_id": "arm"}),
        )
        .await;
    assert!(resumed.resumed);
    assert_eq!(resumed.trials, held.trials);
    let path = format!(
        "/v1/studies/{}/trials/{}/tell",
        interrupted.id, held.trials[0].id
    );
    let abandoned: Trial = second
        .post(&path, json!({"outcome": {"kind": "abandoned"}}))
        .await;
    assert_eq!(abandoned.state, TrialState::Abandoned);

    points.push(held.trials[0].unit.clone());
    points.extend(run(&second, interrupted.id, 3).await);
    let study: Study = second.get(&format!("/v1/studies/{}", interrupted.id)).await;
    assert_eq!((study.progress.completed, study.progress.asked), (9, 10));
    // After the restart the study goes on bit for bit as the one that never stopped: the engine
    // was rebuilt from the stored settings, chain state and observations.
    assert_eq!(points, expected);
    second.kill();
}

on_both_backends!(a_study_from_the_first_schema_survives_the_migrations, #[tokio::test]);

/// A database as the first release of each backend's schema left it (its first migration only)
/// with a study in that release's settings and five told trials, served by today's binary: the
/// later migrations give the study the settings its behaviour had (each field they added at the
/// value of the behaviour before it), its trials come back bit for bit, and the study goes on.
async fn a_study_from_the_first_schema_survives_the_migrations(backend: Backend) {
    let dir = tempfile::tempdir().unwrap();
    let db = backend.fresh_db(dir.path()).await;
    let points = [
        [0.1, 0.2],
        [0.8, 0.3],
        [0.4, 0.9],
        [1.0 / 3.0, 0.6],
        [0.25, 0.75],
    ];
    let expected = match backend {
        // SQLite's 0001 predates every setting of the issue-12 work (migrations 0002, 0005).
        Backend::Sqlite => json!({
            "sigma_points": "unclipped",
            "min_separation": 0.0,
            "stagnation_jump": 0,
            "collision_penalty": {"enabled": true, "lambda": 0.1, "scale": "absolute"},
            "prior_mean_depth": 0.0,
            "seed": 7,
        }),
        // PostgreSQL's 0001 came later: only the prior mean (0002) is new to it.
        Backend::Postgres => json!({
            "sigma_points": "clipped",
            "min_separation": 0.5,
            "stagnation_jump": 20,
            "collision_penalty": {"enabled": true, "lambda": 0.1, "scale": "qualities"},
            "prior_mean_depth": 0.0,
            "seed": 7,
        }),
    };
    write_first_schema(backend, &db, dir.path(), &points).await;

    let server = Binary::start(&db, &[]).await;
    let study: Study = server.get("/v1/studies/1").await;
    let settings = serde_json::to_value(&study.settings).unwrap();
    for (key, value) in expected.as_object().unwrap() {
        assert_eq!(&settings[key], value, "setting {key}: {settings}");
    }
    assert_eq!(study.progress.completed, points.len() as u64);
    let trials: Page<Trial> = server.get("/v1/studies/1/trials").await;
    assert_eq!(trials.items.len(), points.len());
    for (trial, point) in trials.items.iter().zip(&points) {
        assert_eq!(trial.unit, point.to_vec());
        assert_eq!(trial.target, Some(objective(point)), "trial {}", trial.id);
    }
    let more = run(&server, study.id, 3).await;
    assert!(more.iter().all(|p| !points.iter().any(|q| q[..] == p[..])));
    let study: Study = server.get("/v1/studies/1").await;
    assert_eq!(study.progress.completed, points.len() as u64 + 3);
    server.kill();
}

/// Builds `db` with only the first migration of the backend's schema and stores in it, as that
/// release did, a study in that release's settings and `points` told with [`objective`].
async fn write_first_schema(backend: Backend, db: &str, dir: &Path, points: &[[f64; 2]]) {
    let (folder, first, settings) = match backend {
        Backend::Sqlite => (
            "sqlite",
            "0001_studies_and_trials.sql",
            r#"{"strategy":"ubo","input_noise":[0.03,0.03],"sigma_point_k":1.0,"initial_design":4,"observation_noise":0.0001,"collision_penalty":{"enabled":true,"lambda":0.1},"hyperparameters":{"mode":"mcmc","particles":3,"burn_in":20,"sweeps":1},"seed":7}"#,
        ),
        Backend::Postgres => (
            "postgres",
            "0001_schema.sql",
            r#"{"strategy":"ubo","input_noise":[0.03,0.03],"sigma_point_k":1.0,"sigma_points":"clipped","initial_design":4,"observation_noise":0.0001,"collision_penalty":{"enabled":true,"lambda":0.1,"scale":"qualities"},"hyperparameters":{"mode":"mcmc","particles":3,"burn_in":20,"sweeps":1},"min_separation":0.5,"stagnation_jump":20,"seed":7}"#,
        ),
    };
    let migrations = dir.join("first-migration");
    std::fs::create_dir(&migrations).unwrap();
    let source = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("migrations")
        .join(folder);
    std::fs::copy(source.join(first), migrations.join(first)).unwrap();
    let migrator = sqlx::migrate::Migrator::new(migrations.as_path())
        .await
        .unwrap();
    match backend {
        Backend::Sqlite => {
            let options = sqlx::sqlite::SqliteConnectOptions::new()
                .filename(db)
                .create_if_missing(true);
            let pool = sqlx::SqlitePool::connect_with(options).await.unwrap();
            migrator.run(&pool).await.unwrap();
            store(&pool, settings, points).await;
            pool.close().await;
        }
        Backend::Postgres => {
            let pool = sqlx::PgPool::connect(db).await.unwrap();
            migrator.run(&pool).await.unwrap();
            store(&pool, settings, points).await;
            pool.close().await;
        }
    }
}

/// Inserts the study (two parameters on [0, 1]) and its trials, in SQL both backends take.
async fn store<DB>(pool: &sqlx::Pool<DB>, settings: &str, points: &[[f64; 2]])
where
    DB: sqlx::Database,
    for<'c> &'c sqlx::Pool<DB>: sqlx::Executor<'c, Database = DB>,
    DB::Arguments: sqlx::IntoArguments<DB>,
    for<'q> &'q str: sqlx::Encode<'q, DB> + sqlx::Type<DB>,
    for<'q> Vec<u8>: sqlx::Encode<'q, DB> + sqlx::Type<DB>,
    for<'q> f64: sqlx::Encode<'q, DB> + sqlx::Type<DB>,
{
    let parameters = r#"[{"name":"a","low":0.0,"high":1.0},{"name":"b","low":0.0,"high":1.0}]"#;
    sqlx::query("INSERT INTO studies (name, parameters, settings) VALUES ('first', $1, $2)")
        .bind(parameters)
        .bind(settings)
        .execute(pool)
        .await
        .unwrap();
    for p in points {
        // The stored format written out by hand (little-endian f64s), not by today's encoder:
        // the test pins what the old release wrote.
        let blob: Vec<u8> = p.iter().flat_map(|v| v.to_le_bytes()).collect();
        sqlx::query(
            "INSERT INTO trials (study_id, state, origin, point, outcome, quality, finished_at) \
             VALUES (1, 'completed', 'imported', $1, 'quality', $2, '2026-01-01T00:00:00.000Z')",
        )
        .bind(blob)
        .bind(objective(p))
        .execute(pool)
        .await
        .unwrap();
    }
}

#[tokio::test]
async fn sigterm_shuts_the_server_down_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("ubo.db");
    let mut server = Binary::start(&db, &[]).await;
    let created: Study = server.post("/v1/studies", study_body("term")).await;
    let status = Command::new("kill")
        .args(["-TERM", &server.pid().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let exit = exited_within(Duration::from_secs(5), || server.try_wait())
        .await
        .expect("ubo did not stop on SIGTERM");
    assert!(exit.success(), "{exit:?}");
    // The write-ahead log was checkpointed and the data is all in the database file.
    assert!(!dir.path().join("ubo.db-wal").exists());
    let again = Binary::start(&db, &[]).await;
    let study: Study = again.get(&format!("/v1/studies/{}", created.id)).await;
    assert_eq!(study.name, "term");
    again.kill();
}

on_both_backends!(a_stored_study_is_benchmarked_from_the_database_a_server_left, #[tokio::test]);

/// `ubo bench engine --db DB --study ID` times the study a server stored, on its own data and
/// settings, on either backend; a size beyond its data is refused with the reason.
async fn a_stored_study_is_benchmarked_from_the_database_a_server_left(backend: Backend) {
    let dir = tempfile::tempdir().unwrap();
    let db = backend.fresh_db(dir.path()).await;
    let server = Binary::start(&db, &[]).await;
    let study: Study = server.post("/v1/studies", study_body("stored")).await;
    run(&server, study.id, 8).await;
    server.kill();

    let id = study.id.to_string();
    let bench = |sizes: &str| {
        let args = ["bench", "engine", "--db", &db, "--study", &id];
        Command::new(env!("CARGO_BIN_EXE_ubo"))
            .args(args)
            .args(["--sizes", sizes, "--repeats", "2", "--threads", "1"])
            .output()
            .unwrap()
    };
    let timed = bench("6,8");
    let stderr = String::from_utf8_lossy(&timed.stderr);
    assert!(timed.status.success(), "{stderr}");
    let stdout = String::from_utf8(timed.stdout).unwrap();
    let report: Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    assert_eq!(report["data"], format!("study {id} of {db}"), "{stdout}");
    assert_eq!(
        (&report["dims"], &report["particles"]),
        (&json!(2), &json!(3))
    );
    let sizes: Vec<&Value> = report["results"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| &r["observations"])
        .collect();
    assert_eq!(sizes, [&json!(6), &json!(8)]);

    let beyond = bench("9");
    assert!(!beyond.status.success());
    let stderr = String::from_utf8_lossy(&beyond.stderr);
    assert!(stderr.contains("fewer than 9"), "{stderr}");
}

/// One server per SQLite file: a second `ubo serve` on a file another server is serving
/// refuses to start (two would hand out the same trials) and the first serves on; once the
/// first is killed, its lock is gone with it and a new server starts.
#[tokio::test]
async fn a_second_server_on_a_sqlite_file_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let db = Backend::Sqlite.fresh_db(dir.path()).await;
    let first = Binary::start(&db, &[]).await;
    let s: Study = first.post("/v1/studies", study_body("one server")).await;
    let refused = Command::new(env!("CARGO_BIN_EXE_ubo"))
        .args(["serve", "--addr", "127.0.0.1:0", "--db"])
        .arg(&db)
        .output()
        .unwrap();
    assert!(!refused.status.success());
    let message = String::from_utf8_lossy(&refused.stderr);
    assert!(
        message.contains("another ubo server is serving"),
        "{message}"
    );
    // Nor through a symlink to the file (the lock went by the path given: `alias.db.lock`).
    let alias = dir.path().join("alias.db");
    std::os::unix::fs::symlink(&db, &alias).unwrap();
    let mut through_link = Command::new(env!("CARGO_BIN_EXE_ubo"))
        .args(["serve", "--addr", "127.0.0.1:0", "--db"])
        .arg(&alias)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let exited = exited_within(Duration::from_secs(10), || through_link.try_wait()).await;
    if exited.is_none() {
        through_link.kill().unwrap();
        panic!("a second server started on the file through a symlink");
    }
    let mut message = String::new();
    std::io::Read::read_to_string(&mut through_link.stderr.take().unwrap(), &mut message).unwrap();
    assert!(
        message.contains("another ubo server is serving"),
        "{message}"
    );
    let _: Study = first.get(&format!("/v1/studies/{}", s.id)).await;
    first.kill();
    let second = Binary::start(&db, &[]).await;
    let _: Study = second.get(&format!("/v1/studies/{}", s.id)).await;
}

/// How a process ended, polled by `try_wait` every 25 ms for at most `limit`; none if it still
/// runs.
async fn exited_within(
    limit: Duration,
    mut try_wait: impl FnMut() -> std::io::Result<Option<std::process::ExitStatus>>,
) -> Option<std::process::ExitStatus> {
    let start = std::time::Instant::now();
    loop {
        if let Some(status) = try_wait().unwrap() {
            return Some(status);
        }
        if start.elapsed() >= limit {
            return None;
        }
        tokio::time::sleep(Duration::from_millis(25)).await;
    }
}

/// A tmpfs of `size` mounted on `dir`, unmounted when dropped; none where this process may not
/// mount one (not root, or no `CAP_SYS_ADMIN` in a container).
struct SmallDisk(std::path::PathBuf);

impl SmallDisk {
    fn mount(dir: &Path, size: &str) -> Option<Self> {
        let done = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(dir)
            .stderr(std::process::Stdio::null())
            .status();
        matches!(done, Ok(s) if s.success()).then(|| Self(dir.to_path_buf()))
    }
}

impl Drop for SmallDisk {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

/// On a full disk a tell is either answered as stored and is stored, or answered with an
/// error: SQLite commits a tell as its statement ends, and the commit's failure must reach the
/// client (it used to be dropped: five tells answered 200 were pending after a restart). Needs
/// a tmpfs, so root; skipped elsewhere, with a note.
#[tokio::test]
async fn a_tell_that_a_full_disk_cannot_hold_is_not_answered_as_stored() {
    let dir = tempfile::tempdir().unwrap();
    let Some(disk) = SmallDisk::mount(dir.path(), "2m") else {
        eprintln!("skipped: cannot mount a tmpfs here (needs root)");
        return;
    };
    let db = dir.path().join("ubo.db");
    let server = Binary::start(&db, &[]).await;
    let study: Study = server
        .post(
            "/v1/studies",
            json!({
                "name": "full",
                "parameters": [{"name": "x", "low": 0, "high": 1}],
                "initial_design": 100,
                "hyperparameters": {"mode": "map"},
            }),
        )
        .await;
    let asked: AskResponse = server
        .post(
            &format!("/v1/studies/{}/ask", study.id),
            json!({"count": 20}),
        )
        .await;
    let quality = |i: usize| ubo::wire::Outcome::Quality {
        value: 0.01 * i as f64,
    };
    // Each tell sent once: a refused one would otherwise be repeated for half a minute.
    let once = ubo_client::Client::new(server.client.base())
        .unwrap()
        .with_retries(ubo_client::RetryPolicy::NEVER);
    let tell = |i: usize| once.tell(study.id, asked.trials[i].id, quality(i));
    for i in 0..3 {
        tell(i).await.unwrap();
    }
    // Fill the disk.
    let mut filler = std::fs::File::create(dir.path().join("filler")).unwrap();
    let block = vec![0u8; 64 * 1024];
    while std::io::Write::write_all(&mut filler, &block).is_ok() {}
    drop(filler);
    let mut answered_stored = Vec::new();
    for i in 3..10 {
        if tell(i).await.is_ok() {
            answered_stored.push(i);
        }
    }
    std::fs::remove_file(dir.path().join("filler")).unwrap();
    server.kill();
    let again = Binary::start(&db, &[]).await;
    let stored = answered_stored.len();
    for i in (0..3).chain(answered_stored) {
        let trial: Trial = again
            .get(&format!(
                "/v1/studies/{}/trials/{}",
                study.id, asked.trials[i].id
            ))
            .await;
        assert_eq!(
            trial.state,
            TrialState::Completed,
            "tell {i} was answered as stored"
        );
    }
    assert!(
        stored < 7,
        "the full disk took every tell: the test tested nothing"
    );
    again.kill();
    drop(disk);
}
