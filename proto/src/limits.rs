//! Every documented limit of the protocol in one place: rates, magnitudes, sizes and
//! counts per request (PROTOCOL.md §9 lists them). Values outside a range are refused
//! with [`ErrorCode::OutOfRange`] (or [`ErrorCode::TooLarge`] for sizes and counts).

use crate::error::{finite, ErrorCode, ProtoError};

/// `step_hz`: simulation steps per second of sim time (dt from 10 s down to 10 µs).
pub const STEP_HZ: (f64, f64) = (0.1, 100_000.0);
/// `publish_hz`: frames per second of wall time.
pub const PUBLISH_HZ: (f64, f64) = (0.01, 10_000.0);
/// `realtime_factor`: sim seconds per wall second in `realtime`.
pub const REALTIME_FACTOR: (f64, f64) = (1e-3, 1e3);

/// Lengths of a drive's geometry: wheel radii, separations, wheelbases, half sizes (m).
pub const LENGTH: (f64, f64) = (1e-3, 1e3);
/// Speed limits of a drive: `max_speed`, `max_wheel_speed` (m/s).
pub const SPEED: (f64, f64) = (1e-6, 1e3);
/// Angular rate limits of a drive: `max_steer_rate` (rad/s).
pub const ANGULAR_RATE: (f64, f64) = (1e-6, 1e3);
/// Mass (kg).
pub const MASS: (f64, f64) = (1e-3, 1e6);
/// Moments of inertia (kg·m²); zero allowed.
pub const INERTIA: (f64, f64) = (0.0, 1e6);
/// Viscous friction (N·m·s/rad).
pub const FRICTION: (f64, f64) = (1e-6, 1e6);
/// Torque limit (N·m).
pub const TORQUE: (f64, f64) = (1e-6, 1e6);
/// The smallest A − B of the torque-driven differential drive (kg·m²): below it the
/// wheel dynamics are singular.
pub const MIN_WHEEL_INERTIA_TERM: f64 = 1e-9;
/// |x|, |y| of a pose (m).
pub const COORDINATE: f64 = 1e6;
/// |θ| of a pose (rad).
pub const HEADING: f64 = 1e6;
/// |vx|, |vy|, |ω| of a `twist` command (clamped to the robot's limits after).
pub const TWIST: f64 = 1e6;
/// `slip_accel`, `slip_lateral`, `noise`, `lateral_noise` of an odometry spec.
pub const ODOMETRY_COEFFICIENT: f64 = 1e3;
/// A command timeout (s); 0 disables.
pub const COMMAND_TIMEOUT: f64 = 1e6;

/// Most stepping threads a server's `world.threads` asks for (each is an OS thread and
/// its stack; 0 is one per core).
pub const STEP_THREADS: usize = 1024;

/// Largest payload of a put on `robot/<id>/cmd` (bytes).
pub const COMMAND_BYTES: usize = 4 * 1024;
/// Live controller tags kept per robot (`robot/<id>/controller/<tag>` tokens); a
/// further token of that robot locks nothing more.
pub const CONTROLLER_TAGS: usize = 8;
/// Largest payload of a query (bytes): a spawn of [`SPAWN_ROBOTS`] specs fits.
pub const REQUEST_BYTES: usize = 64 * 1024 * 1024;
/// Largest command batch put on `cmd_batch` (a batch inside a lockstep `step` has the
/// request limit, [`REQUEST_BYTES`]).
pub const BATCH_BYTES: usize = 16 * 1024 * 1024;
/// Robots one batch may name.
pub const BATCH_ROBOTS: usize = 262_144;
/// Robots one `spawn` request may name.
pub const SPAWN_ROBOTS: usize = 100_000;
/// Ids one `despawn` or `reset_odometry` request, or commands one `step`, may name.
pub const IDS_PER_REQUEST: usize = 1_000_000;
/// Patterns with a `*` that one request may give (the `robots` selector's `id`, a
/// `step`'s `scans`): each is matched against every robot; plain ids are looked up.
pub const ID_WILDCARDS: usize = 16;
/// How deep JSON may nest (serde_json's own recursion limit, 128, applies first).
pub const JSON_DEPTH: usize = 128;
/// Echoed input (an id, a key, a message) is cut to this many bytes.
pub const ECHO_BYTES: usize = 200;
/// Ids named in one error message; the rest are counted.
pub const ECHO_IDS: usize = 5;

/// Check `value` is finite and within `lo..=hi`, naming the field when it is not.
pub fn between(field: &str, value: f64, (lo, hi): (f64, f64)) -> Result<(), ProtoError> {
    finite(field, value)?;
    if (lo..=hi).contains(&value) {
        Ok(())
    } else {
        Err(ProtoError::new(
            ErrorCode::OutOfRange,
            format!("`{field}` = {value:?} must be within [{lo:?}, {hi:?}]"),
        ))
    }
}

/// Check a request's count of items against its limit ([`ErrorCode::TooLarge`]).
pub fn count(field: &str, n: usize, limit: usize) -> Result<(), ProtoError> {
    if n <= limit {
        Ok(())
    } else {
        Err(ProtoError::new(
            ErrorCode::TooLarge,
            format!("`{field}` names {n} items; at most {limit}"),
        ))
    }
}

/// Check the three clock rates (each optional), as `set_rate` and the config give them.
pub fn check_rates(
    step_hz: Option<f64>,
    publish_hz: Option<f64>,
    realtime_factor: Option<f64>,
) -> Result<(), ProtoError> {
    for (name, v, range) in [
        ("step_hz", step_hz, STEP_HZ),
        ("publish_hz", publish_hz, PUBLISH_HZ),
        ("realtime_factor", realtime_factor, REALTIME_FACTOR),
    ] {
        if let Some(v) = v {
            between(name, v, range)?;
        }
    }
    Ok(())
}

/// `text` cut to at most [`ECHO_BYTES`] bytes (on a character boundary), with the
/// number of bytes left out, for error messages and logs that echo input.
pub fn echo(text: &str) -> String {
    if text.len() <= ECHO_BYTES {
        return text.to_string();
    }
    let mut end = ECHO_BYTES;
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    format!("{}… ({} more bytes)", &text[..end], text.len() - end)
}

/// At most [`ECHO_IDS`] ids, each [`echo`]ed, then how many more there are.
pub fn echo_ids<S: AsRef<str>>(ids: &[S]) -> String {
    let shown: Vec<String> = ids
        .iter()
        .take(ECHO_IDS)
        .map(|s| format!("{:?}", echo(s.as_ref())))
        .collect();
    let mut out = format!("[{}", shown.join(", "));
    if ids.len() > ECHO_IDS {
        out.push_str(&format!(", … {} more", ids.len() - ECHO_IDS));
    }
    out.push(']');
    out
}

/// Most beams of one lidar.
pub const LIDAR_BEAMS: u32 = 4096;
/// Farthest range of a lidar (m).
pub const LIDAR_RANGE: f64 = 1000.0;
/// Highest scan rate of a lidar (Hz); a world's `step_hz` bounds it too.
pub const LIDAR_RATE: f64 = 1000.0;
/// Most sensors on one robot.
pub const SENSORS_PER_ROBOT: usize = 8;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn echo_cuts_long_input_on_a_char_boundary() {
        assert_eq!(echo("short"), "short");
        let long = "é".repeat(1000);
        let e = echo(&long);
        assert!(e.len() < ECHO_BYTES + 40, "{}", e.len());
        assert!(e.ends_with("(1800 more bytes)"), "{e}");
        let ids: Vec<String> = (0..10_000).map(|i| format!("r{i}")).collect();
        let e = echo_ids(&ids);
        assert!(e.contains("9995 more"), "{e}");
        assert!(e.len() < 100, "{e}");
    }

    #[test]
    fn rates_outside_their_ranges_are_refused() {
        for (s, p, r) in [
            (Some(1e-300), None, None),
            (None, Some(1e-22), None),
            (None, None, Some(1e-19)),
            (Some(1e6), None, None),
            (None, None, Some(f64::INFINITY)),
        ] {
            let e = check_rates(s, p, r).expect_err("out of range");
            assert!(
                matches!(e.code, ErrorCode::OutOfRange | ErrorCode::NonFinite),
                "{e}"
            );
        }
        check_rates(Some(100.0), Some(20.0), Some(1.0)).expect("defaults");
    }
}
