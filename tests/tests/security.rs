//! The secured deployment of `examples/secure/` (mutual TLS, the roles' access control)
//! end to end on loopback, and user-password authentication. Every refusal is observed:
//! a session that does not open, a query nobody answers while the same session's allowed
//! query is answered, a put the server never counted.
//!
//! A refused query gets no reply (the router drops it), so the client waits out its
//! timeout: [`DENIED`] is short, and each such test first shows that an allowed query
//! of the same session is answered well within it.

use fleetsim_client::{ClientError, World};
use fleetsim_proto::control::ClockMode;
use fleetsim_proto::{ErrorCode, Pose, RobotSpec};
use fleetsim_tests::secure::{self, Deployment, INTRUDER};
use fleetsim_tests::{differential, eventually};
use std::time::Duration;

/// How long a query that the ACL drops is waited for.
const DENIED: Duration = Duration::from_millis(1500);

/// Whether `r` is the silence of a dropped query.
fn unanswered<T: std::fmt::Debug>(r: Result<T, ClientError>) -> bool {
    matches!(r, Err(ClientError::NoReply { .. }))
}

/// The number of command puts the server has counted (a fence: asked by `world`'s
/// session after its own puts, which the router handled first).
async fn received(world: &World) -> anyhow::Result<u64> {
    Ok(world.stats().await?[0].inbound.commands_received)
}

/// How many of `n` twist puts on robot `id` from `world`'s session the server counted
/// (a fence: that session's own stats query after its puts).
async fn counted(world: &World, id: &str, n: usize) -> anyhow::Result<u64> {
    let before = received(world).await?;
    for _ in 0..n {
        world.robot(id)?.twist(0.5, 0.0, 0.0).await?;
    }
    Ok(received(world).await? - before)
}

async fn x_of(world: &World, id: &str) -> anyhow::Result<f64> {
    Ok(world.robot(id)?.state().await?.pose.x)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unauthenticated_and_wrong_credentials_are_refused() -> anyhow::Result<()> {
    let d = Deployment::start("refused").await?;
    let refused = |r: Result<fleetsim_client::Client, ClientError>| match r {
        Err(e) => e.to_string(),
        Ok(_) => String::from("connected"),
    };
    // Plain TCP to the TLS port: no session.
    let plain = fleetsim_zenoh_args::ZenohSettings {
        mode: Some(fleetsim_zenoh_args::Mode::Client),
        connect: vec![format!("tcp/127.0.0.1:{}", d.port)],
        ..Default::default()
    };
    let e = refused(fleetsim_client::Client::connect(plain).await);
    assert!(e.contains("Unable to connect"), "plain tcp: {e}");
    // TLS without a client certificate: the router requires one.
    let no_cert = d.variant("no-cert.json5", &d.dir.join("certs"), "viewer", false)?;
    let e = refused(fleetsim_client::Client::connect(secure::settings(no_cert)).await);
    assert!(
        e.contains("Unable to connect"),
        "no client certificate: {e}"
    );
    // A certificate of another authority (an "operator" one at that).
    let rogue = d.variant("rogue.json5", &d.dir.join("rogue"), "operator", true)?;
    let e = refused(fleetsim_client::Client::connect(secure::settings(rogue)).await);
    assert!(e.contains("Unable to connect"), "another authority: {e}");

    // A certificate of the right authority for a role nobody granted: it connects, and
    // the default-deny ACL lets it do nothing, while a viewer is answered.
    let (_v, viewer) = d.client("viewer").await?;
    assert_eq!(viewer.robots("").await?.len(), 2);
    let intruder = d.variant("intruder.json5", &d.dir.join("certs"), INTRUDER, true)?;
    let client = fleetsim_client::Client::connect(secure::settings(intruder))
        .await?
        .with_timeout(DENIED);
    let world = client.world(secure::WORLD)?;
    assert!(
        unanswered(world.stats().await),
        "an unknown role reads stats"
    );
    assert!(unanswered(world.pause().await), "an unknown role pauses");
    assert!(
        world.servers().await?.is_empty(),
        "an unknown role sees servers"
    );
    assert!(!viewer.stats().await?[0].clock.paused);
    d.stop().await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_viewer_reads_but_cannot_pause_command_or_pose_as_a_server() -> anyhow::Result<()> {
    let d = Deployment::start("viewer").await?;
    let (vc, viewer) = d.client("viewer").await?;
    let viewer = viewer.with_timeout(DENIED);
    let (_o, operator) = d.client("operator").await?;

    // Reads: robots, stats, frames, states, events.
    let ids: Vec<String> = viewer
        .robots("")
        .await?
        .into_iter()
        .map(|i| i.spec.id)
        .collect();
    assert_eq!(ids, ["team-a-1", "team-b-1"]);
    let mut frames = viewer.frames().await?;
    let frame = frames.next_where(fleetsim_tests::WAIT, |_| true).await;
    assert!(
        frame.is_some_and(|f| f.robots.len() == 2),
        "a viewer gets frames"
    );
    let mut states = viewer.states().await?;
    assert!(states
        .next_where(fleetsim_tests::WAIT, |s| s.id == "team-a-1")
        .await
        .is_some());

    // Control: dropped, and the clock runs on.
    assert!(
        unanswered(viewer.pause().await),
        "a viewer paused the world"
    );
    assert!(unanswered(viewer.set_mode(ClockMode::Lockstep).await));
    let st = operator.stats().await?;
    assert!(!st[0].clock.paused && st[0].clock.mode == ClockMode::Realtime);

    // Commands: the router drops them; the viewer's own stats query, after its puts on
    // the same link, finds none counted and the robot where it was.
    let x0 = x_of(&viewer, "team-a-1").await?;
    assert_eq!(
        counted(&viewer, "team-a-1", 5).await?,
        0,
        "a viewer's command reached the server"
    );
    assert_eq!(x_of(&viewer, "team-a-1").await?, x0);

    // Spawn and despawn: dropped.
    let spec = differential("intruder-bot");
    assert!(unanswered(viewer.spawn(&[spec]).await));
    assert!(unanswered(viewer.despawn(&["team-a-1"]).await));
    assert_eq!(operator.robots("").await?.len(), 2);

    // Posing as a server: a `server/<id>` token and a `control/<id>` queryable. The
    // operator's pause is answered by s0 alone and reaches no viewer queryable.
    let keys = viewer.keys().clone();
    let _token = vc
        .session()
        .liveliness()
        .declare_token(keys.server("0-fake"))
        .await;
    let fake = vc
        .session()
        .declare_queryable(keys.query(fleetsim_proto::keys::Verb::Control, "0-fake"))
        .await;
    let _ = received(&viewer).await?; // a fence: the declarations were handled
    assert_eq!(
        operator.servers().await?,
        ["s0"],
        "a viewer's server token passed"
    );
    let paused = operator.pause().await?;
    assert_eq!(paused.len(), 1);
    if let Ok(q) = &fake {
        assert!(
            q.try_recv().ok().flatten().is_none(),
            "a viewer's queryable got a query"
        );
    }
    operator.resume().await?;
    // Reading every command: the subscription is refused, so a driver's commands
    // reach the server (the robot moves, seen by the viewer) but never the viewer.
    let snoop = vc
        .session()
        .declare_subscriber(keys.all_robots(fleetsim_proto::keys::RobotTopic::Cmd))
        .await;
    let (_dc, driver) = d.client("driver").await?;
    let x0 = x_of(&viewer, "team-a-1").await?;
    let robot = driver.robot("team-a-1")?;
    eventually("the driver's robot to move, as the viewer sees it", || {
        let (robot, viewer) = (robot.clone(), viewer.clone());
        async move {
            robot.twist(0.5, 0.0, 0.0).await.ok()?;
            let s = viewer.robot("team-a-1").ok()?.state().await.ok()?;
            (s.pose.x > x0 + 0.01).then_some(())
        }
    })
    .await?;
    if let Ok(s) = &snoop {
        assert!(
            s.try_recv().ok().flatten().is_none(),
            "a viewer read a command"
        );
    }
    d.stop().await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_driver_drives_but_cannot_despawn_and_team_a_drives_only_its_own() -> anyhow::Result<()> {
    let d = Deployment::start("driver").await?;
    let (_d, driver) = d.client("driver").await?;
    let driver = driver.with_timeout(DENIED);
    let (_o, operator) = d.client("operator").await?;

    assert!(
        unanswered(driver.despawn(&["team-b-1"]).await),
        "a driver despawned"
    );
    assert!(unanswered(driver.spawn(&[differential("x")]).await));
    assert!(unanswered(driver.pause().await));
    assert_eq!(operator.robots("").await?.len(), 2, "a robot went");

    // The driver drives any robot, under its controller token.
    let car = driver.robot("team-b-1")?.control().await?;
    let x0 = x_of(&driver, "team-b-1").await?;
    eventually("team-b-1 to move", || {
        let (car, driver) = (&car, driver.clone());
        async move {
            car.twist(0.5, 0.0, 0.0).await.ok()?;
            (x_of(&driver, "team-b-1").await.ok()? > x0 + 0.01).then_some(())
        }
    })
    .await?;
    car.release().await?;

    // Team A's driver: its own robots only.
    let (_t, team) = d.client("team-a").await?;
    assert_eq!(
        counted(&team, "team-b-1", 5).await?,
        0,
        "team A drove team B's robot"
    );
    assert_eq!(
        counted(&team, "team-a-1", 1).await?,
        1,
        "team A cannot drive its own robot"
    );
    d.stop().await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_operator_operates_and_only_a_server_certificate_serves() -> anyhow::Result<()> {
    let d = Deployment::start("operator").await?;
    let (_o, operator) = d.client("operator").await?;
    let mut spec: RobotSpec = differential("op-1");
    spec.pose = Pose {
        x: 2.0,
        y: 0.0,
        theta: 0.0,
    };
    assert_eq!(operator.spawn(&[spec]).await?, ["op-1"]);
    assert!(operator.pause().await?.iter().all(|s| s.paused));
    assert!(operator.resume().await?.iter().all(|s| !s.paused));
    assert_eq!(operator.despawn(&["op-1"]).await?, ["op-1"]);

    // A second server with the `server` certificate joins the world...
    let b = fleetsim_server::start(d.server_config("server-b.toml")?).await?;
    let b = fleetsim_tests::TestServer::serve(b, secure::WORLD);
    let (_v, viewer) = d.client("viewer").await?;
    eventually("server s1's robot, as a viewer lists it", || {
        let viewer = viewer.clone();
        async move {
            let ids: Vec<String> = viewer
                .robots("")
                .await
                .ok()?
                .into_iter()
                .map(|i| i.spec.id)
                .collect();
            ids.contains(&"team-a-2".to_string()).then_some(ids)
        }
    })
    .await?;
    // (The operator's own session learns of s1's liveliness token on its own schedule.)
    eventually("server s1, as the operator's session lists it", || {
        let operator = operator.clone();
        async move {
            let servers = operator.servers().await.ok()?;
            servers.contains(&"s1".to_string()).then_some(())
        }
    })
    .await?;
    // ...and one with an operator's certificate cannot: its token, queryables and
    // frames are refused, so nobody sees it. (s2 still starts: it cannot tell.)
    let mut c = d.server_config("server-b.toml")?;
    c.world.server = "s2".into();
    c.zenoh.config = Some(d.config("operator"));
    c.robots[0].id = "impostor".into();
    let s2 = fleetsim_tests::TestServer::serve(fleetsim_server::start(c).await?, secure::WORLD);
    let _ = operator.stats().await?;
    assert_eq!(
        operator.servers().await?,
        ["s0", "s1"],
        "an operator certificate serves"
    );
    let ids: Vec<String> = viewer
        .robots("")
        .await?
        .into_iter()
        .map(|i| i.spec.id)
        .collect();
    assert!(!ids.contains(&"impostor".to_string()), "{ids:?}");
    let stats = viewer.stats().await?;
    assert!(stats.iter().all(|s| s.server != "s2"), "s2 answered stats");
    s2.stop().await?;
    b.stop().await?;
    d.stop().await
}

/// User-password authentication (zenoh's `auth_usrpwd`): a server whose Zenoh config
/// holds a dictionary refuses sessions without credentials or with a wrong password.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn user_password_authentication_is_enforced() -> anyhow::Result<()> {
    let dir = std::env::temp_dir().join(format!("fleetsim-usrpwd-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let dict = dir.join("credentials.txt");
    std::fs::write(&dict, "alice:correct-horse\n")?;
    let server_json5 = dir.join("server.json5");
    std::fs::write(
        &server_json5,
        format!(
            r#"{{ mode: "router", transport: {{ auth: {{ usrpwd: {{ dictionary_file: "{}" }} }} }} }}"#,
            dict.display()
        ),
    )?;
    let mut c = fleetsim_tests::config("pw", ClockMode::Realtime);
    c.zenoh.config = Some(server_json5);
    let server = fleetsim_tests::TestServer::start_unchecked(c).await?;
    let client = |user: Option<(&str, &str)>| {
        let file = dir.join(format!("client-{}.json5", user.map_or("none", |u| u.1)));
        let auth = user.map_or(String::new(), |(u, p)| {
            format!(r#", transport: {{ auth: {{ usrpwd: {{ user: "{u}", password: "{p}" }} }} }}"#)
        });
        std::fs::write(
            &file,
            format!(
                r#"{{ mode: "client", connect: {{ endpoints: ["{}"] }}{auth} }}"#,
                server.endpoint
            ),
        )
        .map(|_| secure::settings(file))
    };
    for (who, settings) in [
        ("nobody", client(None)?),
        ("a wrong password", client(Some(("alice", "wrong")))?),
    ] {
        let r = fleetsim_client::Client::connect(settings).await;
        assert!(r.is_err(), "{who} connected");
    }
    let ok = fleetsim_client::Client::connect(client(Some(("alice", "correct-horse")))?).await?;
    let world = ok.world("pw")?;
    fleetsim_tests::wait_answers(&world).await?;
    assert_eq!(
        world.stats().await?[0].errors.get(&ErrorCode::Internal),
        None
    );
    server.stop().await?;
    let _ = std::fs::remove_dir_all(dir);
    Ok(())
}

/// Every request over TLS is answered. A client-mode Zenoh 1.10 session that ran a
/// liveliness get alongside a query now and then ended the query at once, routed
/// nowhere (a few in a hundred, two clients taking turns); the client library now asks
/// for the token list only once the query is over.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_request_over_tls_is_answered() -> anyhow::Result<()> {
    let d = Deployment::start("answered").await?;
    let (_v, viewer) = d.client("viewer").await?;
    let (_o, operator) = d.client("operator").await?;
    for i in 0..100 {
        viewer.stats().await?;
        let paused = operator.pause().await;
        assert!(paused.is_ok(), "pause {i}: {paused:?}");
        let resumed = operator.resume().await;
        assert!(resumed.is_ok(), "resume {i}: {resumed:?}");
    }
    d.stop().await
}

/// A Zenoh option this build cannot honour stops the server at startup, by name, where
/// Zenoh itself would accept it and ignore it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_unsupported_zenoh_option_is_a_startup_error() -> anyhow::Result<()> {
    let dir = std::env::temp_dir().join(format!("fleetsim-unsupported-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    for (name, json5, says) in [
        (
            "pubkey",
            r#"{ transport: { auth: { pubkey: { key_size: 2048 } } } }"#,
            "transport/auth/pubkey",
        ),
        (
            "quic",
            r#"{ listen: { endpoints: ["quic/127.0.0.1:7447"] } }"#,
            "quic/127.0.0.1:7447",
        ),
    ] {
        let file = dir.join(format!("{name}.json5"));
        std::fs::write(&file, json5)?;
        let mut c = fleetsim_tests::config("unsupported", ClockMode::Realtime);
        c.zenoh.listen.clear();
        c.zenoh.config = Some(file);
        let e = match fleetsim_server::start(c).await {
            Ok(_) => panic!("{name}: the server started"),
            Err(e) => format!("{e:#}"),
        };
        assert!(
            e.contains("unsupported Zenoh setting") && e.contains(says),
            "{name}: {e}"
        );
    }
    let _ = std::fs::remove_dir_all(dir);
    Ok(())
}
