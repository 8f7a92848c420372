//! The Python examples (only `eclipse-zenoh` and the standard library) against a real
//! server, with the interpreter of [`python`].

#![allow(clippy::unwrap_used)]

use fleetsim_proto::control::ClockMode;
use fleetsim_tests::*;
use std::process::Command;

/// Run an example to completion (bounded); returns its stdout.
fn run_example(script: &str, endpoint: &str, world: &str, extra: &[&str]) -> String {
    let mut c = Command::new(python());
    c.arg(repo().join("examples/python").join(script))
        .args(["--endpoint", endpoint, "--world", world])
        .args(extra);
    run_python(script, c)
}

async fn mixed_server(world: &str) -> TestServer {
    let mut cfg = config(world, ClockMode::Realtime);
    cfg.robots = fleetsim_server::Config::embedded().unwrap().robots;
    TestServer::start(cfg).await.unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn python_lockstep_fleet_matches_the_closed_form() {
    let server = mixed_server("py-lock").await;
    let (ep, w) = (server.endpoint.clone(), server.world.clone());
    let out = tokio::task::spawn_blocking(move || run_example("lockstep_fleet.py", &ep, &w, &[]))
        .await
        .unwrap();
    for kind in [
        "differential",
        "diff_dynamics",
        "synchronous",
        "tricycle",
        "ackermann",
        "omni3",
        "mecanum",
    ] {
        assert!(out.contains(&format!("py-{kind}")), "{out}");
    }
    assert!(out.contains("differential vs closed form"), "{out}");
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn python_square_returns_to_its_start() {
    let server = mixed_server("py-square").await;
    let (ep, w) = (server.endpoint.clone(), server.world.clone());
    let out =
        tokio::task::spawn_blocking(move || run_example("square.py", &ep, &w, &["--side", "0.5"]))
            .await
            .unwrap();
    let gap: f64 = out
        .lines()
        .find_map(|l| l.strip_prefix("square done: back within "))
        .and_then(|l| l.split(' ').next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("{out}"));
    assert!(gap < 0.1, "{out}");
    assert_eq!(out.matches("corner").count(), 4);
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn python_prints_frames() {
    let server = mixed_server("py-frames").await;
    let (ep, w) = (server.endpoint.clone(), server.world.clone());
    let out =
        tokio::task::spawn_blocking(move || run_example("frames.py", &ep, &w, &["--count", "3"]))
            .await
            .unwrap();
    assert_eq!(
        out.lines()
            .filter(|l| l.starts_with("frame server=s0"))
            .count(),
        3,
        "{out}"
    );
    assert!(out.contains("robots=7"), "{out}");
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn python_dead_reckoning_from_encoder_counts_matches_the_server() {
    let server = mixed_server("py-odom").await;
    let (ep, w) = (server.endpoint.clone(), server.world.clone());
    let out = tokio::task::spawn_blocking(move || run_example("odometry.py", &ep, &w, &[]))
        .await
        .unwrap();
    let number = |prefix: &str| -> f64 {
        let line = out
            .lines()
            .find(|l| l.starts_with(prefix))
            .unwrap_or_else(|| panic!("no {prefix:?} in:\n{out}"));
        line[prefix.len()..]
            .split_whitespace()
            .next()
            .unwrap()
            .trim_end_matches(',')
            .parse()
            .unwrap()
    };
    // The same counts, the same equations: the same estimate.
    assert!(number("own estimate vs server estimate: ") < 1e-9, "{out}");
    // Radius errors of ∓1 % drift the estimate by centimetres over a metre.
    let drift = number("server estimate vs truth: ");
    assert!(drift > 0.005 && drift < 0.2, "{out}");
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn python_exclusive_control_refuses_a_second_session() {
    let server = mixed_server("py-excl").await;
    let (ep, w) = (server.endpoint.clone(), server.world.clone());
    let out = tokio::task::spawn_blocking(move || run_example("exclusive.py", &ep, &w, &[]))
        .await
        .unwrap();
    assert!(out.contains("refused: not_controller diff"), "{out}");
    assert!(out.contains("owner drives: vx 0.3"), "{out}");
    assert!(
        out.contains("released: controller liveliness token disappeared"),
        "{out}"
    );
    assert!(out.contains("other drives: vx 0.2"), "{out}");
    server.stop().await.unwrap();
}

/// `examples/python/lidar.py`: a closed loop on a lidar in lockstep, with only
/// `eclipse-zenoh` — the scan in each step's reply stops the robot 0.5 m from another.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn python_stops_a_robot_by_its_lidar() {
    let server = mixed_server("py-lidar").await;
    let (ep, w) = (server.endpoint.clone(), server.world.clone());
    let out = tokio::task::spawn_blocking(move || run_example("lidar.py", &ep, &w, &[]))
        .await
        .unwrap();
    let line = out
        .lines()
        .find_map(|l| l.strip_prefix("stopped after "))
        .unwrap_or_else(|| panic!("{out}"));
    let numbers: Vec<f64> = line.split(' ').filter_map(|w| w.parse().ok()).collect();
    // [steps, lidar range, true gap]
    let (ahead, gap) = (numbers[1], numbers[2]);
    assert!(ahead <= 0.5 && ahead > 0.49, "{out}");
    // The scan in the reply is at most one scan period (0.02 s at 0.3 m/s) old.
    assert!((ahead - gap).abs() < 0.01, "{out}");
    let on_key: usize = out
        .lines()
        .find_map(|l| l.strip_prefix("scans on the key: "))
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or_else(|| panic!("{out}"));
    assert!(on_key > 0, "{out}");
    server.stop().await.unwrap();
}

/// The `fleetsim` package's pytest suite (python/tests) against a server with columnar
/// frames, the package from this tree (`PYTHONPATH=python`).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_python_package_passes_its_pytest_suite() {
    let mut cfg = config("py-package", ClockMode::Realtime);
    cfg.world.frame_encoding = fleetsim_proto::codec::FrameEncoding::Columns;
    let server = TestServer::start(cfg).await.unwrap();
    let (ep, w) = (server.endpoint.clone(), server.world.clone());
    let stdout = tokio::task::spawn_blocking(move || {
        let mut c = Command::new(python());
        c.args(["-m", "pytest", "-q", "-p", "no:cacheprovider", "tests"])
            .current_dir(repo().join("python"))
            .env("PYTHONPATH", repo().join("python"))
            .env("FLEETSIM_ENDPOINT", &ep)
            .env("FLEETSIM_WORLD", &w);
        run_python("pytest", c)
    })
    .await
    .unwrap();
    let last = stdout
        .lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .unwrap_or("");
    assert!(
        last.contains("passed") && !last.contains("failed") && !last.contains("skipped"),
        "{last}"
    );
    server.stop().await.unwrap();
}

/// The RL example: a 100-robot PettingZoo fleet rolls out an episode, and the scripted
/// policy brings every robot to its goal.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_rl_example_brings_a_100_robot_fleet_to_its_goals() {
    let server = TestServer::start(config("py-rl", ClockMode::Realtime))
        .await
        .unwrap();
    let (ep, w) = (server.endpoint.clone(), server.world.clone());
    let stdout = tokio::task::spawn_blocking(move || {
        let mut c = Command::new(python());
        c.env("PYTHONPATH", repo().join("python"))
            .arg(repo().join("examples/python/rl_rollout.py"))
            .args(["--endpoint", &ep, "--world", &w, "--episodes", "1"]);
        run_python("rl_rollout.py", c)
    })
    .await
    .unwrap();
    assert!(
        stdout.contains("episode 0: 100/100 robots reached their goal"),
        "{stdout}"
    );
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_protocols_worked_example_runs_as_written() {
    // PROTOCOL.md §8's Python, taken from the document itself, with only the world and
    // the endpoint changed: it must run and print what its comment says.
    let doc = std::fs::read_to_string(repo().join("PROTOCOL.md")).unwrap();
    let section = doc
        .split("## 8. Worked example")
        .nth(1)
        .expect("PROTOCOL.md has its §8");
    let code = section
        .split("```python\n")
        .nth(1)
        .and_then(|s| s.split("```").next())
        .expect("§8 has a Python block");
    let comment = code
        .lines()
        .find(|l| l.trim_start().starts_with("# {'x'"))
        .expect("§8 prints its pose in a comment");
    let theta = comment
        .split("'theta': ")
        .nth(1)
        .and_then(|s| s.split('}').next())
        .expect("the comment gives theta");
    let server = mixed_server("py-doc").await;
    assert!(code.contains("\"fleetsim/demo\"") && code.contains("tcp/127.0.0.1:7447"));
    let script = code
        .replace(
            "\"fleetsim/demo\"",
            &format!("\"fleetsim/{}\"", server.world),
        )
        .replace("tcp/127.0.0.1:7447", &server.endpoint);
    let mut c = Command::new(python());
    c.args(["-c", &script]);
    let out = tokio::task::spawn_blocking(move || run_python("PROTOCOL.md §8", c))
        .await
        .unwrap();
    assert!(
        out.contains(&format!("'theta': {theta}")),
        "§8 promises theta {theta}; it printed:\n{out}"
    );
    assert!(out.contains("'x': 0.3180980"), "{out}");
    server.stop().await.unwrap();
}
