//! The `fleetsim` CLI, run in-process against a real server.

#![allow(clippy::unwrap_used)]

use clap::Parser;
use fleetsim_client::cli::{run, Args};
use fleetsim_proto::control::ClockMode;
use fleetsim_tests::*;

async fn cli(endpoint: &str, world: &str, args: &[&str]) -> anyhow::Result<String> {
    let mut argv = vec!["fleetsim", "--world", world, "-e", endpoint];
    argv.extend_from_slice(args);
    let mut out = Vec::new();
    run(Args::try_parse_from(argv)?, &mut out).await?;
    Ok(String::from_utf8(out)?)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cli_commands_against_a_server() {
    let mut cfg = config("cli", ClockMode::Lockstep);
    cfg.robots = mixed_specs("");
    let server = TestServer::start(cfg).await.unwrap();
    let (ep, w) = (server.endpoint.clone(), server.world.clone());

    let list = cli(&ep, &w, &["list"]).await.unwrap();
    assert_eq!(list.lines().count(), 8, "{list}");
    assert!(list.contains("ackermann"));
    let only = cli(&ep, &w, &["list", "--filter", "drive=omni3"])
        .await
        .unwrap();
    assert_eq!(only.lines().count(), 2, "{only}");

    let out = cli(
        &ep,
        &w,
        &[
            "spawn",
            "--id",
            "c1",
            "--drive",
            "differential",
            "--param",
            "wheel_separation=0.5",
            "--param",
            "wheel_radius=0.05",
            "--x",
            "-2",
            "--y",
            "1",
        ],
    )
    .await
    .unwrap();
    assert_eq!(out.trim(), "spawned c1");
    let dir = std::env::temp_dir().join(format!("fleetsim-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("robots.toml");
    std::fs::write(
        &file,
        "[[robot]]\nid = \"t1\"\ndrive = { type = \"omni3\", wheel_radius = 0.03, base_radius = 0.15 }\n",
    )
    .unwrap();
    let out = cli(&ep, &w, &["spawn", "--toml", file.to_str().unwrap()])
        .await
        .unwrap();
    assert_eq!(out.trim(), "spawned t1");

    let out = cli(
        &ep,
        &w,
        &[
            "step",
            "100",
            "--cmd",
            r#"c1={"type":"wheels","left":0.5,"right":0.5}"#,
        ],
    )
    .await
    .unwrap();
    let row = out.lines().find(|l| l.starts_with("c1 ")).unwrap();
    let x: f64 = row.split_whitespace().nth(2).unwrap().parse().unwrap();
    assert!((x - (-1.5)).abs() < 1e-3, "{row}");

    let out = cli(
        &ep,
        &w,
        &["drive", "t1", "--twist", "0.1", "0", "0", "--duration", "1"],
    )
    .await
    .unwrap();
    let row = out.lines().find(|l| l.starts_with("t1 ")).unwrap();
    let x: f64 = row.split_whitespace().nth(2).unwrap().parse().unwrap();
    assert!((x - 0.1).abs() < 2e-3, "{row}");

    let out = cli(&ep, &w, &["goto", "differential", "1", "1", "1.5"])
        .await
        .unwrap();
    assert!(out.starts_with("arrived"), "{out}");

    let out = cli(&ep, &w, &["stats"]).await.unwrap();
    assert!(out.contains("\"robots\": 9"), "{out}");
    let out = cli(&ep, &w, &["despawn", "c1", "t1"]).await.unwrap();
    assert_eq!(out.trim(), "despawned c1, t1");
    let out = cli(&ep, &w, &["mode", "realtime"]).await.unwrap();
    assert!(out.contains("realtime running"), "{out}");
    let out = cli(&ep, &w, &["pause"]).await.unwrap();
    assert!(out.contains("paused"), "{out}");
    let out = cli(&ep, &w, &["resume"]).await.unwrap();
    assert!(out.contains("running"), "{out}");
    let out = cli(&ep, &w, &["watch", "--count", "3", "--hz", "10"])
        .await
        .unwrap();
    assert_eq!(
        out.matches("\x1b[H\x1b[2J").count(),
        3,
        "refreshes in place"
    );
    assert!(out.contains("mecanum"), "{out}");
    // A paused world publishes no states: watch shows the robots as they stand.
    cli(&ep, &w, &["pause"]).await.unwrap();
    let out = cli(&ep, &w, &["watch", "--count", "1", "--hz", "10"])
        .await
        .unwrap();
    assert!(out.contains("mecanum"), "{out}");
    cli(&ep, &w, &["resume"]).await.unwrap();
    // The Zenoh options may come after the subcommand too.
    let out = cli(&ep, "nobody", &["list", "--world", &w, "-e", &ep])
        .await
        .unwrap();
    assert!(out.contains("mecanum"), "{out}");

    // A command out of the robot's range is refused by the robot's own drive model
    // before anything is sent (it exited 0 with the robot unmoved).
    let err = cli(
        &ep,
        &w,
        &[
            "drive",
            "differential",
            "--cmd",
            r#"{"type":"wheels","left":50,"right":1}"#,
            "--duration",
            "5",
        ],
    )
    .await
    .unwrap_err();
    let err = format!("{err:#}");
    assert!(
        err.contains("refuses the command") && err.contains("out_of_range"),
        "{err}"
    );

    // A put has no reply: a command the server refuses while the drive runs (its robot
    // despawned) comes back from its events, and the drive fails with it.
    let (client, world) = server.connect().await.unwrap();
    let synchronous = world.robot("synchronous").unwrap();
    let start = synchronous.state().await.unwrap().pose;
    let (ep2, w2) = (ep.clone(), w.clone());
    let drive = tokio::spawn(async move {
        cli(
            &ep2,
            &w2,
            &[
                "drive",
                "synchronous",
                "--twist",
                "0.2",
                "0",
                "0",
                "--duration",
                "60",
            ],
        )
        .await
    });
    eventually("the drive to move the robot", || async {
        let p = synchronous.state().await.ok()?.pose;
        ((p.x - start.x).hypot(p.y - start.y) > 0.01).then_some(())
    })
    .await
    .unwrap();
    world.despawn(&["synchronous"]).await.unwrap();
    let err = tokio::time::timeout(WAIT, drive)
        .await
        .expect("the drive ends once its robot is gone")
        .unwrap()
        .unwrap_err();
    assert!(err.to_string().contains("unknown_robot"), "{err}");
    client.close().await.unwrap();

    // goto in a fast world is refused, saying why, rather than never arriving.
    cli(&ep, &w, &["mode", "fast"]).await.unwrap();
    let err = cli(&ep, &w, &["goto", "diff", "1", "0", "0"])
        .await
        .unwrap_err();
    assert!(err.to_string().contains("runs fast"), "{err}");
    cli(&ep, &w, &["mode", "lockstep"]).await.unwrap();

    // Server errors come back with their code; no server gives a clear message.
    let err = cli(&ep, &w, &["despawn", "ghost"]).await.unwrap_err();
    assert!(err.to_string().contains("unknown_robot"), "{err}");
    let err = cli(&endpoint(port()), "nobody", &["--timeout", "0.5", "list"])
        .await
        .unwrap_err();
    assert!(
        err.to_string().contains("no fleetsim server answered"),
        "{err}"
    );
    server.stop().await.unwrap();
}

#[test]
fn the_cli_refuses_numbers_out_of_range_before_it_connects() {
    let drive = ["fleetsim", "drive", "r", "--twist", "0.1", "0", "0"];
    let with = |extra: &[&'static str]| -> Vec<&'static str> {
        drive.iter().chain(extra).copied().collect()
    };
    for argv in [
        with(&["--duration", "nan"]),
        with(&["--duration", "inf"]),
        with(&["--duration=-1"]),
        with(&["--hz", "0"]),
        with(&["--hz=-5"]),
        with(&["--hz", "nan"]),
        vec!["fleetsim", "watch", "--hz", "inf"],
        vec!["fleetsim", "goto", "r", "1", "1", "0", "--limit", "nan"],
        vec!["fleetsim", "goto", "r", "1", "1", "0", "--tol-position=-1"],
        vec!["fleetsim", "drive", "r", "--twist", "nan", "0", "0"],
        vec!["fleetsim", "drive", "r", "--twist", "1e400", "0", "0"],
        vec!["fleetsim", "goto", "r", "nan", "1", "1"],
        vec![
            "fleetsim",
            "spawn",
            "--id",
            "a",
            "--drive",
            "differential",
            "--x",
            "nan",
        ],
        vec!["fleetsim", "--timeout", "nan", "list"],
        vec!["fleetsim", "--timeout", "0", "list"],
    ] {
        let err = Args::try_parse_from(&argv)
            .expect_err(&argv.join(" "))
            .to_string();
        assert!(err.contains("is not a"), "{argv:?}: {err}");
    }
    assert!(Args::try_parse_from(with(&["--duration", "0.5", "--hz", "0.5"])).is_ok());
    // The Zenoh options, short and long, before or after the subcommand (`mode` is
    // also a subcommand: its argument is not the session mode).
    for argv in [
        &["fleetsim", "-m", "client", "list"][..],
        &[
            "fleetsim",
            "list",
            "-m",
            "client",
            "-e",
            "tcp/127.0.0.1:7447",
        ],
        &["fleetsim", "--mode", "peer", "mode", "lockstep"],
    ] {
        assert!(Args::try_parse_from(argv).is_ok(), "{argv:?}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_cli_refuses_bad_arguments_before_it_asks_a_server() {
    // No server listens here: each mistake must be caught on the command line, with
    // what the server would have said, not as "no server answered".
    let dead = endpoint(port());
    let cases: [(&[&str], &str); 11] = [
        (&["mode", "warp"], "unknown mode"),
        (&["drive", "r", "--cmd", "{bad"], "bad command"),
        (
            &[
                "drive",
                "r",
                "--cmd",
                r#"{"type":"wheels","left":1e400,"right":0}"#,
            ],
            "non_finite",
        ),
        (&["drive", "a b", "--twist", "0", "0", "0"], "invalid_id"),
        (&["despawn", "a/b"], "invalid_id"),
        (&["despawn", "a", "b", "a"], "duplicate_id"),
        (&["spawn", "--toml", "/nonexistent/robots.toml"], "reading"),
        (
            &[
                "spawn",
                "--id",
                "a",
                "--drive",
                "differential",
                "--param",
                "wheel_separation=0.4",
                "--param",
                "wheel_radius=-1",
            ],
            "wheel_radius",
        ),
        (&["list", "--filter", "colour=red"], "colour"),
        (&["step", "0"], "steps"),
        (&["goto", "r", "1e9", "0", "0"], "out_of_range"),
    ];
    for (args, want) in cases {
        let err = cli(&dead, "nobody", args).await.expect_err(&args.join(" "));
        let text = format!("{err:#}");
        assert!(text.contains(want), "{args:?}: {text}");
        assert!(
            !text.contains("no fleetsim server answered"),
            "{args:?}: {text}"
        );
    }
    // And a despawn names at least one robot.
    assert!(Args::try_parse_from(["fleetsim", "despawn"]).is_err());
}

/// A server of the mixed fleet with no command timeout: only a controller token's going,
/// or a `stop`, can stop a robot.
async fn untimed(world: &str, clock: ClockMode) -> TestServer {
    let mut cfg = config(world, clock);
    cfg.robots = mixed_specs("");
    for r in &mut cfg.robots {
        r.command_timeout = Some(0.0);
    }
    TestServer::start(cfg).await.unwrap()
}

/// The CLI in a process of its own, driving robot `differential` at 0.2 m/s for
/// `duration` seconds.
fn drive_process(server: &TestServer, duration: &str) -> std::process::Child {
    std::process::Command::new(env!("CARGO_BIN_EXE_fleetsim-test-cli"))
        .args(["--world", &server.world, "-e", &server.endpoint])
        .args(["drive", "differential", "--twist", "0.2", "0", "0"])
        .args(["--duration", duration])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap()
}

/// SIGINT to a CLI process: it exits 0 saying `fleetsim: interrupted`.
fn interrupt(mut child: std::process::Child) {
    send_signal(&child, "INT");
    let status = wait_exit(&mut child, WAIT).expect("the CLI did not exit on SIGINT");
    assert_eq!(status.code(), Some(0), "{status:?}");
    let mut out = String::new();
    std::io::Read::read_to_string(&mut child.stdout.take().unwrap(), &mut out).unwrap();
    assert!(out.contains("fleetsim: interrupted"), "{out}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ctrl_c_ends_a_drive_cleanly_and_the_robot_stops() {
    let server = untimed("cli-int", ClockMode::Realtime).await;
    let (_c, world) = server.connect().await.unwrap();
    let child = drive_process(&server, "60");
    let robot = world.robot("differential").unwrap();
    eventually("the CLI to drive the robot", || async {
        let s = robot.state().await.ok()?;
        (s.twist.vx > 0.1).then_some(())
    })
    .await
    .unwrap();
    interrupt(child);
    // Its controller token went with it: the robot stops (no timeout could stop it).
    eventually("the robot to stop", || async {
        let s = robot.state().await.ok()?;
        (s.twist.vx == 0.0).then_some(())
    })
    .await
    .unwrap();
    server.stop().await.unwrap();
}

/// In lockstep no time passes between requests, so no controller token's going can stop
/// a robot: an interrupted `drive`, and a `goto` that gives up, leave it stopped by a
/// `stop` command, and the steps that follow do not move it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn in_lockstep_an_interrupted_drive_and_a_goto_given_up_leave_the_robot_stopped() {
    let server = untimed("cli-lock", ClockMode::Lockstep).await;
    let (_c, world) = server.connect().await.unwrap();
    let robot = world.robot("differential").unwrap();
    let start = robot.state().await.unwrap().pose;
    let child = drive_process(&server, "100000");
    eventually("the CLI's steps to move the robot", || async {
        let p = robot.state().await.ok()?.pose;
        ((p.x - start.x).hypot(p.y - start.y) > 0.01).then_some(())
    })
    .await
    .unwrap();
    interrupt(child);
    // Once the request under way has been stepped, the robot stands.
    let stopped = eventually("the robot to stop", || async {
        let s = robot.state().await.ok()?;
        (s.twist.vx == 0.0).then_some(s.pose)
    })
    .await
    .unwrap();
    world
        .step(50, std::collections::BTreeMap::new())
        .await
        .unwrap();
    let after = robot.state().await.unwrap();
    assert!(
        (after.pose.x - stopped.x).abs() < 1e-12 && after.twist.vx == 0.0,
        "{after:?}"
    );

    // A goto that runs out of steps gives up and leaves the robot stopped too.
    let err = cli(
        &server.endpoint,
        "cli-lock",
        &["goto", "differential", "5", "5", "0", "--limit", "0.2"],
    )
    .await
    .unwrap_err();
    assert!(err.to_string().contains("did not reach"), "{err}");
    let given_up = robot.state().await.unwrap();
    assert_eq!(
        (given_up.twist.vx, given_up.twist.omega),
        (0.0, 0.0),
        "{given_up:?}"
    );
    world
        .step(50, std::collections::BTreeMap::new())
        .await
        .unwrap();
    assert_eq!(robot.state().await.unwrap().pose, given_up.pose);
    server.stop().await.unwrap();
}
