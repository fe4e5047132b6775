//! `grasp-sim optimize` against a real ubo server started in-process on a loopback port.

use grasp_sim::ObjectKind;
use grasp_sim::optimize::{self, Args, Client, HyperArg, OnOff, StrategyArg};

/// A ubo server on an ephemeral loopback port with a fresh SQLite file, on its own runtime
/// (the optimiser's client is blocking, so it must not run on the server's runtime threads).
struct Server {
    base: String,
    runtime: tokio::runtime::Runtime,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    task: Option<tokio::task::JoinHandle<anyhow::Result<()>>>,
    _dir: tempfile::TempDir,
}

impl Server {
    fn start() -> Self {
        let dir = tempfile::tempdir().expect("temp dir");
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
            .expect("runtime");
        let listener = runtime
            .block_on(tokio::net::TcpListener::bind("127.0.0.1:0"))
            .expect("bind");
        let base = format!("http://{}", listener.local_addr().unwrap());
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let config = ubo::http::ServerConfig::new(dir.path().join("ubo.db"));
        let task = runtime.spawn(ubo::http::serve(listener, config, async {
            let _ = stopped.await;
        }));
        let server = Self {
            base,
            runtime,
            stop: Some(stop),
            task: Some(task),
            _dir: dir,
        };
        server.wait_healthy();
        server
    }

    fn wait_healthy(&self) {
        let client = Client::new(&self.base).unwrap();
        for _ in 0..200 {
            if client.get::<serde_json::Value>("/healthz").is_ok() {
                return;
            }
            std::thread::sleep(std::time::Duration::from_millis(25));
        }
        panic!("server at {} never became healthy", self.base);
    }

    fn stop(mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        if let Some(task) = self.task.take() {
            self.runtime.block_on(task).unwrap().unwrap();
        }
    }
}

#[test]
fn optimize_glass_2d_ubo_tells_every_trial() {
    let server = Server::start();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run.csv");
    let args = Args {
        object: ObjectKind::Glass,
        strategy: StrategyArg::Ubo,
        dims: 2,
        penalty: OnOff::On,
        init: 5,
        iterations: 5,
        seed: 3,
        hyperparameters: HyperArg::Map,
        out: Some(out.clone()),
        quiet: true,
        ..Args::new(&server.base)
    };
    let summary = optimize::run(&args).expect("the run");

    // every trial asked was told
    let progress = Client::new(&server.base)
        .unwrap()
        .progress(summary.study_id)
        .unwrap();
    assert_eq!(progress.completed, 10, "{progress:?}");
    assert_eq!(progress.pending, 0, "{progress:?}");
    assert_eq!(progress.asked, 10, "{progress:?}");

    // one CSV row per iteration, distinct trials, MC estimates finite wherever there is an incumbent
    let text = std::fs::read_to_string(&out).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        "iteration,trial_id,outcome,target,incumbent_trial_id,incumbent_value,mc_mean,mc_std"
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 10, "{text}");
    let mut trials = std::collections::BTreeSet::new();
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r.len(), 8, "{text}");
        assert_eq!(r[0], (i + 1).to_string());
        assert!(trials.insert(r[1]), "trial {} twice: {text}", r[1]);
        assert!(r[2] == "quality" || r[2] == "collision", "{text}");
        assert!(r[3].parse::<f64>().unwrap().is_finite(), "{text}");
        if !r[4].is_empty() {
            for c in &r[5..8] {
                let v: f64 = c.parse().unwrap_or_else(|_| panic!("row {i}: {text}"));
                assert!(v.is_finite(), "{text}");
            }
            let mean: f64 = r[6].parse().unwrap();
            let std: f64 = r[7].parse().unwrap();
            assert!(mean >= 0.0 && std >= 0.0, "{text}");
        }
    }
    assert_eq!(summary.rows.len(), 10);
    let last = summary.rows.last().unwrap();
    let incumbent = summary
        .incumbent
        .as_ref()
        .expect("an incumbent after 10 trials");
    assert_eq!(last.incumbent_trial_id, Some(incumbent.trial_id));
    assert!(
        summary
            .mc
            .is_some_and(|m| m.mean.is_finite() && m.std.is_finite())
    );

    server.stop();
}

#[test]
fn http_errors_carry_the_problem_detail() {
    let server = Server::start();
    let client = Client::new(&server.base).unwrap();
    let err = client
        .get::<serde_json::Value>("/v1/studies/999/best")
        .unwrap_err();
    let msg = format!("{err:#}");
    assert!(msg.contains("404"), "{msg}");
    server.stop();
}
