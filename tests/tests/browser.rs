//! The web viewer in a real browser: `fleetsim-rerun --demo --serve` opened in headless
//! Chromium (Debian's `chromium`, driven by `playwright-core` from `tests/browser/`), and
//! a screenshot taken. Set `FLEETSIM_SCREENSHOT=path.png` to keep the screenshot (this is
//! how `docs/viewer.png` was made).
//!
//! Needs `/usr/bin/chromium`, `node` and `npm install` in `tests/browser/` (`.ci/run` does
//! all three). Outside CI a machine without them skips this test with a notice; under
//! CI (`CI` set) their absence fails it.

#![allow(clippy::unwrap_used)]

use fleetsim_tests::*;
use std::process::Command;
use std::time::{Duration, Instant};

fn prerequisites() -> Result<(), String> {
    if !std::path::Path::new("/usr/bin/chromium").exists() {
        return Err("no /usr/bin/chromium (apt-get install chromium)".into());
    }
    if !repo()
        .join("tests/browser/node_modules/playwright-core")
        .exists()
    {
        return Err("no playwright-core (npm install in tests/browser)".into());
    }
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_web_viewer_renders_a_mixed_fleet() {
    if let Err(missing) = prerequisites() {
        assert!(
            std::env::var_os("CI").is_none(),
            "browser test prerequisites: {missing}"
        );
        eprintln!("SKIPPED the browser test: {missing}");
        return;
    }
    // The demo (server, mixed fleet, demo motions) served to the web viewer, every
    // server on 127.0.0.1 and a free port.
    let listen = endpoint(free_port());
    let (web, grpc) = (free_port().to_string(), free_port().to_string());
    let argv: Vec<std::ffi::OsString> = [
        "fleetsim-rerun",
        "--demo",
        "--serve",
        "--duration",
        "240",
        "-l",
        &listen,
        "--web-port",
        &web,
        "--grpc-port",
        &grpc,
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
    let deadline = Instant::now() + WAIT;
    while std::net::TcpStream::connect(format!("127.0.0.1:{web}")).is_err() {
        assert!(
            Instant::now() < deadline,
            "the web viewer never listened on {web}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    // Let the demo move for a while so that trails show.
    tokio::time::sleep(Duration::from_secs(5)).await;

    let shot = std::env::var_os("FLEETSIM_SCREENSHOT")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| {
            std::env::temp_dir().join(format!("fleetsim-viewer-{}.png", std::process::id()))
        });
    let script = repo().join("tests/browser/screenshot.mjs");
    let shot2 = shot.clone();
    let out = tokio::task::spawn_blocking(move || {
        Command::new("node")
            .arg(script)
            .arg(url)
            .arg(&shot2)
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
    let size = std::fs::metadata(&shot).unwrap().len();
    // A blank page is a few kB; the rendered viewer with a fleet is far larger.
    assert!(size > 40_000, "screenshot of {size} bytes looks blank");
    let _ = stop.send(());
    tokio::time::timeout(WAIT, app)
        .await
        .unwrap()
        .unwrap()
        .unwrap();
}
