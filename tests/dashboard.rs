//! The browser dashboard in a real headless Chromium (through chromedriver and fantoccini)
//! against the real `ubo` binary: what a person would see on the studies list and a study's
//! page, that the page follows new trials without a reload, and the token prompt. Each test
//! writes PNG screenshots into `target/dashboard-screenshots/`.
//!
//! Without chromium and chromedriver (`apt-get install chromium chromium-driver`) the browser
//! tests say so and pass. `readme_screenshots` (ignored) photographs a running server's study
//! for the README: `UBO_DASHBOARD_URL=http://127.0.0.1:PORT UBO_DASHBOARD_STUDY=ID
//! UBO_DASHBOARD_SHOTS=DIR cargo test --test dashboard -- --ignored readme_screenshots`.

mod common;

use std::future::Future;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::Binary;
use fantoccini::wd::WebDriverCompatibleCommand;
use fantoccini::{Client as Browser, ClientBuilder, Locator};
use serde_json::{Value, json};
use ubo::wire::{Best, Study, TokenScope, Trial};
use ubo_client::Client;

/// The longest any one wait for the page may take.
const WAIT: Duration = Duration::from_secs(30);

/// One browser test at a time: two cores are not enough for several Chromiums and servers.
static ONE_AT_A_TIME: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

const SKIP: &str =
    "skipping: no chromium/chromedriver; install with apt-get install chromium chromium-driver";

// ---- chromedriver and the browser session ---------------------------------------------------

/// A chromedriver in its own process group, so that dropping it also ends every Chromium it
/// started (killing chromedriver alone leaves them running).
struct Driver {
    child: Child,
    url: String,
    chromium: Option<PathBuf>,
    profiles: tempfile::TempDir,
}

fn on_path(name: &str) -> Option<PathBuf> {
    std::env::var_os("PATH")?
        .to_str()?
        .split(':')
        .map(|dir| Path::new(dir).join(name))
        .find(|p| p.is_file())
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

impl Driver {
    /// A running chromedriver, or None (after saying why) when there is no browser to drive.
    async fn start() -> Option<Self> {
        let driver = on_path("chromedriver");
        // Debian's real binary (its /usr/bin/chromium is a wrapper script that adds flags).
        let chromium = [PathBuf::from("/usr/lib/chromium/chromium")]
            .into_iter()
            .find(|p| p.is_file())
            .or_else(|| on_path("chromium"))
            .or_else(|| on_path("google-chrome"));
        let (Some(driver), Some(chromium)) = (driver, chromium) else {
            println!("{SKIP}");
            return None;
        };
        let port = free_port();
        let child = Command::new(driver)
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .process_group(0)
            .spawn()
            .expect("start chromedriver");
        let url = format!("http://127.0.0.1:{port}");
        let d = Self {
            child,
            url,
            chromium: Some(chromium),
            profiles: tempfile::tempdir().unwrap(),
        };
        let http = reqwest::Client::new();
        let deadline = Instant::now() + Duration::from_secs(10);
        loop {
            let ready = http
                .get(format!("{}/status", d.url))
                .send()
                .await
                .is_ok_and(|r| r.status().is_success());
            if ready {
                return Some(d);
            }
            assert!(Instant::now() < deadline, "chromedriver never answered");
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }

    /// A new headless browser session with a 1400x1000 window and the console log kept.
    async fn session(&self) -> Browser {
        let profile = tempfile::tempdir_in(self.profiles.path()).unwrap().keep();
        let mut options = json!({"args": [
            "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
            "--hide-scrollbars", "--force-device-scale-factor=1", "--window-size=1400,1000",
            "--no-first-run", "--disable-background-networking", "--disable-component-update",
            format!("--user-data-dir={}", profile.display()),
        ]});
        if let Some(binary) = &self.chromium {
            options["binary"] = json!(binary);
        }
        let caps = serde_json::from_value(json!({
            "goog:loggingPrefs": {"browser": "ALL"},
            "goog:chromeOptions": options,
        }))
        .unwrap();
        let connector = hyper_util::client::legacy::connect::HttpConnector::new();
        let browser = ClientBuilder::new(connector)
            .capabilities(caps)
            .connect(&self.url)
            .await
            .expect("a browser session");
        browser.set_window_size(1400, 1000).await.unwrap();
        browser
    }
}

impl Drop for Driver {
    fn drop(&mut self) {
        let group = format!("-{}", self.child.id());
        let _ = Command::new("kill")
            .args(["-KILL", "--", &group])
            .stderr(Stdio::null())
            .status();
        let _ = self.child.wait();
    }
}

/// chromedriver's console log (`POST /session/{id}/se/log`); reading it empties it.
#[derive(Debug)]
struct BrowserLog;

impl WebDriverCompatibleCommand for BrowserLog {
    fn endpoint(
        &self,
        base: &url::Url,
        session: Option<&str>,
    ) -> Result<url::Url, url::ParseError> {
        base.join(&format!("session/{}/se/log", session.unwrap_or_default()))
    }

    fn method_and_body(&self, _: &url::Url) -> (http::Method, Option<String>) {
        (http::Method::POST, Some(r#"{"type":"browser"}"#.to_owned()))
    }
}

/// Asserts that the console logged no SEVERE entry since the last read, apart from refused
/// network calls answered with `refused` (Chromium logs those as errors).
async fn assert_no_console_errors(browser: &Browser, refused: Option<u16>) {
    let errors = console_errors(browser).await;
    let expected = |e: &String| {
        refused
            .is_some_and(|status| e.starts_with("\"network\"") && e.contains(&status.to_string()))
    };
    assert!(errors.iter().all(expected), "console errors: {errors:?}");
}

/// The SEVERE entries of the console log since the last read.
async fn console_errors(browser: &Browser) -> Vec<String> {
    let log = browser
        .issue_cmd(BrowserLog)
        .await
        .expect("the browser log");
    log.as_array()
        .into_iter()
        .flatten()
        .filter(|e| e["level"] == "SEVERE")
        .map(|e| format!("{} {}", e["source"], e["message"]))
        .collect()
}

/// Runs one browser test body with the lock held; the driver (and its browsers) end after it.
async fn with_browser<F, Fut>(body: F)
where
    F: FnOnce(Driver) -> Fut,
    Fut: Future<Output = ()>,
{
    let _one = ONE_AT_A_TIME.lock().await;
    let Some(driver) = Driver::start().await else {
        return;
    };
    body(driver).await;
}

/// A server of its own on a fresh SQLite file, started with `args`; the file goes with it.
struct Served {
    server: Binary,
    _dir: tempfile::TempDir,
}

async fn serve(args: &[&str]) -> Served {
    let dir = tempfile::tempdir().unwrap();
    let server = Binary::start(&dir.path().join("ubo.db"), args).await;
    Served { server, _dir: dir }
}

/// The end of a browser test: no console errors but refused calls answered with `refused`
/// (see [`assert_no_console_errors`]), then the browser closed.
async fn finish(browser: Browser, refused: Option<u16>) {
    assert_no_console_errors(&browser, refused).await;
    browser.close().await.unwrap();
}

// ---- what the page shows --------------------------------------------------------------------

/// The dashboard's number format (format.js `num`): 4 significant digits, fixed for exponents
/// -3..3, else exponential. (An exact decimal tie such as 12345 rounds to even here and up in
/// JavaScript; measured values do not land on ties.)
fn num(v: f64) -> String {
    if v == 0.0 {
        return "0".to_owned();
    }
    let sci = format!("{v:.3e}");
    let (mantissa, exponent) = sci.split_once('e').unwrap();
    let e: i32 = exponent.parse().unwrap();
    if (-3..=3).contains(&e) {
        format!("{:.*}", (3 - e) as usize, v)
    } else {
        format!("{mantissa}e{}{}", if e < 0 { '-' } else { '+' }, e.abs())
    }
}

#[test]
fn the_number_format_is_the_pages() {
    // What format.js gives for these (V8); the study page test compares many more in Chromium.
    for (v, text) in [
        (0.99996, "1.000"),
        (0.0008123456, "8.123e-4"),
        (0.001, "0.001000"),
        (-0.2591817793182821, "-0.2592"),
        (25.5, "25.50"),
        (12346.0, "1.235e+4"),
        (1e-9, "1.000e-9"),
        (-3.5e7, "-3.500e+7"),
        (9999.6, "1.000e+4"),
        (0.0, "0"),
    ] {
        assert_eq!(num(v), text, "{v}");
    }
}

/// Evaluates `script` (a function body with `return`) until `done` accepts its value.
async fn wait_for(
    browser: &Browser,
    what: &str,
    script: &str,
    done: impl Fn(&Value) -> bool,
) -> Value {
    let deadline = Instant::now() + WAIT;
    loop {
        let value = browser.execute(script, vec![]).await.expect(script);
        if done(&value) {
            return value;
        }
        assert!(
            Instant::now() < deadline,
            "waited {WAIT:?} for {what}; last saw {value}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// Opens a study page of [`run_study`]'s 12 trials and waits until its table and its model
/// slice are drawn.
async fn open_study_page(browser: &Browser, server: &Binary, study: i64) {
    browser
        .goto(&server.client.url(&format!("/studies/{study}")))
        .await
        .unwrap();
    wait_count(browser, "#trials tbody tr", 12).await;
    wait_slice_ready(browser).await;
}

/// Waits until the model slice has drawn its grid.
async fn wait_slice_ready(browser: &Browser) {
    wait_for(
        browser,
        "the slice",
        "return document.getElementById('slice').dataset.state;",
        |v| v == "ready",
    )
    .await;
}

async fn text(browser: &Browser, css: &str) -> String {
    browser
        .find(Locator::Css(css))
        .await
        .unwrap_or_else(|e| panic!("no {css}: {e}"))
        .text()
        .await
        .unwrap()
}

async fn count(browser: &Browser, css: &str) -> u64 {
    let script = format!("return document.querySelectorAll({}).length;", json!(css));
    browser
        .execute(&script, vec![])
        .await
        .unwrap()
        .as_u64()
        .unwrap()
}

/// Waits until `css` matches exactly `n` elements.
async fn wait_count(browser: &Browser, css: &str, n: u64) {
    let script = format!("return document.querySelectorAll({}).length;", json!(css));
    wait_for(browser, &format!("{n} of {css}"), &script, |v| {
        v == &json!(n)
    })
    .await;
}

fn shots_dir() -> PathBuf {
    // CARGO_TARGET_TMPDIR is <target>/tmp.
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .parent()
        .unwrap()
        .join("dashboard-screenshots");
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

async fn screenshot(browser: &Browser, dir: &Path, name: &str) {
    let png = browser.screenshot().await.expect("a screenshot");
    assert!(png.starts_with(b"\x89PNG"), "not a PNG");
    std::fs::write(dir.join(name), png).unwrap();
}

/// A PNG of one element (the slice section, say), scrolled into view first.
async fn element_screenshot(browser: &Browser, css: &str, path: &Path) {
    let script = format!(
        "document.querySelector({}).scrollIntoView({{block: 'start'}}); return true;",
        json!(css)
    );
    browser.execute(&script, vec![]).await.unwrap();
    let png = browser
        .find(Locator::Css(css))
        .await
        .unwrap()
        .screenshot()
        .await
        .expect("an element screenshot");
    std::fs::write(path, png).unwrap();
}

/// Distinct colours among the slice canvas's pixels (every 4th pixel).
const CANVAS_COLOURS: &str = "const c = document.getElementById('slice-canvas'); \
     const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data; \
     const seen = new Set(); \
     for (let i = 0; i < d.length; i += 16) seen.add((d[i] << 16) | (d[i + 1] << 8) | d[i + 2]); \
     return seen.size;";

// ---- the study the tests watch --------------------------------------------------------------

/// The quality of a grasp at unit point `u`: one smooth peak.
fn quality(u: &[f64]) -> f64 {
    (-((u[0] - 0.6).powi(2) + (u[1] - 0.4).powi(2)) / 0.08).exp()
}

/// The outcome the test tells for the `i`-th trial: one collision, one failure, else qualities.
fn outcome(i: usize, trial: &Trial) -> Value {
    match i {
        2 => json!({"kind": "collision", "contacts": 2}),
        6 => json!({"kind": "failed", "reason": "no inverse kinematics"}),
        _ => json!({"kind": "quality", "value": quality(&trial.unit)}),
    }
}

/// Asks and tells one trial.
async fn one_trial(client: &Client, study: i64, i: usize) -> Trial {
    let asked: Value = client
        .post(&format!("/v1/studies/{study}/ask"), &json!({}))
        .await
        .unwrap();
    let trial: Trial = serde_json::from_value(asked["trials"][0].clone()).unwrap();
    let path = format!("/v1/studies/{study}/trials/{}/tell", trial.id);
    client
        .post(&path, &json!({"outcome": outcome(i, &trial)}))
        .await
        .unwrap()
}

/// A small 2-D study run over HTTP: 12 trials (10 qualities, a collision, a failure), cheap
/// fixed hyperparameters, a budget of 20.
async fn run_study(client: &Client, name: &str) -> Study {
    run_study_on(client, name, &["dx", "dy"]).await
}

/// [`run_study`] over parameters named `names` (the first over -40..40, the others -20..20;
/// the quality depends on the first two).
async fn run_study_on(client: &Client, name: &str, names: &[&str]) -> Study {
    let parameters: Vec<Value> = names
        .iter()
        .enumerate()
        .map(|(i, n)| {
            let half = if i == 0 { 40.0 } else { 20.0 };
            json!({"name": n, "low": -half, "high": half})
        })
        .collect();
    let study: Study = client
        .post(
            "/v1/studies",
            &json!({
                "name": name,
                "parameters": parameters,
                "initial_design": 5,
                "budget": 20,
                "hyperparameters": {"mode": "fixed", "length_scales": vec![0.3; names.len()], "signal_variance": 0.5},
                "seed": 7,
                "metadata": {"object": "test mug"}
            }),
        )
        .await
        .unwrap();
    for i in 0..12 {
        one_trial(client, study.id, i).await;
    }
    study
}

async fn best(client: &Client, study: i64) -> Best {
    client
        .get(&format!("/v1/studies/{study}/best"))
        .await
        .unwrap()
}

// ---- the tests ------------------------------------------------------------------------------

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_list_shows_each_study_with_its_counts_and_incumbents() {
    with_browser(|driver| async move {
        let Served { server, _dir } = serve(&[]).await;
        let study = run_study(&server.client, "list-2d").await;
        let _empty: Study = server
            .post(
                "/v1/studies",
                json!({"name": "not started", "parameters": [{"name": "x", "low": 0, "high": 1}]}),
            )
            .await;
        let best = best(&server.client, study.id).await;
        let browser = driver.session().await;
        browser.goto(&server.client.url("/")).await.unwrap();

        let row = format!("#studies tbody tr[data-study='{}']", study.id);
        wait_count(&browser, "#studies tbody tr", 2).await;
        let cell = |col: &str| format!("{row} td[data-col='{col}']");
        assert_eq!(text(&browser, &cell("name")).await, "list-2d");
        assert_eq!(text(&browser, &cell("strategy")).await, "UBO");
        for (col, want) in [
            ("completed", "11"),
            ("pending", "0"),
            ("failed", "1"),
            ("abandoned", "0"),
            ("expired", "0"),
            ("total", "12"),
            ("budget_left", "8"),
        ] {
            assert_eq!(text(&browser, &cell(col)).await, want, "{col}");
        }
        let observed = num(best.observed.as_ref().unwrap().value);
        let unscented = num(best.unscented.as_ref().unwrap().value);
        assert_eq!(text(&browser, &cell("best_observed")).await, observed);
        assert_eq!(text(&browser, &cell("best_unscented")).await, unscented);
        screenshot(&browser, &shots_dir(), "list.png").await;

        // The name links to the study's page.
        browser
            .find(Locator::Css(&format!("{row} a")))
            .await
            .unwrap()
            .click()
            .await
            .unwrap();
        wait_for(
            &browser,
            "the study's name",
            "return document.getElementById('study-name').textContent;",
            |v| v == "list-2d",
        )
        .await;
        let url = browser.current_url().await.unwrap();
        assert_eq!(url.path(), format!("/studies/{}", study.id));
        wait_count(&browser, "#trials tbody tr", 12).await;
        assert_no_console_errors(&browser, None).await;

        // A study that does not exist: the API's problem body in the banner.
        browser
            .goto(&server.client.url("/studies/999"))
            .await
            .unwrap();
        wait_for(
            &browser,
            "the error banner",
            "return !document.getElementById('banner').hidden;",
            |v| v.as_bool() == Some(true),
        )
        .await;
        assert_eq!(
            text(&browser, "#banner-title").await,
            "Study not found (404)"
        );
        assert_eq!(
            text(&browser, "#banner-detail").await,
            "study 999 does not exist"
        );
        screenshot(&browser, &shots_dir(), "error.png").await;
        finish(browser, Some(404)).await;
    })
    .await;
}

/// Runs [`run_study_on`] over `names` and checks that the study page draws its model slice.
async fn the_slice_is_drawn(names: &[&str]) {
    with_browser(|driver| async move {
        let Served { server, _dir } = serve(&[]).await;
        let study = run_study_on(&server.client, "slice", names).await;
        let browser = driver.session().await;
        open_study_page(&browser, &server, study.id).await;
        let colours = browser.execute(CANVAS_COLOURS, vec![]).await.unwrap();
        assert!(
            colours.as_u64().unwrap() > 50,
            "{colours} colours on the slice"
        );
        finish(browser, None).await;
    })
    .await;
}

/// Parameter names are the client's: ones that mean something to JavaScript objects are
/// coordinates like any other (the slice once held `__proto__` as the prototype, and its
/// predictions were refused for a missing parameter). The slice draws dx and dy and holds the
/// others: `__proto__` is held.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn parameters_named_like_object_properties_are_drawn() {
    the_slice_is_drawn(&["dx", "dy", "__proto__", "constructor"]).await;
}

/// Sixteen parameters with names at their 128-character bound: a slice's 1024 predictions
/// take over 2 MB as JSON, so the page splits them by the body limit as well as by the point
/// bound (1000 points in one request were refused as too large, and the slice showed an error).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_slice_of_sixteen_long_named_parameters_is_drawn() {
    let names: Vec<String> = (0..16)
        .map(|i| format!("{i:02}{}", "n".repeat(126)))
        .collect();
    the_slice_is_drawn(&names.iter().map(String::as_str).collect::<Vec<_>>()).await;
}

/// A study whose model cannot answer in time (its first fit runs past the server's engine
/// limit) leaves its own row without incumbents, saying why, and the other rows as they are
/// (one failed `best` once left the whole list empty).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_study_without_an_answer_leaves_the_rest_of_the_list() {
    with_browser(|driver| async move {
        let Served { server, _dir } = serve(&["--engine-timeout", "0.2"]).await;
        let quick = run_study(&server.client, "quick").await;
        let slow: Study = server
            .post(
                "/v1/studies",
                json!({"name": "slow fit", "parameters": [{"name": "x", "low": 0, "high": 1}],
                       "initial_design": 0,
                       "hyperparameters": {"mode": "mcmc", "particles": 64, "burn_in": 2000}}),
            )
            .await;
        for k in 0..40 {
            let x = f64::from(k) / 40.0;
            let _: Trial = server
                .post(
                    &format!("/v1/studies/{}/trials", slow.id),
                    json!({"parameters": {"x": x}, "outcome": {"kind": "quality", "value": (6.0 * x).sin()}}),
                )
                .await;
        }
        let best = best(&server.client, quick.id).await;
        let browser = driver.session().await;
        browser.goto(&server.client.url("/")).await.unwrap();
        wait_count(&browser, "#studies tbody tr", 2).await;
        let cell = |study: i64, col: &str| {
            format!("#studies tbody tr[data-study='{study}'] td[data-col='{col}']")
        };
        let unscented = num(best.unscented.as_ref().unwrap().value);
        assert_eq!(text(&browser, &cell(quick.id, "best_unscented")).await, unscented);
        assert_eq!(text(&browser, &cell(slow.id, "best_unscented")).await, "–");
        assert_eq!(text(&browser, &cell(slow.id, "completed")).await, "40");
        let title = browser
            .find(Locator::Css(&cell(slow.id, "best_unscented")))
            .await
            .unwrap()
            .attr("title")
            .await
            .unwrap()
            .unwrap_or_default();
        assert!(title.starts_with("no incumbent: "), "title {title:?}");
        finish(browser, Some(503)).await;
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_study_page_shows_trials_incumbents_convergence_and_the_model() {
    with_browser(|driver| async move {
        let Served { server, _dir } = serve(&[]).await;
        let study = run_study(&server.client, "page-2d").await;
        let best = best(&server.client, study.id).await;
        let browser = driver.session().await;
        browser
            .goto(&server.client.url(&format!("/studies/{}", study.id)))
            .await
            .unwrap();

        // The table: one row per trial, the incumbent's row marked.
        wait_count(&browser, "#trials tbody tr", 12).await;
        assert_eq!(text(&browser, "#trial-count").await, "12 trials");
        let observed = best.observed.as_ref().unwrap();
        let unscented = best.unscented.as_ref().unwrap();
        let marked = text(
            &browser,
            &format!("#trials tr[data-trial='{}'] td[data-col='incumbent']", observed.trial_id),
        )
        .await;
        assert!(marked.contains("observed"), "{marked}");

        // Both incumbents, as the API gives them.
        assert_eq!(text(&browser, "#inc-observed .value").await, num(observed.value));
        assert_eq!(text(&browser, "#inc-unscented .value").await, num(unscented.value));
        let trial_line = text(&browser, "#inc-unscented .trial").await;
        assert!(trial_line.contains(&format!("id {}", unscented.trial_id)), "{trial_line}");
        let params = text(&browser, "#inc-unscented .params").await;
        assert!(params.contains(&num(unscented.parameters["dx"])), "{params}");

        // The page's own number format agrees with `num` on every value of the study.
        let trials: Vec<Trial> = server
            .get::<ubo::wire::Page<Trial>>(&format!("/v1/studies/{}/trials", study.id))
            .await
            .items;
        let values: Vec<f64> = trials
            .iter()
            .flat_map(|t| t.target.into_iter().chain(t.parameters.values().copied()))
            .chain([observed.value, unscented.value, 1e-9, -3.5e7, 0.99996])
            .collect();
        let formatted = browser
            .execute_async(
                "const done = arguments[arguments.length - 1]; \
                 import('/assets/format.js').then((m) => done(arguments[0].map(m.num)));",
                vec![json!(values)],
            )
            .await
            .unwrap();
        let expected: Vec<String> = values.iter().map(|v| num(*v)).collect();
        assert_eq!(formatted, json!(expected));

        // Counts by state.
        assert_eq!(text(&browser, "#progress [data-count='completed'] dd").await, "11");
        assert_eq!(text(&browser, "#progress [data-count='failed'] dd").await, "1");

        // Convergence: ten quality dots, one collision cross, the failure on the axis, both
        // incumbent lines.
        assert_eq!(count(&browser, "#convergence-svg circle.trial").await, 10);
        assert_eq!(count(&browser, "#convergence-svg .trial.collision").await, 1);
        assert_eq!(count(&browser, "#convergence-svg .trial.skipped").await, 1);
        assert_eq!(count(&browser, "#convergence-svg .observed-line").await, 1);
        assert_eq!(count(&browser, "#convergence-svg .unscented-line").await, 1);

        // The model slice: a 32 x 32 grid drawn in many colours.
        wait_slice_ready(&browser).await;
        assert_eq!(
            browser
                .execute("return document.getElementById('slice').dataset.points;", vec![])
                .await
                .unwrap(),
            "1024"
        );
        // 32 x 32 points, over the predict request's bound of 1000: two requests.
        let predicts = browser
            .execute(
                "return performance.getEntriesByType('resource').filter((e) => e.name.includes('/predict')).length;",
                vec![],
            )
            .await
            .unwrap();
        assert_eq!(predicts, json!(2));
        let colours = browser.execute(CANVAS_COLOURS, vec![]).await.unwrap();
        assert!(colours.as_u64().unwrap() > 50, "{colours} colours on the slice");
        element_screenshot(&browser, "#slice-section", &shots_dir().join("slice.png")).await;
        browser
            .find(Locator::Id("slice-quantity"))
            .await
            .unwrap()
            .select_by_value("uei")
            .await
            .unwrap();
        let label = browser
            .find(Locator::Id("slice-canvas"))
            .await
            .unwrap()
            .attr("aria-label")
            .await
            .unwrap()
            .unwrap_or_default();
        assert!(label.starts_with("UEI over dx and dy"), "{label}");

        // Sorting: the target column, descending on the second click.
        let head = "#trials th[data-key='target'] button";
        for _ in 0..2 {
            browser.find(Locator::Css(head)).await.unwrap().click().await.unwrap();
        }
        let sorted = browser
            .execute(
                "return [...document.querySelectorAll('#trials tbody td[data-col=target]')].map(td => td.textContent);",
                vec![],
            )
            .await
            .unwrap();
        assert_eq!(sorted[0], json!(num(observed.value)), "{sorted}");
        let aria = browser
            .find(Locator::Css("#trials th[data-key='target']"))
            .await
            .unwrap()
            .attr("aria-sort")
            .await
            .unwrap();
        assert_eq!(aria.as_deref(), Some("descending"));

        // Filtering by state.
        let filter = browser.find(Locator::Id("trial-filter")).await.unwrap();
        filter.select_by_value("failed").await.unwrap();
        wait_count(&browser, "#trials tbody tr", 1).await;
        filter.select_by_value("").await.unwrap();
        wait_count(&browser, "#trials tbody tr", 12).await;

        browser.execute("window.scrollTo(0, 0); return true;", vec![]).await.unwrap();
        screenshot(&browser, &shots_dir(), "study.png").await;
        finish(browser, None).await;
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_study_page_follows_new_trials_without_a_reload() {
    with_browser(|driver| async move {
        let Served { server, _dir } = serve(&[]).await;
        let study = run_study(&server.client, "live-2d").await;
        let browser = driver.session().await;
        open_study_page(&browser, &server, study.id).await;
        // A mark that a reload would wipe.
        browser
            .execute("window.stillTheSamePage = true; return true;", vec![])
            .await
            .unwrap();
        screenshot(&browser, &shots_dir(), "live-before.png").await;

        one_trial(&server.client, study.id, 12).await;
        wait_count(&browser, "#trials tbody tr", 13).await;
        assert_eq!(
            browser
                .execute("return window.stillTheSamePage === true;", vec![])
                .await
                .unwrap(),
            json!(true),
            "the page reloaded"
        );
        assert_eq!(
            text(&browser, "#progress [data-count='completed'] dd").await,
            "12"
        );
        // The slice follows the new trial count.
        wait_for(
            &browser,
            "the slice to refit",
            "return document.getElementById('slice-note').textContent;",
            |v| {
                v.as_str()
                    .is_some_and(|t| t.contains("for 12 completed trials"))
            },
        )
        .await;
        screenshot(&browser, &shots_dir(), "live-after.png").await;
        finish(browser, None).await;
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_server_with_tokens_gets_a_token_prompt_then_works_with_a_read_token() {
    with_browser(|driver| async move {
        let admin = format!("ubo_{}", "a1B2c3D4e5".repeat(5).get(..43).unwrap());
        let Served { server, _dir } = serve(&["--bootstrap-token", &admin]).await;
        let lab = Client::new(server.client.base())
            .unwrap()
            .with_token(admin)
            .unwrap();
        let study = run_study(&lab, "guarded-2d").await;
        let viewer = lab.create_token("viewer", TokenScope::Read).await.unwrap();

        let browser = driver.session().await;
        browser.goto(&server.client.url("/")).await.unwrap();
        wait_for(
            &browser,
            "the token prompt",
            "return !document.getElementById('token-prompt').hidden;",
            |v| v.as_bool() == Some(true),
        )
        .await;
        let why = text(&browser, "#token-why").await;
        assert!(why.contains("needs an API token"), "{why}");
        assert_eq!(count(&browser, "#studies tbody tr").await, 0);
        screenshot(&browser, &shots_dir(), "token-prompt.png").await;

        browser
            .find(Locator::Id("token-input"))
            .await
            .unwrap()
            .send_keys(&viewer.secret)
            .await
            .unwrap();
        browser
            .find(Locator::Css("#token-form button[type=submit]"))
            .await
            .unwrap()
            .click()
            .await
            .unwrap();
        wait_count(&browser, "#studies tbody tr", 1).await;
        assert_eq!(
            text(
                &browser,
                &format!(
                    "#studies tr[data-study='{}'] td[data-col='total']",
                    study.id
                )
            )
            .await,
            "12"
        );
        assert_eq!(text(&browser, "#token-toggle").await, "API token: set");
        // The token stays with the tab: the study page (predict included) works with it.
        open_study_page(&browser, &server, study.id).await;
        screenshot(&browser, &shots_dir(), "token-study.png").await;

        // The only errors are the refused calls before the token (Chromium logs them).
        finish(browser, Some(401)).await;
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pages_and_assets_have_strict_headers_and_unknown_ones_are_404_problems() {
    // A server with tokens: the pages themselves need none.
    let admin = format!("ubo_{}", "Z".repeat(43));
    let Served { server, _dir } = serve(&["--bootstrap-token", &admin]).await;
    let http = server.client.http();
    for (path, content_type) in [
        ("/", "text/html; charset=utf-8"),
        ("/studies/7", "text/html; charset=utf-8"),
        ("/assets/dashboard.js", "text/javascript; charset=utf-8"),
        ("/assets/slice.js", "text/javascript; charset=utf-8"),
        ("/assets/dashboard.css", "text/css; charset=utf-8"),
    ] {
        let r = http.get(server.client.url(path)).send().await.unwrap();
        assert_eq!(r.status(), 200, "{path}");
        let h = r.headers();
        assert_eq!(h["content-type"], content_type, "{path}");
        assert_eq!(h["x-content-type-options"], "nosniff", "{path}");
        assert_eq!(h["cache-control"], "no-cache", "{path}");
        let csp = h["content-security-policy"].to_str().unwrap();
        assert!(
            csp.starts_with(
                "default-src 'self'; img-src 'self' data:; style-src 'self'; script-src 'self'"
            ),
            "{path}: {csp}"
        );
        // Revalidation is a bodiless 304.
        let etag = h["etag"].clone();
        let again = http
            .get(server.client.url(path))
            .header("if-none-match", etag)
            .send()
            .await
            .unwrap();
        assert_eq!(again.status(), 304, "{path}");
    }
    for path in [
        "/assets/nope.js",
        "/assets/..%2Fdashboard.rs",
        "/studies/abc",
        "/studies/1/x",
    ] {
        let r = http.get(server.client.url(path)).send().await.unwrap();
        let problem = common::problem(r, 404).await;
        assert_eq!(problem.kind, "/problems/route-not-found", "{path}");
    }
}

/// README screenshots of a running server's study: `study.png` (the top of its page) and
/// `slice.png` (its model slice), 1400x1000, into `UBO_DASHBOARD_SHOTS`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs UBO_DASHBOARD_URL, UBO_DASHBOARD_STUDY and UBO_DASHBOARD_SHOTS"]
async fn readme_screenshots() {
    let vars = [
        "UBO_DASHBOARD_URL",
        "UBO_DASHBOARD_STUDY",
        "UBO_DASHBOARD_SHOTS",
    ]
    .map(std::env::var);
    let [Ok(base), Ok(study), Ok(shots)] = vars else {
        println!("skipping: set UBO_DASHBOARD_URL, UBO_DASHBOARD_STUDY and UBO_DASHBOARD_SHOTS");
        return;
    };
    with_browser(|driver| async move {
        let shots = PathBuf::from(shots);
        std::fs::create_dir_all(&shots).unwrap();
        let browser = driver.session().await;
        // A 1400 x 1000 viewport: the window is that plus the browser's own bars.
        let bars = browser
            .execute("return window.outerHeight - window.innerHeight;", vec![])
            .await
            .unwrap()
            .as_u64()
            .unwrap_or(0);
        browser.set_window_size(1400, 1000 + bars as u32).await.unwrap();
        if let Ok(token) = std::env::var("UBO_TOKEN") {
            // The token goes into the tab's sessionStorage before the page polls.
            browser.goto(&format!("{}/assets/dashboard.css", base.trim_end_matches('/'))).await.unwrap();
            browser
                .execute("sessionStorage.setItem('ubo.token', arguments[0]); return true;", vec![json!(token)])
                .await
                .unwrap();
        }
        browser
            .goto(&format!("{}/studies/{study}", base.trim_end_matches('/')))
            .await
            .unwrap();
        wait_for(&browser, "the trials", "return document.querySelectorAll('#trials tbody tr').length;", |v| {
            v.as_u64().is_some_and(|n| n > 0)
        })
        .await;
        wait_slice_ready(&browser).await;
        screenshot(&browser, &shots, "study.png").await;
        // The slice section scrolled to the top of the window.
        browser
            .execute(
                "document.getElementById('slice-section').scrollIntoView({block: 'start'}); return true;",
                vec![],
            )
            .await
            .unwrap();
        tokio::time::sleep(Duration::from_millis(300)).await;
        screenshot(&browser, &shots, "slice.png").await;
        finish(browser, None).await;
    })
    .await;
}
