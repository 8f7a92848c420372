//! Command batches: many robots' commands in one binary message, robots named once,
//! then packed f64 columns per command type (PROTOCOL.md, "Command batches"). A batch
//! is put on `cmd_batch` (realtime and fast worlds), or sent as a lockstep `step`
//! (magic `FSQ1`) whose reply comes in the world's frame encoding.
//!
//! ```text
//! "FSB1"                      4 bytes ("FSQ1" + steps u32 for a lockstep step)
//! names                       u32 count, then each id: u8 length, UTF-8 bytes
//! blocks, to the end, each:
//!   kind                      u8, index in KINDS
//!   n                         u32 robots
//!   robots                    n × u32, indices into names
//!   values                    k columns of n f64 (k = width(kind)), in the command's
//!                             field order (twist: vx, vy, omega)
//! ```

use crate::error::{ErrorCode, ProtoError};
use crate::spec::validate_id;
use crate::Command;
use std::sync::Arc;

/// The Zenoh encoding of a batch (and of a binary lockstep step).
pub const BATCH_ENCODING: &str = "application/octet-stream;fleetsim-batch/1";

const MAGIC: &[u8; 4] = b"FSB1";
const STEP_MAGIC: &[u8; 4] = b"FSQ1";

/// The command types of a block, by index.
pub const KINDS: [&str; 10] = [
    "stop",
    "twist",
    "wheels",
    "torques",
    "synchronous",
    "tricycle",
    "ackermann",
    "ackermann_rate",
    "omni3",
    "mecanum",
];

/// Numbers per command of each kind.
pub const WIDTHS: [usize; 10] = [0, 3, 2, 2, 2, 2, 2, 2, 3, 4];

fn kind_of(c: &Command) -> (usize, Vec<f64>) {
    match *c {
        Command::Stop {} => (0, vec![]),
        Command::Twist { vx, vy, omega } => (1, vec![vx, vy, omega]),
        Command::Wheels { left, right } => (2, vec![left, right]),
        Command::Torques { left, right } => (3, vec![left, right]),
        Command::Synchronous { v, omega } => (4, vec![v, omega]),
        Command::Tricycle { v, steer } => (5, vec![v, steer]),
        Command::Ackermann { v, steer } => (6, vec![v, steer]),
        Command::AckermannRate { v, steer_rate } => (7, vec![v, steer_rate]),
        Command::Omni3 { wheels } => (8, wheels.to_vec()),
        Command::Mecanum { wheels } => (9, wheels.to_vec()),
    }
}

fn command(kind: usize, v: &[f64]) -> Command {
    match kind {
        1 => Command::Twist {
            vx: v[0],
            vy: v[1],
            omega: v[2],
        },
        2 => Command::Wheels {
            left: v[0],
            right: v[1],
        },
        3 => Command::Torques {
            left: v[0],
            right: v[1],
        },
        4 => Command::Synchronous {
            v: v[0],
            omega: v[1],
        },
        5 => Command::Tricycle {
            v: v[0],
            steer: v[1],
        },
        6 => Command::Ackermann {
            v: v[0],
            steer: v[1],
        },
        7 => Command::AckermannRate {
            v: v[0],
            steer_rate: v[1],
        },
        8 => Command::Omni3 {
            wheels: [v[0], v[1], v[2]],
        },
        9 => Command::Mecanum {
            wheels: [v[0], v[1], v[2], v[3]],
        },
        _ => Command::Stop {},
    }
}

fn body(commands: &[(String, Command)], out: &mut Vec<u8>) {
    out.extend_from_slice(&(commands.len() as u32).to_le_bytes());
    for (id, _) in commands {
        let b = &id.as_bytes()[..id.len().min(255)];
        out.push(b.len() as u8);
        out.extend_from_slice(b);
    }
    let mut blocks: Vec<(Vec<u32>, Vec<Vec<f64>>)> = vec![(Vec::new(), Vec::new()); KINDS.len()];
    for (i, (_, c)) in commands.iter().enumerate() {
        let (k, v) = kind_of(c);
        blocks[k].0.push(i as u32);
        blocks[k].1.push(v);
    }
    for (k, (robots, values)) in blocks.iter().enumerate() {
        if robots.is_empty() {
            continue;
        }
        out.push(k as u8);
        out.extend_from_slice(&(robots.len() as u32).to_le_bytes());
        for r in robots {
            out.extend_from_slice(&r.to_le_bytes());
        }
        for col in 0..WIDTHS[k] {
            for v in values {
                out.extend_from_slice(&v[col].to_le_bytes());
            }
        }
    }
}

/// Encode a batch put.
pub fn encode(commands: &[(String, Command)]) -> Vec<u8> {
    let mut out = MAGIC.to_vec();
    body(commands, &mut out);
    out
}

/// Encode a binary lockstep step.
pub fn encode_step(steps: u32, commands: &[(String, Command)]) -> Vec<u8> {
    let mut out = STEP_MAGIC.to_vec();
    out.extend_from_slice(&steps.to_le_bytes());
    body(commands, &mut out);
    out
}

/// Whether `bytes` is a binary lockstep step (`FSQ1`).
pub fn is_step(bytes: &[u8]) -> bool {
    bytes.starts_with(STEP_MAGIC)
}

fn bad(code: ErrorCode, message: impl Into<String>) -> ProtoError {
    ProtoError::new(code, message)
}

struct Cursor<'a> {
    b: &'a [u8],
    at: usize,
}

impl<'a> Cursor<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], ProtoError> {
        let end = self
            .at
            .checked_add(n)
            .filter(|e| *e <= self.b.len())
            .ok_or_else(|| {
                bad(
                    ErrorCode::Malformed,
                    format!("batch truncated at byte {}", self.at),
                )
            })?;
        let s = &self.b[self.at..end];
        self.at = end;
        Ok(s)
    }

    fn u32(&mut self) -> Result<u32, ProtoError> {
        let mut a = [0u8; 4];
        a.copy_from_slice(self.take(4)?);
        Ok(u32::from_le_bytes(a))
    }
}

/// The names section of a batch, decoded and checked. A receiver keeps the last one
/// ([`decode_step_with`]): the next batch that names the same robots in the same order,
/// as a control loop's does, is matched byte for byte and not decoded again.
#[derive(Debug, PartialEq)]
pub struct Names {
    raw: Vec<u8>,
    ids: Vec<String>,
}

impl Names {
    /// The robots, in the batch's order.
    pub fn ids(&self) -> &[String] {
        &self.ids
    }
}

/// A decoded batch: its names, and for each commanded robot its index in them and its
/// command (in the batch's block order).
#[derive(Debug, PartialEq)]
pub struct Commands {
    pub names: Arc<Names>,
    pub commands: Vec<(u32, Command)>,
}

impl Commands {
    /// Each commanded robot's id with its command.
    pub fn iter(&self) -> impl Iterator<Item = (&String, &Command)> {
        self.commands
            .iter()
            .map(|(k, c)| (&self.names.ids[*k as usize], c))
    }
}

fn decode_names(c: &mut Cursor, last: Option<&Arc<Names>>) -> Result<Arc<Names>, ProtoError> {
    let start = c.at;
    let n = c.u32()? as usize;
    crate::limits::count("batch robots", n, crate::limits::BATCH_ROBOTS)?;
    if let Some(last) = last {
        // Where the section ends, by its lengths alone; the same bytes as the last
        // batch's are the same, already checked, names.
        let mut end = c.at;
        for _ in 0..n {
            match c.b.get(end) {
                Some(&len) => end += 1 + usize::from(len),
                None => break,
            }
        }
        if c.b.get(start..end) == Some(last.raw.as_slice()) {
            c.at = end;
            return Ok(last.clone());
        }
    }
    let mut ids = Vec::with_capacity(n.min(c.b.len()));
    let mut seen = std::collections::HashSet::with_capacity_and_hasher(
        n.min(c.b.len()),
        foldhash::fast::RandomState::default(),
    );
    for _ in 0..n {
        let len = usize::from(c.take(1)?[0]);
        let id = std::str::from_utf8(c.take(len)?)
            .map_err(|_| bad(ErrorCode::InvalidId, "a robot id in the batch is not UTF-8"))?;
        validate_id(id)?;
        if !seen.insert(id) {
            return Err(bad(
                ErrorCode::DuplicateId,
                format!(
                    "robot {:?} is named twice in one batch",
                    crate::limits::echo(id)
                ),
            ));
        }
        ids.push(id.to_string());
    }
    Ok(Arc::new(Names {
        raw: c.b[start..c.at].to_vec(),
        ids,
    }))
}

fn decode_body(c: &mut Cursor, last: Option<&Arc<Names>>) -> Result<Commands, ProtoError> {
    let names = decode_names(c, last)?;
    let n = names.ids.len();
    let mut given = vec![false; n];
    let mut commands = Vec::with_capacity(n);
    while c.at < c.b.len() {
        let kind = usize::from(c.take(1)?[0]);
        if kind >= KINDS.len() {
            return Err(bad(
                ErrorCode::Schema,
                format!("unknown command kind {kind} in a batch"),
            ));
        }
        let m = c.u32()? as usize;
        let robots = c.take(
            m.checked_mul(4)
                .ok_or_else(|| bad(ErrorCode::TooLarge, "block too long"))?,
        )?;
        let width = WIDTHS[kind];
        let values = c.take(
            m.checked_mul(8 * width)
                .ok_or_else(|| bad(ErrorCode::TooLarge, "block too long"))?,
        )?;
        let value = |col: usize, i: usize| {
            let at = 8 * (col * m + i);
            let mut a = [0u8; 8];
            a.copy_from_slice(&values[at..at + 8]);
            f64::from_le_bytes(a)
        };
        let mut v = [0.0; 4];
        for i in 0..m {
            let mut a = [0u8; 4];
            a.copy_from_slice(&robots[4 * i..4 * i + 4]);
            let r = u32::from_le_bytes(a);
            let seen = given.get_mut(r as usize).ok_or_else(|| {
                bad(
                    ErrorCode::OutOfRange,
                    format!("robot index {r} of {n} names"),
                )
            })?;
            let id = &names.ids[r as usize];
            if *seen {
                return Err(bad(
                    ErrorCode::DuplicateId,
                    format!("robot {id:?} has two commands in one batch"),
                ));
            }
            *seen = true;
            for (col, x) in v[..width].iter_mut().enumerate() {
                *x = value(col, i);
            }
            let cmd = command(kind, &v[..width]);
            cmd.validate().map_err(|e| e.at(format!("robot {id:?}")))?;
            commands.push((r, cmd));
        }
    }
    Ok(Commands { names, commands })
}

/// Each commanded robot's id and command, in the order of the names.
fn by_name(mut c: Commands) -> Vec<(String, Command)> {
    c.commands.sort_unstable_by_key(|(k, _)| *k);
    c.commands
        .into_iter()
        .map(|(k, cmd)| (c.names.ids[k as usize].clone(), cmd))
        .collect()
}

/// Decode a batch put: each named robot with its command (names without one are
/// left out). All or nothing: a bad id, index, number or a robot named twice refuses it.
pub fn decode(bytes: &[u8]) -> Result<Vec<(String, Command)>, ProtoError> {
    let mut c = Cursor { b: bytes, at: 0 };
    if c.take(4)? != MAGIC {
        return Err(bad(
            ErrorCode::Malformed,
            "not a fleetsim batch (magic \"FSB1\")",
        ));
    }
    decode_body(&mut c, None).map(by_name)
}

/// Decode a binary lockstep step: its step count and commands.
pub fn decode_step(bytes: &[u8]) -> Result<(u32, Vec<(String, Command)>), ProtoError> {
    decode_step_with(bytes, None).map(|(steps, c)| (steps, by_name(c)))
}

/// [`decode_step`], its names taken from `last` when they are the same bytes (a loop
/// sends the same robots every step): keep the returned [`Commands::names`] for the next
/// call.
pub fn decode_step_with(
    bytes: &[u8],
    last: Option<&Arc<Names>>,
) -> Result<(u32, Commands), ProtoError> {
    let mut c = Cursor { b: bytes, at: 0 };
    if c.take(4)? != STEP_MAGIC {
        return Err(bad(
            ErrorCode::Malformed,
            "not a fleetsim step (magic \"FSQ1\")",
        ));
    }
    let steps = c.u32()?;
    if steps == 0 || steps > crate::control::MAX_STEPS_PER_REQUEST {
        return Err(bad(
            ErrorCode::OutOfRange,
            format!(
                "steps must be 1 to {}, not {steps}",
                crate::control::MAX_STEPS_PER_REQUEST
            ),
        ));
    }
    Ok((steps, decode_body(&mut c, last)?))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Vec<(String, Command)> {
        vec![
            (
                "a".into(),
                Command::Twist {
                    vx: 0.1,
                    vy: 0.0,
                    omega: -0.2,
                },
            ),
            ("b".into(), Command::Stop {}),
            (
                "c".into(),
                Command::Mecanum {
                    wheels: [0.1, 0.2, 0.3, 0.4],
                },
            ),
            (
                "d".into(),
                Command::Twist {
                    vx: 0.5,
                    vy: 0.25,
                    omega: 1.0,
                },
            ),
            (
                "e".into(),
                Command::AckermannRate {
                    v: 1.0,
                    steer_rate: -0.5,
                },
            ),
        ]
    }

    #[test]
    fn batches_and_steps_round_trip() {
        let mut want = sample();
        assert_eq!(decode(&encode(&want)), Ok(want.clone()));
        assert_eq!(decode_step(&encode_step(7, &want)), Ok((7, want.clone())));
        want.clear();
        assert_eq!(decode(&encode(&want)), Ok(want));
    }

    #[test]
    fn bad_batches_are_refused_whole_with_their_code() {
        let good = encode(&sample());
        for n in 4..good.len() {
            // A cut inside the names or a block is an error; a cut exactly between
            // blocks is a shorter, valid batch.
            if let Ok(v) = decode(&good[..n]) {
                assert!(v.len() < sample().len());
            }
        }
        let code = |b: &[u8]| decode(b).map_err(|e| e.code);
        assert_eq!(code(b"FSX1"), Err(ErrorCode::Malformed));
        // Robot "a" named twice, and one name given two commands.
        let twice = encode(&[
            ("a".into(), Command::Stop {}),
            ("a".into(), Command::Stop {}),
        ]);
        assert_eq!(code(&twice), Err(ErrorCode::DuplicateId));
        let mut dup = encode(&[
            ("a".into(), Command::Stop {}),
            ("b".into(), Command::Stop {}),
        ]);
        let at = dup.len() - 4; // the second entry's index: 1 ("b") → 0 ("a")
        dup[at..].copy_from_slice(&0u32.to_le_bytes());
        assert_eq!(code(&dup), Err(ErrorCode::DuplicateId));
        let nan = encode(&[(
            "a".into(),
            Command::Twist {
                vx: f64::NAN,
                vy: 0.0,
                omega: 0.0,
            },
        )]);
        assert_eq!(code(&nan), Err(ErrorCode::NonFinite));
        let bad_id = encode(&[("a b".into(), Command::Stop {})]);
        assert_eq!(code(&bad_id), Err(ErrorCode::InvalidId));
        let mut index = encode(&[("a".into(), Command::Stop {})]);
        let at = index.len() - 4;
        index[at..].copy_from_slice(&9u32.to_le_bytes());
        assert_eq!(code(&index), Err(ErrorCode::OutOfRange));
        let mut kind = encode(&[("a".into(), Command::Stop {})]);
        let at = kind.len() - 9;
        kind[at] = 77;
        assert_eq!(code(&kind), Err(ErrorCode::Schema));
        assert_eq!(
            decode_step(&encode_step(0, &[])).map_err(|e| e.code),
            Err(ErrorCode::OutOfRange)
        );
    }

    #[test]
    fn the_same_names_are_taken_from_the_last_batch_and_new_ones_decoded() {
        let want = sample();
        let bytes = encode_step(2, &want);
        let (_, first) = decode_step_with(&bytes, None).expect("a good step");
        let (steps, again) = decode_step_with(&bytes, Some(&first.names)).expect("again");
        assert_eq!(steps, 2);
        assert!(Arc::ptr_eq(&first.names, &again.names));
        assert_eq!(again.iter().count(), want.len());
        // Other names (one id changed, same length) are decoded afresh and checked.
        let mut other = want.clone();
        other[1].0 = "x".into();
        let (_, fresh) =
            decode_step_with(&encode_step(2, &other), Some(&first.names)).expect("other");
        assert!(!Arc::ptr_eq(&first.names, &fresh.names));
        assert_eq!(fresh.names.ids()[1], "x");
        other[1].0 = "a b".into();
        let bad = decode_step_with(&encode_step(2, &other), Some(&first.names));
        assert_eq!(bad.map_err(|e| e.code), Err(ErrorCode::InvalidId));
        // Cut inside the names, a step is refused even when the names before the cut
        // match.
        let names_end = 8 + first.names.raw.len();
        let cut = decode_step_with(&bytes[..names_end - 1], Some(&first.names));
        assert_eq!(cut.map_err(|e| e.code), Err(ErrorCode::Malformed));
    }
}
