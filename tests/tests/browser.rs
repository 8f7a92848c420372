//! The web viewer in a real browser: `fleetsim-rerun --demo --serve` opened in headless
//! Chromium (Debian's `chromium`, driven by `playwright-core` from `tests/browser/`), and
//! a screenshot taken. Set `FLEETSIM_SCREENSHOT=path.png` to keep the screenshot.
//! (`docs/viewer.png` is the same script's screenshot of a 15 s demo recording,
//! `fleetsim-rerun --demo --duration 15 --save demo.rrd`, served by `rerun --serve-web`,
//! so that its trails view has trails to show.)
//!
//! Needs `chromium` on `PATH`, `node` and `npm install` in `tests/browser/` (`.ci/run`
//! does all three before it builds). `tests/build.rs` looks for them: without them the
//! test is ignored, and says why; under CI (`CI` set) it always runs, and their absence
//! fails it.

#![allow(clippy::unwrap_used)]

use fleetsim_client::Client;
use fleetsim_proto::DriveKind;
use fleetsim_tests::*;
use std::collections::BTreeMap;
use std::process::Command;
use std::time::{Duration, Instant};

/// Chromium as the build found it (`tests/build.rs`), or `/usr/bin/chromium`.
fn chromium() -> std::path::PathBuf {
    option_env!("FLEETSIM_CHROMIUM")
        .unwrap_or("/usr/bin/chromium")
        .into()
}

fn prerequisites() -> Result<(), String> {
    if !chromium().is_file() {
        return Err(format!(
            "no Chromium at {} (apt-get install chromium)",
            chromium().display()
        ));
    }
    if !repo()
        .join("tests/browser/node_modules/playwright-core")
        .exists()
    {
        return Err("no playwright-core (npm install in tests/browser)".into());
    }
    Ok(())
}

/// One browser at a time: each renders in software on the machine's cores.
static BROWSER: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

/// Open `url` in headless Chromium (`tests/browser/screenshot.mjs`: until the viewer has
/// rendered and gone quiet, at most 150 s) and save a screenshot to `shot`; its bytes.
async fn screenshot(url: String, shot: std::path::PathBuf) -> Vec<u8> {
    let _one = BROWSER.lock().await;
    let script = repo().join("tests/browser/screenshot.mjs");
    let path = shot.clone();
    let out = tokio::task::spawn_blocking(move || {
        Command::new("node")
            .env("CHROMIUM", chromium())
            .arg(script)
            .arg(url)
            .arg(&path)
            .arg("150")
            .output()
    })
    .await
    .unwrap()
    .unwrap();
    assert!(
        out.status.success(),
        "screenshot failed: {}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    std::fs::read(&shot).unwrap()
}

/// The demo app serving the web viewer on ports it bound itself: `(web port, the demo
/// server's endpoint, stop, task)`. Ports found taken are tried again with others.
async fn serve_demo() -> (
    u16,
    String,
    String,
    tokio::sync::oneshot::Sender<()>,
    tokio::task::JoinHandle<anyhow::Result<()>>,
) {
    for attempt in 1..=BIND_TRIES {
        let listen = endpoint(port());
        let (web, grpc) = (port(), port());
        let argv: Vec<std::ffi::OsString> = [
            "fleetsim-rerun",
            "--demo",
            "--serve",
            "--duration",
            "240",
            "-l",
            &listen,
            "--web-port",
            &web.to_string(),
            "--grpc-port",
            &grpc.to_string(),
        ]
        .iter()
        .map(Into::into)
        .collect();
        let args = fleetsim_rerun::app::parse(argv).unwrap();
        let url = args.web_url();
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let app = tokio::spawn(fleetsim_rerun::app::run(args, async move {
            let _ = stopped.await;
        }));
        // Until the web viewer answers, or the app gives up (a port it could not bind).
        let deadline = Instant::now() + WAIT;
        loop {
            if app.is_finished() {
                let err = match app.await.unwrap() {
                    Ok(()) => panic!("the demo app stopped before serving"),
                    Err(e) => format!("{e:#}"),
                };
                assert!(
                    address_in_use(&err) && attempt < BIND_TRIES,
                    "the demo app failed (try {attempt}): {err}"
                );
                break;
            }
            if std::net::TcpStream::connect(("127.0.0.1", web)).is_ok() {
                return (web, url, listen, stop, app);
            }
            assert!(
                Instant::now() < deadline,
                "the web viewer never listened on {web}"
            );
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }
    unreachable!("the last try returns or panics")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[cfg_attr(
    not(fleetsim_browser),
    ignore = "needs chromium on PATH and `npm install` in tests/browser (.ci/run installs both)"
)]
async fn the_web_viewer_renders_a_mixed_fleet() {
    // Run (not ignored) only when the build found the tools, or under CI, or when asked
    // for with `--ignored`: missing tools now are a failure.
    if let Err(missing) = prerequisites() {
        panic!("browser test prerequisites: {missing}");
    }
    // The demo (server, mixed fleet, demo motions) served to the web viewer, every
    // server on 127.0.0.1.
    let (_web, url, listen, stop, app) = serve_demo().await;
    // Let the demo move until every robot has left a trail: 1 m of path each.
    let client = Client::connect(client_settings(&listen)).await.unwrap();
    let world = client.world("demo").unwrap();
    let mut frames = world.frames().await.unwrap();
    let mut last: BTreeMap<String, (f64, f64)> = BTreeMap::new();
    let mut path: BTreeMap<String, f64> = BTreeMap::new();
    frames
        .next_where(WAIT, |f| {
            for s in &f.robots {
                let (x, y) = (s.pose.x, s.pose.y);
                if let Some((x0, y0)) = last.insert(s.id.clone(), (x, y)) {
                    *path.entry(s.id.clone()).or_default() += (x - x0).hypot(y - y0);
                }
            }
            !path.is_empty() && path.len() == f.robots.len() && path.values().all(|&d| d >= 1.0)
        })
        .await
        .unwrap_or_else(|| panic!("the demo robots never moved 1 m each: {path:?}"));
    drop(frames);
    let _ = client.close().await;

    let shot = std::env::var_os("FLEETSIM_SCREENSHOT")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| {
            std::env::temp_dir().join(format!("fleetsim-viewer-{}.png", std::process::id()))
        });
    let size = screenshot(url, shot).await.len();
    // A blank page is a few kB; the rendered viewer with a fleet is far larger.
    assert!(size > 40_000, "screenshot of {size} bytes looks blank");
    let _ = stop.send(());
    tokio::time::timeout(WAIT, app)
        .await
        .unwrap()
        .unwrap()
        .unwrap();
}

/// rerun's own viewer binary, from the Python environment the tests use: the one that
/// rerun-sdk's `rerun` script runs as a child (started directly, so that killing it
/// leaves no viewer behind).
fn rerun_cli() -> std::path::PathBuf {
    let out = Command::new(python())
        .args([
            "-c",
            "import os, rerun_cli; print(os.path.join(os.path.dirname(rerun_cli.__file__), 'rerun'))",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "rerun-sdk's rerun_cli is not importable"
    );
    String::from_utf8_lossy(&out.stdout).trim().into()
}

/// Pixels of `png` within 16 of `rgb` in every channel.
fn pixels_of(png: &[u8], rgb: [u8; 3]) -> usize {
    let img = image::load_from_memory(png).unwrap().to_rgb8();
    img.pixels()
        .filter(|p| p.0.iter().zip(rgb).all(|(&a, b)| a.abs_diff(b) <= 16))
        .count()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[cfg_attr(
    not(fleetsim_browser),
    ignore = "needs chromium on PATH and `npm install` in tests/browser (.ci/run installs both)"
)]
async fn the_web_viewer_opens_a_recording_of_the_10k_example() {
    if let Err(missing) = prerequisites() {
        panic!("browser test prerequisites: {missing}");
    }
    let rerun = rerun_cli();
    assert!(
        rerun.is_file(),
        "no rerun viewer at {} (pip install rerun-sdk)",
        rerun.display()
    );
    // examples/fleet-10k.toml as shipped, on a loopback port of its own.
    let mut config =
        fleetsim_server::config::Config::load(&repo().join("examples/fleet-10k.toml")).unwrap();
    config.zenoh.listen = vec![endpoint(port())];
    config.zenoh.connect.clear();
    config.zenoh.multicast_scouting = false;
    let server = TestServer::start(config).await.unwrap();
    let (client, world) = server.connect().await.unwrap();
    let robots: usize = world.stats().await.unwrap().iter().map(|s| s.robots).sum();
    assert_eq!(robots, 10_000, "the example's fleet");
    drop(world);
    let _ = client.close().await;

    // `fleetsim-rerun --world big --hz 10`, 30 frames (3 s), to an .rrd.
    let dir = std::env::temp_dir().join(format!("fleetsim-browser-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let rrd = dir.join("big.rrd");
    tokio::time::timeout(
        Duration::from_secs(120),
        fleetsim_tests::record("big", &server.endpoint, 10, 30, &rrd),
    )
    .await
    .expect("30 frames logged within 120 s")
    .unwrap();
    server.stop().await.unwrap();
    let bytes = std::fs::metadata(&rrd).unwrap().len();
    assert!(bytes > 1_000_000, "a 10k-robot recording of {bytes} bytes");

    // rerun serves the recording and the web viewer, on 127.0.0.1 only.
    let (web, grpc, _viewer) = 'serve: {
        for attempt in 1..=BIND_TRIES {
            let (web, grpc) = (port(), port());
            let mut child = KillOnDrop(
                Command::new(&rerun)
                    .args(["--bind", "127.0.0.1", "--serve-web", "--web-viewer-port"])
                    .arg(web.to_string())
                    .arg("--port")
                    .arg(grpc.to_string())
                    .arg(&rrd)
                    .stdout(std::process::Stdio::null())
                    .stderr(std::process::Stdio::piped())
                    .spawn()
                    .unwrap(),
            );
            let deadline = Instant::now() + WAIT;
            loop {
                if let Some(status) = child.0.try_wait().unwrap() {
                    let mut err = String::new();
                    if let Some(mut e) = child.0.stderr.take() {
                        let _ = std::io::Read::read_to_string(&mut e, &mut err);
                    }
                    assert!(
                        address_in_use(&err) && attempt < BIND_TRIES,
                        "rerun exited ({status}, try {attempt}): {err}"
                    );
                    break;
                }
                if std::net::TcpStream::connect(("127.0.0.1", web)).is_ok()
                    && std::net::TcpStream::connect(("127.0.0.1", grpc)).is_ok()
                {
                    break 'serve (web, grpc, child);
                }
                assert!(Instant::now() < deadline, "rerun never listened on {web}");
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        }
        unreachable!("the last try returns or panics")
    };
    let url =
        format!("http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}%2Fproxy");
    let png = screenshot(url, dir.join("big.png")).await;
    // Every drive type of the example covers its share of the map in its own colour
    // (an empty viewer has none of them: at most a few dozen pixels of its own blue).
    for kind in [
        DriveKind::Differential,
        DriveKind::Ackermann,
        DriveKind::Tricycle,
        DriveKind::Omni3,
        DriveKind::Mecanum,
    ] {
        let n = pixels_of(&png, fleetsim_rerun::draw::color(kind));
        assert!(
            n >= 500,
            "{} robots cover {n} pixels of the screenshot",
            kind.as_str()
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
