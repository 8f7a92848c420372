//! The rerun logger: a scripted lockstep run recorded to `.rrd`, read back with rerun's own
//! Python reader, and compared with the server's states.

#![allow(clippy::unwrap_used)]

use fleetsim_proto::control::ClockMode;
use fleetsim_proto::{Command, Frame, Twist};
use fleetsim_tests::*;
use std::collections::{BTreeMap, BTreeSet};
use std::process::Command as Process;
use std::time::Duration;

/// What a recording holds, read back with rerun-sdk's reader (`tests/python/read_rrd.py`,
/// whose doc lists the rows): positions, odometry drift, obstacles, stalls, lidar hits
/// and trail points, each a row with an `entity`; the layout's rows are left out (see
/// [`read_layout`]). A truncated recording fails to read.
fn read_rrd(rrd: &std::path::Path) -> Vec<serde_json::Value> {
    read_all(rrd)
        .into_iter()
        .filter(|r| r.get("blueprint").is_none())
        .collect()
}

/// The recording's layout: each blueprint entity the reader found, with its components.
fn read_layout(rrd: &std::path::Path) -> BTreeMap<String, serde_json::Value> {
    read_all(rrd)
        .into_iter()
        .filter_map(|r| {
            Some((
                r.get("blueprint")?.as_str()?.to_string(),
                r["components"].clone(),
            ))
        })
        .collect()
}

fn read_all(rrd: &std::path::Path) -> Vec<serde_json::Value> {
    let out = Process::new(python())
        .arg(repo().join("tests/python/read_rrd.py"))
        .arg(rrd)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "unreadable recording: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// Start the logger on world `world` at `endpoint`: every frame (`--hz 0`) until it has
/// logged `frames`, saved to `rrd`.
fn record(
    world: &str,
    endpoint: &str,
    frames: u32,
    rrd: &std::path::Path,
) -> tokio::task::JoinHandle<anyhow::Result<()>> {
    tokio::spawn(fleetsim_tests::record(world, endpoint, 0, frames, rrd))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recorded_run_holds_the_servers_poses() {
    let mut cfg = config("rec", ClockMode::Lockstep);
    cfg.robots = fleetsim_server::Config::embedded().unwrap().robots;
    cfg.world.frame_odometry = true;
    let n_robots = cfg.robots.len();
    let with_odometry: BTreeSet<String> = cfg
        .robots
        .iter()
        .filter(|s| s.odometry.is_some())
        .map(|s| s.id.clone())
        .collect();
    assert!(
        with_odometry.len() >= 2,
        "the embedded fleet shows odometry"
    );
    let server = TestServer::start(cfg).await.unwrap();
    let (_c, world) = server.connect().await.unwrap();

    let dir = std::env::temp_dir().join(format!("fleetsim-rrd-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let rrd = dir.join("run.rrd");
    let logger = record("rec", &server.endpoint, 40, &rrd);

    // Step (each step publishes a frame) until the logger has logged its 40 frames.
    let mut frames: BTreeMap<u64, Frame> = BTreeMap::new();
    let mut k = 0u32;
    while !logger.is_finished() {
        assert!(k < 5000, "the logger never logged 40 frames");
        let t = f64::from(k) * 0.05;
        let cmds: BTreeMap<String, Command> = world
            .robots("")
            .await
            .unwrap()
            .into_iter()
            .map(|i| {
                (
                    i.spec.id,
                    Command::twist(Twist::new(0.3, 0.1 * t.cos(), 0.4 * t.sin())),
                )
            })
            .collect();
        for f in world.step(1, cmds).await.unwrap() {
            frames.insert(f.step, f);
        }
        k += 1;
        tokio::time::sleep(std::time::Duration::from_millis(10)).await;
    }
    logger.await.unwrap().unwrap();

    // The layout travels with the recording: its viewport, the trails view's range of
    // the last 10 s (the default `--trail`) up to the cursor, the time panel on sim time.
    let layout = read_layout(&rrd);
    assert!(layout.contains_key("/viewport"), "{layout:?}");
    let panel = &layout["/time_panel"]["TimePanelBlueprint:timeline"];
    assert_eq!(panel, &serde_json::json!([["sim_time"]]));
    let ranges: Vec<&serde_json::Value> = layout
        .iter()
        .filter(|(k, _)| k.ends_with("/VisibleTimeRanges"))
        .map(|(_, v)| v)
        .collect();
    assert_eq!(ranges.len(), 1, "{layout:?}");
    let range = ranges[0].to_string();
    assert!(
        range.contains("sim_time") && range.contains("-10000000000"),
        "{range}"
    );

    let all_rows = read_rrd(&rrd);
    let (odom_rows, rows): (Vec<_>, Vec<_>) = all_rows
        .into_iter()
        .partition(|r| r["entity"].as_str().unwrap().starts_with("/odometry/"));
    let (trail_rows, rows): (Vec<_>, Vec<_>) =
        rows.into_iter().partition(|r| r.get("trail").is_some());
    let ticks: BTreeSet<u64> = rows.iter().map(|r| r["tick"].as_u64().unwrap()).collect();
    assert_eq!(ticks.len(), 40, "40 logged frames");
    let entities: BTreeSet<&str> = rows.iter().map(|r| r["entity"].as_str().unwrap()).collect();
    assert_eq!(entities.len(), 7, "one entity per drive type: {entities:?}");
    for kind in fleetsim_proto::DriveKind::ALL {
        assert!(entities.contains(format!("/world/robots/{kind}/position").as_str()));
    }
    for tick in &ticks {
        let frame = &frames[tick];
        let logged: Vec<&serde_json::Value> = rows
            .iter()
            .filter(|r| r["tick"].as_u64() == Some(*tick))
            .collect();
        assert_eq!(logged.len(), n_robots, "tick {tick}: every robot");
        for r in logged {
            let s = frame
                .robots
                .iter()
                .find(|s| s.id == r["id"].as_str().unwrap())
                .unwrap();
            let (x, y) = (r["x"].as_f64().unwrap(), r["y"].as_f64().unwrap());
            // Logged as f32.
            assert!(
                (x - s.pose.x).abs() < 1e-5 && (y - s.pose.y).abs() < 1e-5,
                "tick {tick} {}: ({x}, {y}) vs {:?}",
                s.id,
                s.pose
            );
        }
    }
    // Each logged frame adds one trail point per robot, where it stood, and re-logs none:
    // the trails view draws the trail over a visible time range.
    for kind in fleetsim_proto::DriveKind::ALL {
        let entity = format!("/world/trails/{kind}");
        let mut per_tick: BTreeMap<u64, Vec<(f64, f64)>> = BTreeMap::new();
        for r in trail_rows.iter().filter(|r| r["entity"] == entity.as_str()) {
            let points = r["trail"]
                .as_array()
                .unwrap()
                .iter()
                .map(|p| (p[0].as_f64().unwrap(), p[1].as_f64().unwrap()));
            per_tick
                .entry(r["tick"].as_u64().unwrap())
                .or_default()
                .extend(points);
        }
        assert_eq!(per_tick.len(), 40, "{entity}: a point set per logged frame");
        for (tick, points) in &per_tick {
            let of_kind: Vec<&fleetsim_proto::RobotState> = frames[tick]
                .robots
                .iter()
                .filter(|s| s.drive.kind() == *kind)
                .collect();
            assert_eq!(points.len(), of_kind.len(), "{entity} tick {tick}");
            for (s, (x, y)) in of_kind.iter().zip(points) {
                assert!((x - s.pose.x).abs() < 1e-5 && (y - s.pose.y).abs() < 1e-5);
            }
        }
    }
    // And one trail point per odometry estimate, where the estimate stood.
    for id in &with_odometry {
        let entity = format!("/world/trails/odometry/{id}");
        let mut points = 0;
        for r in trail_rows.iter().filter(|r| r["entity"] == entity.as_str()) {
            let tick = r["tick"].as_u64().unwrap();
            let o = frames[&tick].odometry.iter().find(|o| &o.id == id).unwrap();
            let p = &r["trail"][0];
            assert_eq!(r["trail"].as_array().unwrap().len(), 1, "{entity}");
            assert!((p[0].as_f64().unwrap() - o.pose.x).abs() < 1e-5);
            assert!((p[1].as_f64().unwrap() - o.pose.y).abs() < 1e-5);
            points += 1;
        }
        assert_eq!(points, 40, "{entity}: a point per logged frame");
    }
    // The drift of every robot with odometry, as the server computed it, each tick.
    for tick in &ticks {
        let frame = &frames[tick];
        let logged: BTreeMap<String, f64> = odom_rows
            .iter()
            .filter(|r| r["tick"].as_u64() == Some(*tick))
            .filter_map(|r| {
                let e = r["entity"].as_str()?;
                let id = e
                    .strip_prefix("/odometry/")?
                    .strip_suffix("/position_error")?;
                Some((id.to_string(), r["value"].as_f64()?))
            })
            .collect();
        let served: BTreeMap<String, f64> = frame
            .odometry
            .iter()
            .map(|o| (o.id.clone(), o.position_error))
            .collect();
        assert_eq!(logged, served, "tick {tick}");
        assert_eq!(
            served.keys().cloned().collect::<BTreeSet<_>>(),
            with_odometry
        );
    }
    assert!(frames
        .values()
        .last()
        .unwrap()
        .robots
        .iter()
        .any(|s| s.pose.x.abs() > 0.01));
    server.stop().await.unwrap();
}

/// Two servers of one world: each frame draws the robots of both (one server's frame
/// does not wipe the other's robots of the same drive type). (The logger's own tests
/// check that a drive type whose last robot is gone is cleared.)
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_logger_draws_every_servers_robots() {
    let mut a = config("two-rrd", ClockMode::Lockstep);
    a.world.server = "a".into();
    a.robots = vec![differential("d-a")];
    let sa = TestServer::start(a).await.unwrap();
    let mut b = config("two-rrd", ClockMode::Lockstep);
    b.world.server = "b".into();
    let mut db = differential("d-b");
    db.pose.y = -3.0;
    b.robots = vec![db];
    b.zenoh.connect = vec![sa.endpoint.clone()];
    let sb = TestServer::start(b).await.unwrap();
    let (_c, world) = sa.connect().await.unwrap();
    world.wait_for_servers(2, WAIT).await.unwrap();
    let dir = std::env::temp_dir().join(format!("fleetsim-rrd-two-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let rrd = dir.join("two.rrd");
    let logger = record("two-rrd", &sa.endpoint, 40, &rrd);
    let mut k = 0;
    while !logger.is_finished() {
        assert!(k < 5000, "the logger never logged 40 frames");
        world.step(1, BTreeMap::new()).await.unwrap();
        k += 1;
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    logger.await.unwrap().unwrap();
    let rows = read_rrd(&rrd);
    let mut by_row: BTreeMap<u64, BTreeSet<String>> = BTreeMap::new();
    for r in rows
        .iter()
        .filter(|r| r["entity"] == "/world/robots/differential/position")
    {
        by_row
            .entry(r["row"].as_u64().unwrap())
            .or_default()
            .insert(r["id"].as_str().unwrap().to_string());
    }
    let both = by_row.values().filter(|ids| ids.len() == 2).count();
    assert!(
        both * 2 > by_row.len(),
        "most rows draw both servers' robots: {by_row:?}"
    );
    drop((sa, sb));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_flushes_and_closes_the_recording() {
    let mut cfg = config("sig", ClockMode::Realtime);
    cfg.world.publish_hz = 50.0;
    cfg.robots = fleetsim_server::Config::embedded().unwrap().robots;
    let server = TestServer::start(cfg).await.unwrap();
    let (_c, world) = server.connect().await.unwrap();
    let dir = std::env::temp_dir().join(format!("fleetsim-sig-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let rrd = dir.join("sig.rrd");
    let mut child = Process::new(env!("CARGO_BIN_EXE_fleetsim-test-rerun"))
        .args([
            "--world",
            "sig",
            "--zenoh-connect",
            &server.endpoint,
            "--hz",
            "0",
            "--save",
        ])
        .arg(&rrd)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Wait until the logger is logging (it prints a line once it has subscribed).
    let stdout = child.stdout.take().unwrap();
    let ready = tokio::task::spawn_blocking(move || {
        use std::io::BufRead;
        std::io::BufReader::new(stdout)
            .lines()
            .map_while(Result::ok)
            .any(|l| l.starts_with("fleetsim-rerun: logging"))
    });
    assert!(
        tokio::time::timeout(WAIT, ready).await.unwrap().unwrap(),
        "the logger never started"
    );
    // Frames published from now on: the logger has subscribed to them too.
    let mut frames = world.frames().await.unwrap();
    // The embedded fleet's omnidirectional robot is "omni".
    world
        .robot("omni")
        .unwrap()
        .twist(0.2, 0.0, 0.0)
        .await
        .unwrap();
    // Then until 30 frames (of 50 a second) have been published since, some with the
    // robot moving (for the command timeout, 0.5 s): more than the recording must hold.
    let (mut ticks, mut moved) = (BTreeSet::new(), false);
    frames
        .next_where(WAIT, |f| {
            ticks.insert(f.step);
            moved |= f.robots.iter().any(|s| s.id == "omni" && s.twist.vx > 0.1);
            ticks.len() >= 30 && moved
        })
        .await;
    assert!(
        ticks.len() >= 30 && moved,
        "{} frames after the logger started, the robot moving: {moved}",
        ticks.len()
    );
    send_signal(&child, "TERM");
    let status = wait_exit(&mut child, WAIT).expect("the logger did not exit on SIGTERM");
    assert_eq!(status.code(), Some(0));
    // The whole recording reads back: frames of every robot, to the end.
    let ticks: BTreeSet<u64> = read_rrd(&rrd)
        .iter()
        .map(|r| r["tick"].as_u64().unwrap())
        .collect();
    assert!(
        ticks.len() >= 20,
        "{} frames recorded of the 30 published while it logged",
        ticks.len()
    );
    server.stop().await.unwrap();
}

/// The logger draws a world's obstacles once, as static data, rings stalled robots and
/// draws where a lidar's beams return.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_logger_draws_obstacles_and_stalled_robots() {
    let mut cfg = config("walls-rrd", ClockMode::Lockstep);
    cfg.obstacles = vec![
        fleetsim_proto::geometry::Obstacle::Segment {
            id: Some("east".into()),
            a: [1.0, -2.0],
            b: [1.0, 2.0],
        },
        fleetsim_proto::geometry::Obstacle::Box {
            id: Some("shelf".into()),
            center: [-3.0, 0.0],
            size: [1.0, 1.0],
            heading: 0.3,
        },
    ];
    let mut d = differential("d");
    // Facing east: 37 beams over ±π/2, 8 m; what they meet is the wall at x = 1.
    d.sensors = vec![fleetsim_proto::sensor::SensorSpec::Lidar(
        fleetsim_proto::sensor::LidarSpec {
            id: "front".into(),
            pose: [0.0, 0.0, 0.0],
            fov: std::f64::consts::PI,
            beams: 37,
            range_min: 0.0,
            range_max: 8.0,
            rate_hz: 20.0,
            noise: None,
        },
    )];
    cfg.robots = vec![d];
    let server = TestServer::start(cfg).await.unwrap();
    let (_c, world) = server.connect().await.unwrap();
    let dir = std::env::temp_dir().join(format!("fleetsim-rrd-walls-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let rrd = dir.join("walls.rrd");
    let logger = record("walls-rrd", &server.endpoint, 20, &rrd);
    let go = BTreeMap::from([(
        "d".to_string(),
        Command::Wheels {
            left: 1.0,
            right: 1.0,
        },
    )]);
    let mut k = 0;
    while !logger.is_finished() {
        assert!(k < 5000, "the logger never logged 20 frames");
        // 10 steps a frame at 1 m/s: the robot meets the wall within the first 10 frames.
        world.step(10, go.clone()).await.unwrap();
        k += 1;
        tokio::time::sleep(std::time::Duration::from_millis(10)).await;
    }
    logger.await.unwrap().unwrap();
    let rows = read_rrd(&rrd);
    let maps: Vec<_> = rows
        .iter()
        .filter(|r| r["entity"] == "/world/map/obstacles")
        .collect();
    assert_eq!(maps.len(), 1, "the obstacles are logged once: {maps:?}");
    assert_eq!(maps[0]["labels"], serde_json::json!(["east", "shelf"]));
    assert!(
        rows.iter()
            .any(|r| r["entity"] == "/world/robots/stalled" && r["stalled"] == 1),
        "the stalled robot is ringed"
    );
    let hits: Vec<(f64, f64)> = rows
        .iter()
        .filter(|r| r["entity"] == "/world/scans/lidar/hits")
        .flat_map(|r| r["hits"].as_array().unwrap().clone())
        .map(|p| (p[0].as_f64().unwrap(), p[1].as_f64().unwrap()))
        .collect();
    assert!(hits.len() > 20, "the returns are drawn: {}", hits.len());
    for (x, y) in hits {
        assert!(
            (x - 1.0).abs() < 1e-3 && y.abs() <= 2.0 + 1e-3,
            "a return off the wall: ({x}, {y})"
        );
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_no_server_the_logger_ends_at_its_duration() {
    // `--duration` counts the wait for a first server too: with none there, the logger
    // gives up when the duration is over (it waited its 20 s for a server first), and
    // says so.
    let dir = std::env::temp_dir().join(format!("fleetsim-none-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let rrd = dir.join("none.rrd");
    let argv: Vec<std::ffi::OsString> = [
        "fleetsim-rerun",
        "--world",
        "nobody",
        "--zenoh-connect",
        &endpoint(port()),
        "--duration",
        "1",
        "--save",
        rrd.to_str().unwrap(),
    ]
    .iter()
    .map(Into::into)
    .collect();
    let args = fleetsim_rerun::app::parse_with(argv, true).unwrap();
    let run = fleetsim_rerun::app::run(args, std::future::pending());
    let err = tokio::time::timeout(Duration::from_secs(15), run)
        .await
        .expect("the logger ended well before its 20 s wait for a server")
        .expect_err("no server answered");
    assert!(
        format!("{err:#}").contains("no fleetsim server answered"),
        "{err:#}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The demo with a `rerun` on `PATH` that cannot start (as on a machine without a
/// display, where the viewer exits at once): it serves the web viewer instead, prints the
/// page, logs for its duration from then on, and exits 0.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_viewer_that_does_not_start_is_replaced_by_the_web_viewer() {
    use std::os::unix::fs::PermissionsExt as _;
    let dir = std::env::temp_dir().join(format!("fleetsim-noviewer-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let fake = dir.join("rerun");
    std::fs::write(&fake, "#!/bin/sh\nexit 1\n").unwrap();
    std::fs::set_permissions(&fake, std::fs::Permissions::from_mode(0o755)).unwrap();
    let path = format!(
        "{}:{}",
        dir.display(),
        std::env::var("PATH").unwrap_or_default()
    );
    for attempt in 1..=BIND_TRIES {
        let (web, grpc) = (port(), port());
        let mut child = Process::new(env!("CARGO_BIN_EXE_fleetsim-test-rerun"))
            .args(["--demo", "--duration", "2", "-l", &endpoint(port())])
            .args([
                "--web-port",
                &web.to_string(),
                "--grpc-port",
                &grpc.to_string(),
            ])
            .env("PATH", &path)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        // 8 s for the viewer to answer, 2 s of logging, the flush.
        let status = wait_exit(&mut child, Duration::from_secs(60)).expect("the demo hung");
        let out = std::io::read_to_string(child.stdout.take().unwrap()).unwrap();
        let err = std::io::read_to_string(child.stderr.take().unwrap()).unwrap();
        if !status.success() && address_in_use(&err) && attempt < BIND_TRIES {
            continue;
        }
        assert!(status.success(), "{status}: {err}");
        assert!(err.contains("did not start"), "{err}");
        assert!(
            out.contains(&format!("web viewer at http://127.0.0.1:{web}/")),
            "{out}"
        );
        let logged: u64 = out
            .lines()
            .find_map(|l| l.strip_prefix("fleetsim-rerun: logged "))
            .and_then(|l| l.split(' ').next())
            .and_then(|n| n.parse().ok())
            .expect("a line with the frames logged");
        assert!(logged > 0, "{out}");
        return;
    }
}
