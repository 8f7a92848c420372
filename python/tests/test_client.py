"""The fleetsim package against a real server: `FLEETSIM_ENDPOINT` and `FLEETSIM_WORLD`
name it (tests/tests/python.rs starts one with binary frames and runs this suite)."""

import math
import os
import queue
import time

import numpy as np
import pytest

import fleetsim

ENDPOINT = os.environ.get("FLEETSIM_ENDPOINT", fleetsim.DEFAULT_ENDPOINT)
WORLD = os.environ.get("FLEETSIM_WORLD", "demo")
DIFF = {"type": "differential", "wheel_separation": 0.4, "wheel_radius": 0.05,
        "max_wheel_speed": 2.0}


def eventually(what, f, timeout=10.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = f()
        if v:
            return v
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")


@pytest.fixture(scope="module")
def client():
    with fleetsim.connect(ENDPOINT) as c:
        yield c


@pytest.fixture
def world(client):
    w = client.world(WORLD)
    yield w
    w.set_mode("realtime")


def spec(robot_id, x=0.0, y=0.0, theta=0.0, drive=DIFF):
    return {"id": robot_id, "pose": {"x": x, "y": y, "theta": theta}, "drive": drive}


def test_stats_name_the_server_and_the_world(world):
    (stats,) = world.stats()
    assert stats["world"] == WORLD
    assert stats["server"] in world.servers()


def test_spawn_robots_despawn_round_trip(world):
    assert world.spawn(spec("py-a", 100.0), spec("py-b", 102.0)) == ["py-a", "py-b"]
    robots = world.robots(id="py-*")
    assert [r["spec"]["id"] for r in robots] == ["py-a", "py-b"]
    # Both filters at once: robots that pass both.
    both = world.robots(id="py-a", drive="differential")
    assert [r["spec"]["id"] for r in both] == ["py-a"]
    assert world.robots(id="py-a", drive="omni3") == []
    states = world.states(id="py-*")
    assert states.dtype == fleetsim.STATE_DTYPE
    assert list(states["id"]) == ["py-a", "py-b"]
    assert states["x"].tolist() == [100.0, 102.0]
    assert set(world.despawn("py-a", "py-b")) == {"py-a", "py-b"}
    assert world.robots(id="py-*") == []


def test_server_errors_raise_their_exception_classes(world):
    world.spawn(spec("py-dup", 110.0))
    try:
        with pytest.raises(fleetsim.DuplicateIdError) as e:
            world.spawn(spec("py-dup", 111.0))
        assert e.value.code == "duplicate_id" and isinstance(e.value, fleetsim.FleetsimError)
        bad = dict(DIFF, wheel_radius=-1.0)
        with pytest.raises(fleetsim.OutOfRangeError):
            world.spawn(spec("py-bad", 112.0, drive=bad))
        with pytest.raises(fleetsim.InvalidIdError):
            world.spawn(spec("py bad", 113.0))
        world.set_mode("realtime")
        with pytest.raises(fleetsim.WrongModeError):
            world.step(1)
    finally:
        world.despawn("py-dup")
    # NaN never leaves this client: refused here with the server's own error class.
    with pytest.raises(fleetsim.NonFiniteError):
        world.robot("py-dup").twist(vx=math.nan)
    with pytest.raises(fleetsim.NonFiniteError):
        world.step(1, {"py-dup": {"type": "twist", "vx": math.inf}})
    # A robot that is not there is an UnknownRobotError, not an empty row.
    with pytest.raises(fleetsim.UnknownRobotError):
        world.robot("py-dup").state()
    # Steps and wheel rows of the wrong shape are refused before anything is sent.
    with pytest.raises(ValueError, match="step count"):
        world.step_batch(-1)
    with pytest.raises(ValueError, match=r"expected \(2, 3\)"):
        fleetsim.Batch().omni3(["a", "b"], np.zeros((3, 2)))


def test_lockstep_twist_follows_the_exact_arc(world):
    world.spawn(spec("py-arc", 120.0, 0.0, 0.0))
    try:
        world.set_mode("lockstep")
        v, w, steps = 0.3, 0.4, 100
        world.step(1, {"py-arc": {"type": "twist", "vx": v, "omega": w}})
        frame = world.step(steps - 1)
        s = frame.state("py-arc")
        t = steps * 0.01
        assert abs(s["x"] - (120.0 + v / w * math.sin(w * t))) < 1e-9
        assert abs(s["y"] - v / w * (1.0 - math.cos(w * t))) < 1e-9
        assert abs(s["theta"] - w * t) < 1e-9
        assert isinstance(frame.states, np.ndarray) and frame.time > 0
    finally:
        world.despawn("py-arc")


def test_a_put_then_a_step_applies_the_put(world):
    # The README's pattern: a command put, then `step`. The server once picked either
    # first at random, and 1-10 % of such steps ran without the put.
    world.spawn(spec("py-put", 125.0))
    try:
        world.set_mode("lockstep")
        robot = world.robot("py-put")
        for k in range(300):
            v = 0.1 + 0.001 * (k % 100)
            robot.twist(vx=v)
            vx = world.step(1).state("py-put")["vx"]
            assert abs(vx - v) < 1e-12, f"step {k}: vx {vx}, the put said {v}"
    finally:
        world.despawn("py-put")


def test_numpy_numbers_are_sent_as_numbers(world):
    # What a policy gives: np.float32 actions, an np.int64 step count.
    world.spawn(spec("py-np", 127.0))
    try:
        world.set_mode("lockstep")
        world.robot("py-np").twist(vx=np.float32(0.25), omega=np.float32(0.5))
        assert world.step(1).state("py-np")["vx"] == 0.25
        cmd = {"type": "wheels", "left": np.float32(0.5), "right": np.float64(0.5)}
        frame = world.step(np.int64(3), {"py-np": cmd})
        assert frame.state("py-np")["vx"] == 0.5
        with pytest.raises(fleetsim.NonFiniteError):
            world.robot("py-np").twist(vx=np.float32("nan"))
    finally:
        world.despawn("py-np")


def test_a_refused_put_arrives_as_an_error_event(world):
    world.spawn(spec("py-ev", 128.0))
    try:
        with world.events() as events:
            # The subscription's way to the server: until some refused put comes back.
            def refused():
                world.robot("py-ev").wheels(50.0, 50.0)  # over max_wheel_speed
                try:
                    while True:
                        ev = events.get(timeout=0.2)
                        if ev["kind"] == "error" and ev.get("robot") == "py-ev":
                            return ev
                except queue.Empty:
                    return None
            ev = eventually("an error event", refused)
        e = fleetsim.from_event(ev)
        assert isinstance(e, fleetsim.OutOfRangeError) and e.code == "out_of_range"
        assert e.robot == "py-ev" and e.key.endswith("/robot/py-ev/cmd")
    finally:
        world.despawn("py-ev")


def test_a_controller_locks_other_sessions_out(world, client):
    world.spawn(spec("py-ctl", 130.0))
    other = fleetsim.connect(ENDPOINT)
    try:
        world.set_mode("lockstep")
        before = world.stats()[0]["errors"].get("not_controller", 0)
        with world.robot("py-ctl").control() as ctl:
            time.sleep(0.05)  # the token's way to the server; the check below waits
            o = other.world(WORLD).robot("py-ctl")
            eventually("a refused command", lambda: (
                o.twist(vx=0.5),
                world.stats()[0]["errors"].get("not_controller", 0) > before)[1])
            world.step(1)
            assert world.robot("py-ctl").state()["vx"] == 0.0
            # The server says who holds it; the other session's own control is refused.
            assert world.robots(id="py-ctl")[0]["controllers"] == [client.tag]
            with pytest.raises(fleetsim.NotControllerError, match=client.tag):
                o.control()
            ctl.twist(vx=0.2)
            eventually("the controller's command", lambda: world.step(1).state("py-ctl")["vx"] == 0.2)
    finally:
        other.close()
        world.despawn("py-ctl")


def test_frames_arrive_as_numpy_arrays(world):
    world.spawn(spec("py-frame", 140.0))
    try:
        world.set_mode("realtime")
        for f in world.frames():
            if "py-frame" in f.states["id"]:
                break
        assert f.states.dtype == fleetsim.STATE_DTYPE
        assert f.state("py-frame")["drive"] == "differential"
        assert f.state("py-frame")["x"] == 140.0
    finally:
        world.despawn("py-frame")


def test_a_binary_frame_decodes_field_by_field():
    import struct
    rid, server = b"r1", b"s0"
    buf = b"FSF1" + struct.pack("<Qd", 7, 0.07) + bytes([len(server)]) + server
    buf += struct.pack("<I", 1) + bytes([len(rid)]) + rid
    buf += struct.pack("<6dBB", 1.0, 2.0, 0.5, 0.1, 0.0, 0.2, 2, 4) + struct.pack("<7d", *range(7))
    f = fleetsim.decode_binary(buf)
    assert (f.server, f.step, f.time) == ("s0", 7, 0.07)
    r = f.state("r1")
    assert (r["x"], r["theta"], r["omega"], r["drive"]) == (1.0, 0.5, 0.2, "ackermann")
    assert bool(r["stalled"]) and not bool(r["saturated"])
    with pytest.raises(ValueError):
        fleetsim.decode_binary(b"XXXX")


def _pair(world, a, b, x):
    world.spawn(spec(a, x, 0.0, 0.3), spec(b, x, 5.0, 0.3))


def test_a_batch_step_gives_the_json_step_bit_for_bit(world):
    ids = ["py-bj", "py-bb"]
    _pair(world, *ids, 150.0)
    try:
        world.set_mode("lockstep")
        twist = {"type": "twist", "vx": 0.25, "vy": 0.0, "omega": -0.7}
        world.reset()
        for _ in range(3):
            j = world.step(7, {i: twist for i in ids})
        world.reset()
        for _ in range(3):
            b = world.step_batch(7, fleetsim.Batch().twist(ids, vx=0.25, omega=-0.7))
        assert b.step == j.step and b.time == j.time
        for i in ids:
            for f in ("x", "y", "theta", "vx", "vy", "omega"):
                assert b.state(i)[f] == j.state(i)[f], (i, f)
        # The world's frames are columns: the reply of a batch step is too.
        assert b.states.dtype == fleetsim.STATE_DTYPE
    finally:
        world.despawn(*ids)


def test_a_batch_put_drives_every_robot_it_names_and_is_counted(world):
    ids = [f"py-put{i}" for i in range(5)]
    world.spawn(*(spec(i, 160.0 + 2 * k) for k, i in enumerate(ids)))
    try:
        world.set_mode("realtime")
        before = world.stats()[0]["inbound"]
        world.put_batch(fleetsim.Batch().twist(ids, vx=np.linspace(0.1, 0.5, 5)))
        eventually("the batch applied", lambda: all(
            abs(s["vx"] - v) < 1e-12
            for s, v in zip(world.states(id="py-put*"), np.linspace(0.1, 0.5, 5))))
        after = world.stats()[0]["inbound"]
        assert after["batches_received"] == before["batches_received"] + 1
        assert after["commands_received"] >= before["commands_received"] + 5
        # A malformed batch is refused whole, counted and reported.
        errors = world.stats()[0]["errors"].get("malformed", 0)
        world.session.put(f"{world.prefix}/cmd_batch", b"FSB1\xff\xff")
        eventually("a malformed batch counted",
                   lambda: world.stats()[0]["errors"].get("malformed", 0) > errors)
    finally:
        world.despawn(*ids)


def test_a_batch_step_names_unknown_robots_as_an_error(world):
    world.set_mode("lockstep")
    with pytest.raises(fleetsim.UnknownRobotError):
        world.step_batch(1, fleetsim.Batch().stop(["py-nobody"]))


def test_a_loop_of_batch_steps_follows_despawns_and_spawns(world):
    # The server remembers the robots of the last batch's names: a robot despawned
    # between two steps with the same names is an error (nothing applied, no step), and
    # one spawned again under that id is driven.
    ids = ["py-la", "py-lb", "py-lc"]
    world.spawn(*(spec(i, 170.0 + 2 * k) for k, i in enumerate(ids)))
    try:
        world.set_mode("lockstep")
        batch = fleetsim.Batch().twist(ids, vx=0.2)
        for _ in range(3):
            frame = world.step_batch(1, batch)
        world.despawn("py-lb")
        before = world.states(id="py-la")[0]
        with pytest.raises(fleetsim.UnknownRobotError):
            world.step_batch(1, batch)
        # py-la holds vx = 0.2: a step taken would have moved it.
        assert world.states(id="py-la")[0]["x"] == before["x"]
        world.spawn(spec("py-lb", 190.0, 3.0))
        frame = world.step_batch(5, batch)
        b = frame.state("py-lb")
        assert b["vx"] == pytest.approx(0.2) and b["x"] > 190.0
        # The columns of the reply, read without the rows.
        assert len(frame) == len(frame.states) and frame.pose.shape == (3, len(frame))
        assert np.array_equal(frame.pose[0], frame.states["x"])
        assert np.array_equal(frame.column("omega"), frame.states["omega"])
        assert frame.ids == [str(i) for i in frame.states["id"]]
    finally:
        world.despawn(*[i for i in ids if len(world.states(id=i))])


def test_a_config_file_keeps_its_mode_and_endpoints_unless_told(tmp_path):
    f = tmp_path / "client.json5"
    f.write_text('{mode: "client", connect: {endpoints: ["tcp/127.0.0.1:17999"]},'
                 ' scouting: {multicast: {enabled: true}}}')
    conf = fleetsim.client.zenoh_config(config=str(f))
    assert conf.get_json("mode") == '"client"'
    assert "tcp/127.0.0.1:17999" in conf.get_json("connect/endpoints")
    assert conf.get_json("scouting/multicast/enabled") == "false", "never on unless asked"
    conf = fleetsim.client.zenoh_config(["tcp/127.0.0.1:17998"], mode="peer", config=str(f))
    assert conf.get_json("mode") == '"peer"'
    assert "17998" in conf.get_json("connect/endpoints")
    plain = fleetsim.client.zenoh_config()
    assert plain.get_json("mode") == '"peer"'
    assert fleetsim.DEFAULT_ENDPOINT in plain.get_json("connect/endpoints")


def test_a_batch_copies_the_arrays_it_is_given():
    ids = ["a", "b", "c"]
    buf = np.zeros(3)
    batches = []
    for v in (0.1, 0.2, 0.3):
        buf[:] = v
        batches.append(fleetsim.Batch().twist(ids, vx=buf).encode())
    assert len(set(batches)) == 3, "each batch kept the values it was given"


def test_a_forked_child_of_a_session_is_refused_not_hung(client):
    pid = os.fork()
    if pid == 0:
        try:
            fleetsim.connect(ENDPOINT)
        except RuntimeError as e:
            os._exit(7 if "spawn" in str(e) else 1)
        os._exit(0)
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 7
