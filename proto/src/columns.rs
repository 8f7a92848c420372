//! The columnar frame encoding (`frame_encoding = "columns"`, magic `FSC1`): every
//! robot's pose and twist as whole f64 columns, so that a client reads them without a
//! loop (Python: `numpy.frombuffer` at an offset). Zenoh encoding
//! [`FRAME_COLUMNS_ENCODING`]; PROTOCOL.md, "Columnar frames".
//!
//! ```text
//! "FSC1"                      4 bytes
//! step u64, time f64
//! server                      u8 length, UTF-8 bytes
//! n                           u32 robots
//! ids                         u32 byte length L, then L bytes: each id and a '\n'
//! padding                     zero bytes up to a multiple of 8 from the payload's start
//! x, y, theta, vx, vy, omega  6 columns of n f64
//! flags                       n u8: bit 0 saturated, bit 1 stalled
//! drive                       n u8: index in DriveKind::ALL
//! drive state                 each robot's DriveState numbers in robot order, f64
//! ```

use crate::error::{ErrorCode, ProtoError};
use crate::spec::{DriveKind, Pose};
use crate::state::{DriveState, Frame, RobotState};
use crate::Twist;

/// The Zenoh encoding of a columnar frame.
pub const FRAME_COLUMNS_ENCODING: &str = "application/octet-stream;fleetsim-columns/1";

const MAGIC: &[u8; 4] = b"FSC1";

/// One robot as a columnar frame carries it (a [`RobotState`] without its time and
/// contacts, its id borrowed).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row<'a> {
    pub id: &'a str,
    pub pose: Pose,
    pub twist: Twist,
    pub saturated: bool,
    pub stalled: bool,
    pub drive: DriveState,
}

impl<'a> From<&'a RobotState> for Row<'a> {
    fn from(r: &'a RobotState) -> Self {
        Row {
            id: &r.id,
            pose: r.pose,
            twist: r.twist,
            saturated: r.saturated,
            stalled: r.stalled,
            drive: r.drive,
        }
    }
}

/// Encode a frame in columns (its `odometry`, `scans` and `contacts` are not carried).
pub fn encode_frame(frame: &Frame) -> Vec<u8> {
    let rows: Vec<Row> = frame.robots.iter().map(Row::from).collect();
    encode_rows(frame.step, frame.time, &frame.server, &rows)
}

/// Encode the robots `rows` of `server` at `step` and `time` in columns.
pub fn encode_rows(step: u64, time: f64, server: &str, rows: &[Row]) -> Vec<u8> {
    let n = rows.len();
    let ids: usize = rows.iter().map(|r| r.id.len() + 1).sum();
    let mut out = Vec::with_capacity(40 + ids + n * (6 * 8 + 2 + 8 * 8));
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&step.to_le_bytes());
    out.extend_from_slice(&time.to_le_bytes());
    let server = &server.as_bytes()[..server.len().min(255)];
    out.push(server.len() as u8);
    out.extend_from_slice(server);
    out.extend_from_slice(&(n as u32).to_le_bytes());
    out.extend_from_slice(&(ids as u32).to_le_bytes());
    for r in rows {
        out.extend_from_slice(r.id.as_bytes());
        out.push(b'\n');
    }
    out.resize(out.len().next_multiple_of(8), 0);
    // The six columns in one pass over the robots, each number written in place.
    let base = out.len();
    out.resize(base + 48 * n, 0);
    let cols = &mut out[base..];
    for (i, r) in rows.iter().enumerate() {
        let values = [
            r.pose.x,
            r.pose.y,
            r.pose.theta,
            r.twist.vx,
            r.twist.vy,
            r.twist.omega,
        ];
        for (k, v) in values.into_iter().enumerate() {
            let at = 8 * (k * n + i);
            cols[at..at + 8].copy_from_slice(&v.to_le_bytes());
        }
    }
    out.extend(
        rows.iter()
            .map(|r| u8::from(r.saturated) | u8::from(r.stalled) << 1),
    );
    out.extend(rows.iter().map(|r| r.drive.kind().index() as u8));
    let mut scratch = Vec::with_capacity(8);
    for r in rows {
        r.drive.write_le(&mut scratch, &mut out);
    }
    out
}

fn malformed(what: impl Into<String>) -> ProtoError {
    ProtoError::new(ErrorCode::Malformed, what)
}

fn take<'a>(bytes: &'a [u8], at: &mut usize, n: usize) -> Result<&'a [u8], ProtoError> {
    let end = at
        .checked_add(n)
        .filter(|e| *e <= bytes.len())
        .ok_or_else(|| malformed(format!("columnar frame truncated at byte {at}")))?;
    let s = &bytes[*at..end];
    *at = end;
    Ok(s)
}

fn f64_at(b: &[u8], i: usize) -> Result<f64, ProtoError> {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[8 * i..8 * i + 8]);
    let v = f64::from_le_bytes(a);
    if v.is_finite() {
        Ok(v)
    } else {
        Err(ProtoError::new(
            ErrorCode::NonFinite,
            "a non-finite number in a columnar frame",
        ))
    }
}

fn u32_at(bytes: &[u8], at: &mut usize) -> Result<u32, ProtoError> {
    let mut a = [0u8; 4];
    a.copy_from_slice(take(bytes, at, 4)?);
    Ok(u32::from_le_bytes(a))
}

/// Decode a columnar frame.
pub fn decode_frame(bytes: &[u8]) -> Result<Frame, ProtoError> {
    let mut at = 0;
    if take(bytes, &mut at, 4)? != MAGIC {
        return Err(malformed("not a columnar fleetsim frame (magic \"FSC1\")"));
    }
    let head = take(bytes, &mut at, 16)?;
    let mut s = [0u8; 8];
    s.copy_from_slice(&head[..8]);
    let step = u64::from_le_bytes(s);
    let time = f64_at(&head[8..], 0)?;
    let len = usize::from(take(bytes, &mut at, 1)?[0]);
    let server = String::from_utf8(take(bytes, &mut at, len)?.to_vec())
        .map_err(|_| malformed("the server id is not UTF-8"))?;
    let n = u32_at(bytes, &mut at)? as usize;
    let ids_len = u32_at(bytes, &mut at)? as usize;
    let ids = std::str::from_utf8(take(bytes, &mut at, ids_len)?)
        .map_err(|_| malformed("the ids are not UTF-8"))?;
    let ids: Vec<&str> = ids.strip_suffix('\n').unwrap_or(ids).split('\n').collect();
    if n == 0 && ids_len == 0 {
        // no robots: an empty ids block
    } else if ids.len() != n {
        return Err(malformed(format!("{} ids for {n} robots", ids.len())));
    }
    at = at.next_multiple_of(8);
    let cols = take(
        bytes,
        &mut at,
        n.checked_mul(48)
            .ok_or_else(|| malformed("too many robots"))?,
    )?;
    let flags = take(bytes, &mut at, n)?;
    let drives = take(bytes, &mut at, n)?;
    let mut robots = Vec::with_capacity(n);
    for i in 0..n {
        let col = |c: usize| f64_at(&cols[8 * n * c..8 * n * (c + 1)], i);
        let kind = *DriveKind::ALL.get(usize::from(drives[i])).ok_or_else(|| {
            ProtoError::new(ErrorCode::Schema, "unknown drive index in a columnar frame")
        })?;
        let count = DriveState::value_count(kind);
        let raw = take(bytes, &mut at, 8 * count)?;
        let mut values = [0.0; 8];
        for (k, v) in values[..count].iter_mut().enumerate() {
            *v = f64_at(raw, k)?;
        }
        robots.push(RobotState {
            id: ids[i].to_string(),
            time,
            pose: Pose {
                x: col(0)?,
                y: col(1)?,
                theta: col(2)?,
            },
            twist: Twist::new(col(3)?, col(4)?, col(5)?),
            saturated: flags[i] & 1 == 1,
            stalled: flags[i] & 2 == 2,
            contacts: Vec::new(),
            drive: DriveState::from_values(kind, &values[..count]),
        });
    }
    if at != bytes.len() {
        return Err(malformed(format!(
            "{} bytes after the columnar frame",
            bytes.len() - at
        )));
    }
    Ok(Frame {
        scans: Vec::new(),
        server,
        step,
        time,
        robots,
        odometry: Vec::new(),
    })
}
