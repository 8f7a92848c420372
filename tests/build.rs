//! Whether the browser test can run here: `cfg(fleetsim_browser)` when a `chromium` (or
//! `chromium-browser`) executable is on `PATH` and `npm install` has put `playwright-core`
//! under `browser/node_modules`. Without them the test is ignored, with the reason in
//! the test output. Under CI (`CI` set) the cfg is always on, so that missing tools fail
//! the test instead of skipping it (`.ci/run` installs both before it builds).

use std::path::PathBuf;

/// The first `name` executable on `PATH`.
fn on_path(name: &str) -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .map(|dir| dir.join(name))
        .find(|p| p.is_file())
}

fn main() {
    println!("cargo:rustc-check-cfg=cfg(fleetsim_browser)");
    println!("cargo:rerun-if-env-changed=PATH");
    println!("cargo:rerun-if-env-changed=CI");
    println!("cargo:rerun-if-changed=browser/node_modules");
    println!("cargo:rerun-if-changed=build.rs");
    let manifest = std::env::var_os("CARGO_MANIFEST_DIR").map(PathBuf::from);
    let playwright = manifest
        .as_deref()
        .map(|m| m.join("browser/node_modules/playwright-core"))
        .is_some_and(|p| p.is_dir());
    let chromium = on_path("chromium").or_else(|| on_path("chromium-browser"));
    if let Some(c) = &chromium {
        println!("cargo:rustc-env=FLEETSIM_CHROMIUM={}", c.display());
    }
    let ci = std::env::var_os("CI").is_some();
    if (chromium.is_some() && playwright) || ci {
        println!("cargo:rustc-cfg=fleetsim_browser");
    }
}
