//! Two `ubo serve` processes (replicas) on one PostgreSQL database, 32 concurrent clients split
//! across them asking and telling on one UBO study: no point handed out twice, no tell lost,
//! every suggestion kept the separation rule from every point pending on either replica, and
//! the study as both replicas show it is what the database holds, trial for trial. Then the
//! same with one replica SIGKILLed in the middle: its clients retry against the other (asks
//! with a client_id and tells are safe to repeat) and nothing told is lost.

#[macro_use]
mod common;

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use common::{Backend, Binary, scaled_distance};
use serde_json::{Value, json};
use ubo::wire::{AskRequest, AskResponse, Id, Outcome, Page, Trial, TrialState};
use ubo_client::Client;

const CLIENTS: usize = 32;
const TRIALS_PER_CLIENT: usize = 3;
const INITIAL_DESIGN: usize = 8;

fn objective(x: &[f64]) -> f64 {
    -((x[0] - 0.3).powi(2) + (x[1] - 0.6).powi(2))
}

/// Points held by the clients: in here from the ask's answer until just before the tell, so a
/// point in here is certainly pending in the database.
type Held = Arc<Mutex<Vec<(Id, Vec<f64>)>>>;

/// The replicas' clients; a client whose replica stopped answering moves to the next one.
struct Replicas {
    clients: Vec<Client>,
    /// Replicas known dead.
    dead: Mutex<Vec<bool>>,
}

impl Replicas {
    /// Calls `call` on replica `preferred`, or on the next live one after a transport error
    /// (a killed replica): the call must be safe to repeat.
    async fn call<T, F, Fut>(&self, preferred: usize, call: F) -> T
    where
        F: Fn(Client) -> Fut,
        Fut: std::future::Future<Output = ubo_client::Result<T>>,
    {
        let n = self.clients.len();
        let mut at = preferred;
        for _ in 0..4 * n {
            if self.dead.lock().unwrap()[at] {
                at = (at + 1) % n;
                continue;
            }
            match call(self.clients[at].clone()).await {
                Ok(value) => return value,
                Err(e) if e.status().is_none() => {
                    // No HTTP answer: the replica is gone. Retry on the next one.
                    self.dead.lock().unwrap()[at] = true;
                    at = (at + 1) % n;
                }
                Err(e) => panic!("replica {at}: {e}"),
            }
        }
        panic!("no replica answered");
    }
}

/// Runs the clients to the end; the `kill_after`-th tell triggers `on_kill` once.
async fn run_clients(
    replicas: Arc<Replicas>,
    study: Id,
    kill_after: Option<(usize, tokio::sync::oneshot::Sender<()>)>,
) -> Vec<(Id, f64)> {
    let held: Held = Arc::default();
    let told: Arc<Mutex<Vec<(Id, f64)>>> = Arc::default();
    let tells = Arc::new(AtomicUsize::new(0));
    let (kill_at, kill) = match kill_after {
        Some((at, kill)) => (at, Some(kill)),
        None => (usize::MAX, None),
    };
    let kill = Arc::new(Mutex::new(kill));
    let clients: Vec<_> = (0..CLIENTS)
        .map(|c| {
            let (replicas, held, told) = (replicas.clone(), held.clone(), told.clone());
            let (tells, kill) = (tells.clone(), kill.clone());
            tokio::spawn(async move {
                let replica = c % replicas.clients.len();
                let client_id = format!("client-{c}");
                for k in 0..TRIALS_PER_CLIENT {
                    let request = AskRequest {
                        client_id: Some(client_id.clone()),
                        ..AskRequest::default()
                    };
                    let asked: AskResponse = replicas
                        .call(replica, |client| {
                            let request = request.clone();
                            async move { client.ask(study, &request).await }
                        })
                        .await;
                    let trial = asked.trials[0].clone();
                    {
                        let mut held = held.lock().unwrap();
                        for (other, x) in held.iter().filter(|(id, _)| *id != trial.id) {
                            let d = scaled_distance(&trial.unit, x);
                            assert!(
                                d >= 1.0,
                                "trial {} within {d:.3} separations of pending trial {other}",
                                trial.id
                            );
                        }
                        if !held.iter().any(|(id, _)| *id == trial.id) {
                            held.push((trial.id, trial.unit.clone()));
                        }
                    }
                    // The robot grasps for a moment.
                    tokio::time::sleep(Duration::from_millis(5 + 7 * ((c + k) % 4) as u64)).await;
                    held.lock().unwrap().retain(|(id, _)| *id != trial.id);
                    let value = objective(&trial.unit);
                    let done: Trial = replicas
                        .call(replica, |client| async move {
                            client
                                .tell(study, trial.id, Outcome::Quality { value })
                                .await
                        })
                        .await;
                    assert_eq!(done.state, TrialState::Completed);
                    told.lock().unwrap().push((trial.id, value));
                    if tells.fetch_add(1, Ordering::SeqCst) + 1 == kill_at
                        && let Some(kill) = kill.lock().unwrap().take()
                    {
                        let _ = kill.send(());
                    }
                }
            })
        })
        .collect();
    for client in clients {
        client.await.unwrap();
    }
    Arc::try_unwrap(told).unwrap().into_inner().unwrap()
}

/// The study's trials as the database holds them: (id, state, point).
async fn stored_trials(db: &str, study: Id) -> Vec<(Id, String, Vec<f64>)> {
    let pool = sqlx::PgPool::connect(db).await.unwrap();
    let rows: Vec<(i64, String, Vec<u8>)> =
        sqlx::query_as("SELECT id, state, point FROM trials WHERE study_id = $1 ORDER BY id")
            .bind(study)
            .fetch_all(&pool)
            .await
            .unwrap();
    pool.close().await;
    rows.into_iter()
        .map(|(id, state, blob)| {
            let point = blob
                .chunks_exact(8)
                .map(|b| f64::from_le_bytes(b.try_into().unwrap()))
                .collect();
            (id, state, point)
        })
        .collect()
}

fn study_body() -> Value {
    json!({
        "name": "replicated robots",
        "parameters": [{"name": "a", "low": 0, "high": 1}, {"name": "b", "low": 0, "high": 1}],
        "strategy": "ubo",
        "initial_design": INITIAL_DESIGN,
        // A short MCMC chain: every replica must continue the chain the other saved.
        "hyperparameters": {"mode": "mcmc", "particles": 3, "burn_in": 10, "sweeps": 1},
        "seed": 5
    })
}

/// What every run must end with: every trial told once with its own value, separated, and
/// the same on every live replica as in the database.
async fn check_final(live: &[&Client], db: &str, study: Id, told: &[(Id, f64)]) {
    let total = CLIENTS * TRIALS_PER_CLIENT;
    assert_eq!(told.len(), total, "every client told all its trials");
    let mut ids: Vec<Id> = told.iter().map(|(id, _)| *id).collect();
    ids.sort_unstable();
    ids.dedup();
    assert_eq!(ids.len(), total, "no trial was handed out twice");
    let path = format!("/v1/studies/{study}/trials?limit=1000");
    let shown: Page<Trial> = live[0].get(&path).await.unwrap();
    for other in &live[1..] {
        let theirs: Value = other.get(&path).await.unwrap();
        let ours: Value = live[0].get(&path).await.unwrap();
        assert_eq!(
            theirs, ours,
            "both replicas show the same trials, bit for bit"
        );
    }
    let trials = shown.items;
    assert_eq!(trials.len(), total);
    for (id, value) in told {
        let t = trials.iter().find(|t| t.id == *id).expect("a told trial");
        assert_eq!(t.state, TrialState::Completed, "trial {id}");
        assert_eq!(t.target, Some(*value), "trial {id} has its own tell");
    }
    let stored = stored_trials(db, study).await;
    assert_eq!(
        stored.len(),
        trials.len(),
        "the API shows what the database holds"
    );
    for ((id, state, point), t) in stored.iter().zip(&trials) {
        assert_eq!((*id, state.as_str()), (t.id, "completed"));
        let same_bits = point
            .iter()
            .zip(&t.unit)
            .all(|(a, b)| a.to_bits() == b.to_bits());
        assert!(same_bits && point.len() == t.unit.len(), "trial {id}");
    }
    for (i, t) in trials.iter().enumerate() {
        for (j, u) in trials[..i].iter().enumerate() {
            assert!(
                t.unit != u.unit,
                "trials {} and {} share a point",
                t.id,
                u.id
            );
            if i >= INITIAL_DESIGN && j < i {
                let d = scaled_distance(&t.unit, &u.unit);
                assert!(
                    d >= 1.0,
                    "trial {} within {d:.3} separations of {}",
                    t.id,
                    u.id
                );
            }
        }
    }
    let design: Vec<u32> = trials.iter().filter_map(|t| t.design_index).collect();
    assert_eq!(design, (0..INITIAL_DESIGN as u32).collect::<Vec<_>>());
    for client in live {
        let study = client.study(study).await.unwrap();
        let p = study.progress;
        assert_eq!(
            (p.completed, p.pending, p.asked, p.total),
            (total as u64, 0, total as u64, total as u64)
        );
    }
}

async fn replicas_on(db: &str) -> (Vec<Binary>, Arc<Replicas>) {
    let servers = vec![Binary::start(db, &[]).await, Binary::start(db, &[]).await];
    let replicas = Arc::new(Replicas {
        clients: servers.iter().map(|s| s.client.clone()).collect(),
        dead: Mutex::new(vec![false; servers.len()]),
    });
    (servers, replicas)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_replicas_serve_one_study_as_one_server() {
    if !Backend::Postgres.available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let db = Backend::Postgres.fresh_db(dir.path()).await;
    let (servers, replicas) = replicas_on(&db).await;
    let study: ubo::wire::Study = servers[0].post("/v1/studies", study_body()).await;
    let told = run_clients(replicas.clone(), study.id, None).await;
    let live: Vec<&Client> = replicas.clients.iter().collect();
    check_final(&live, &db, study.id, &told).await;
    // Each replica's engine catches up with the chain the other saved: both give the same best.
    let best = |client: &Client| {
        let client = client.clone();
        async move {
            client
                .get::<Value>(&format!("/v1/studies/{}/best", study.id))
                .await
                .unwrap()
        }
    };
    let first = best(live[0]).await;
    let second = best(live[1]).await;
    assert_eq!(first, second);
    assert_eq!(first["observations"], json!(CLIENTS * TRIALS_PER_CLIENT));
    // A tell repeated on the other replica is the same answer; a different one is a conflict.
    let t = &told[0];
    let again = replicas.clients[1]
        .tell(study.id, t.0, Outcome::Quality { value: t.1 })
        .await
        .unwrap();
    assert_eq!(again.target, Some(t.1));
    let conflict = replicas.clients[1]
        .tell(study.id, t.0, Outcome::Quality { value: t.1 + 1.0 })
        .await
        .unwrap_err();
    assert_eq!(conflict.status(), Some(409));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_replica_loses_nothing_and_the_other_serves_on() {
    if !Backend::Postgres.available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let db = Backend::Postgres.fresh_db(dir.path()).await;
    let (mut servers, replicas) = replicas_on(&db).await;
    let study: ubo::wire::Study = servers[0].post("/v1/studies", study_body()).await;
    let victim = servers.pop().unwrap();
    let (kill, killed) = tokio::sync::oneshot::channel();
    let killer = tokio::spawn(async move {
        if killed.await.is_ok() {
            victim.kill();
        }
    });
    let told = run_clients(replicas.clone(), study.id, Some((CLIENTS, kill))).await;
    killer.await.unwrap();
    assert!(
        replicas.dead.lock().unwrap()[1],
        "clients of the killed replica noticed and moved"
    );
    check_final(&[&replicas.clients[0]], &db, study.id, &told).await;
}

/// Another replica holding a study's lock (here a plain connection holding the study's
/// advisory lock, as a long engine call would): asks on that study whose clients give up hold
/// no connection afterwards (each once kept one until the lock came, so that after 16 the pool
/// was dry and calls on other studies failed after its 30 s wait), and an import that waited
/// while the study was deleted answers 404 (it was a 500, a foreign-key violation).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_study_held_elsewhere_costs_the_other_studies_nothing() {
    use sqlx::Connection;
    if !Backend::Postgres.available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let db = Backend::Postgres.fresh_db(dir.path()).await;
    let server = Binary::start(&db, &[]).await;
    let held: ubo::wire::Study = server.post("/v1/studies", study_body()).await;
    let other: ubo::wire::Study = server.post("/v1/studies", study_body()).await;
    let mut holder = sqlx::PgConnection::connect(&db).await.unwrap();
    sqlx::query("BEGIN").execute(&mut holder).await.unwrap();
    sqlx::query("SELECT pg_advisory_xact_lock($1)")
        .bind(held.id)
        .execute(&mut holder)
        .await
        .unwrap();
    let impatient = Client::with_timeout(server.client.base(), Duration::from_millis(300)).unwrap();
    for _ in 0..24 {
        let gave_up = impatient.ask(held.id, &AskRequest::default()).await;
        assert!(
            gave_up.is_err_and(|e| e.status().is_none()),
            "an ask went through"
        );
    }
    let waiting = || async {
        let mut watcher = sqlx::PgConnection::connect(&db).await.unwrap();
        let n: i64 = sqlx::query_scalar(
            "SELECT count(*) FROM pg_stat_activity WHERE application_name = 'ubo' \
             AND state <> 'idle'",
        )
        .fetch_one(&mut watcher)
        .await
        .unwrap();
        n
    };
    let mut still_waiting = waiting().await;
    for _ in 0..20 {
        if still_waiting == 0 {
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
        still_waiting = waiting().await;
    }
    assert_eq!(
        still_waiting, 0,
        "connections still busy for asks that were given up"
    );
    let patient = Client::with_timeout(server.client.base(), Duration::from_secs(10)).unwrap();
    let asked = patient
        .ask(other.id, &AskRequest::default())
        .await
        .expect("an ask on another study");
    assert_eq!(asked.trials.len(), 1);

    // An import waits for the lock; the study is deleted meanwhile.
    let import = tokio::spawn({
        let patient = patient.clone();
        async move {
            patient
                .post::<_, Value>(
                    &format!("/v1/studies/{}/trials", held.id),
                    &json!({"parameters": {"a": 0.5, "b": 0.5},
                            "outcome": {"kind": "quality", "value": 0.1}}),
                )
                .await
        }
    });
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert!(
        !import.is_finished(),
        "the import did not wait for the lock"
    );
    sqlx::query("DELETE FROM studies WHERE id = $1")
        .bind(held.id)
        .execute(&mut holder)
        .await
        .unwrap();
    sqlx::query("COMMIT").execute(&mut holder).await.unwrap();
    let refused = import.await.unwrap().unwrap_err();
    assert_eq!(refused.status(), Some(404), "{refused}");
    assert_eq!(refused.kind(), Some("study-not-found"));
}

/// An ask expires its study's lapsed leases before it reads the pending trials, even when
/// another statement holds such a trial's row at that moment (another replica expiring it,
/// say): the ask waits for it rather than skipping it, and so does not hand the lapsed trial
/// back to its client as still held, nor count it against the budget.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_ask_waits_for_a_lapsed_lease_that_another_statement_holds() {
    use sqlx::Connection;
    if !Backend::Postgres.available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let db = Backend::Postgres.fresh_db(dir.path()).await;
    let server = Binary::start(&db, &[]).await;
    let study: ubo::wire::Study = server
        .post(
            "/v1/studies",
            json!({"name": "lapsed", "parameters": [{"name": "x", "low": 0, "high": 1}],
                   "initial_design": 5, "budget": 2, "lease_seconds": 1}),
        )
        .await;
    let robot = AskRequest {
        client_id: Some("robot".into()),
        ..AskRequest::default()
    };
    let first = server.client.ask(study.id, &robot).await.unwrap().trials;
    // Held from before its lease runs out, so that the server's sweeper cannot expire it first.
    let mut holder = sqlx::PgConnection::connect(&db).await.unwrap();
    sqlx::query("BEGIN").execute(&mut holder).await.unwrap();
    sqlx::query("SELECT id FROM trials WHERE id = $1 FOR UPDATE")
        .bind(first[0].id)
        .execute(&mut holder)
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let ask = tokio::spawn({
        let client = server.client.clone();
        async move { client.ask(study.id, &robot).await }
    });
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert!(
        !ask.is_finished(),
        "the ask did not wait for the held trial"
    );
    sqlx::query("COMMIT").execute(&mut holder).await.unwrap();
    let again = ask.await.unwrap().expect("the second ask");
    assert!(!again.resumed, "the lapsed trial was handed back as held");
    assert_ne!(again.trials[0].id, first[0].id);
    let first_now = server.client.trial(study.id, first[0].id).await.unwrap();
    assert_eq!(first_now.state, TrialState::Expired);
}
