//! The compact binary encoding of frames and scans (`frame_encoding = "binary"`), for
//! fleets too large for JSON at high rates. Marked with the Zenoh encodings
//! [`FRAME_BINARY_ENCODING`] and [`SCAN_BINARY_ENCODING`]; every other message, and the
//! lockstep `step` reply, stays JSON.
//!
//! Layout, little-endian, no padding (PROTOCOL.md, "Binary frames"):
//!
//! ```text
//! "FSF1"                      4 bytes, magic and version
//! step                        u64
//! time                        f64
//! server                      u8 length, UTF-8 bytes
//! robots                      u32 count, then per robot:
//!   id                        u8 length, UTF-8 bytes
//!   x, y, theta, vx, vy, omega  6 × f64
//!   flags                     u8, bit 0: saturated, bit 1: stalled (contacts are JSON only)
//!   drive                     u8, index in DriveKind::ALL
//!   drive state               the drive's numbers in DriveState field order, f64 each
//! ```
//!
//! A scan (PROTOCOL.md, "Binary scans"):
//!
//! ```text
//! "FSS1"                      4 bytes, magic and version
//! time                        f64
//! robot, sensor               u8 length, UTF-8 bytes, each
//! pose x, y, theta            3 × f64 (world_from_sensor)
//! angle_min, angle_max, angle_increment, time_increment, scan_time, range_min, range_max
//!                             7 × f64
//! ranges                      u32 count, then f32 each (+inf no return, -inf too near)
//! intensities                 u32 count (0: none), then f32 each
//! ```

use crate::command::Twist;
use crate::error::{ErrorCode, ProtoError};
use crate::sensor::LaserScan;
use crate::spec::{DriveKind, Pose};
use crate::state::{DriveState, Frame, RobotState};

/// The Zenoh encoding of a binary frame.
pub const FRAME_BINARY_ENCODING: &str = "application/octet-stream;fleetsim-frame/1";

const MAGIC: &[u8; 4] = b"FSF1";

/// The Zenoh encoding of a binary scan.
pub const SCAN_BINARY_ENCODING: &str = "application/octet-stream;fleetsim-scan/1";

const SCAN_MAGIC: &[u8; 4] = b"FSS1";

fn put_str(out: &mut Vec<u8>, s: &str) {
    // Ids and server ids are at most 64 bytes (`validate_id`).
    let b = &s.as_bytes()[..s.len().min(255)];
    out.push(b.len() as u8);
    out.extend_from_slice(b);
}

/// Encode a frame (its `odometry` is not carried: subscribe to `robot/*/odom`).
pub fn encode_frame(frame: &Frame) -> Vec<u8> {
    let mut out = Vec::with_capacity(32 + frame.robots.len() * 128);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&frame.step.to_le_bytes());
    out.extend_from_slice(&frame.time.to_le_bytes());
    put_str(&mut out, &frame.server);
    out.extend_from_slice(&(frame.robots.len() as u32).to_le_bytes());
    let mut scratch = Vec::with_capacity(8);
    for r in &frame.robots {
        put_str(&mut out, &r.id);
        for v in [
            r.pose.x,
            r.pose.y,
            r.pose.theta,
            r.twist.vx,
            r.twist.vy,
            r.twist.omega,
        ] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.push(u8::from(r.saturated) | u8::from(r.stalled) << 1);
        out.push(r.drive.kind().index() as u8);
        r.drive.write_le(&mut scratch, &mut out);
    }
    out
}

/// A cursor over a binary frame that fails with `malformed` when it runs out.
struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], ProtoError> {
        let end = self.at.checked_add(n).filter(|e| *e <= self.bytes.len());
        let end = end.ok_or_else(|| {
            ProtoError::new(
                ErrorCode::Malformed,
                format!("binary frame truncated at byte {}", self.at),
            )
        })?;
        let s = &self.bytes[self.at..end];
        self.at = end;
        Ok(s)
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], ProtoError> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(N)?);
        Ok(a)
    }

    fn u8(&mut self) -> Result<u8, ProtoError> {
        Ok(self.take(1)?[0])
    }

    fn f64(&mut self) -> Result<f64, ProtoError> {
        let v = f64::from_le_bytes(self.array()?);
        if v.is_finite() {
            Ok(v)
        } else {
            Err(ProtoError::new(
                ErrorCode::NonFinite,
                format!("non-finite number before byte {}", self.at),
            ))
        }
    }

    fn str(&mut self) -> Result<String, ProtoError> {
        let n = usize::from(self.u8()?);
        let b = self.take(n)?;
        String::from_utf8(b.to_vec())
            .map_err(|_| ProtoError::new(ErrorCode::Malformed, "a string is not UTF-8"))
    }
}

/// Decode a binary frame.
pub fn decode_frame(bytes: &[u8]) -> Result<Frame, ProtoError> {
    let mut r = Reader { bytes, at: 0 };
    if r.take(4)? != MAGIC {
        return Err(ProtoError::new(
            ErrorCode::Malformed,
            "not a binary fleetsim frame (magic \"FSF1\")",
        ));
    }
    let step = u64::from_le_bytes(r.array()?);
    let time = r.f64()?;
    let server = r.str()?;
    let n = u32::from_le_bytes(r.array()?) as usize;
    // Each robot takes at least 51 bytes: do not trust a count the payload cannot hold.
    let mut robots = Vec::with_capacity(n.min(bytes.len() / 51));
    for _ in 0..n {
        let id = r.str()?;
        let mut v = [0.0; 6];
        for x in &mut v {
            *x = r.f64()?;
        }
        let flags = r.u8()?;
        let (saturated, stalled) = (flags & 1 == 1, flags & 2 == 2);
        let kind = *DriveKind::ALL.get(usize::from(r.u8()?)).ok_or_else(|| {
            ProtoError::new(ErrorCode::Schema, "unknown drive index in a binary frame")
        })?;
        let mut values = [0.0; 8];
        let count = DriveState::value_count(kind);
        for x in &mut values[..count] {
            *x = r.f64()?;
        }
        robots.push(RobotState {
            id,
            time,
            pose: Pose {
                x: v[0],
                y: v[1],
                theta: v[2],
            },
            twist: Twist::new(v[3], v[4], v[5]),
            saturated,
            stalled,
            contacts: Vec::new(),
            drive: DriveState::from_values(kind, &values[..count]),
        });
    }
    if r.at != bytes.len() {
        return Err(ProtoError::new(
            ErrorCode::Malformed,
            format!("{} bytes after the binary frame", bytes.len() - r.at),
        ));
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

/// Encode a scan.
pub fn encode_scan(scan: &LaserScan) -> Vec<u8> {
    let n = scan.intensities.as_ref().map_or(0, Vec::len);
    let mut out = Vec::with_capacity(100 + 4 * (scan.ranges.len() + n));
    out.extend_from_slice(SCAN_MAGIC);
    out.extend_from_slice(&scan.time.to_le_bytes());
    put_str(&mut out, &scan.robot);
    put_str(&mut out, &scan.sensor);
    for v in [
        scan.pose.x,
        scan.pose.y,
        scan.pose.theta,
        scan.angle_min,
        scan.angle_max,
        scan.angle_increment,
        scan.time_increment,
        scan.scan_time,
        scan.range_min,
        scan.range_max,
    ] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    for values in [&scan.ranges[..], scan.intensities.as_deref().unwrap_or(&[])] {
        out.extend_from_slice(&(values.len() as u32).to_le_bytes());
        for r in values {
            out.extend_from_slice(&r.to_le_bytes());
        }
    }
    out
}

/// Decode a binary scan.
pub fn decode_scan(bytes: &[u8]) -> Result<LaserScan, ProtoError> {
    let mut r = Reader { bytes, at: 0 };
    if r.take(4)? != SCAN_MAGIC {
        return Err(ProtoError::new(
            ErrorCode::Malformed,
            "not a binary fleetsim scan (magic \"FSS1\")",
        ));
    }
    let time = r.f64()?;
    let (robot, sensor) = (r.str()?, r.str()?);
    let mut v = [0.0; 10];
    for x in &mut v {
        *x = r.f64()?;
    }
    let floats = |r: &mut Reader| -> Result<Vec<f32>, ProtoError> {
        let n = u32::from_le_bytes(r.array()?) as usize;
        let raw = r
            .take(n.checked_mul(4).ok_or_else(|| {
                ProtoError::new(ErrorCode::Malformed, "a scan's count overflows")
            })?)?;
        Ok(raw
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect())
    };
    let ranges = floats(&mut r)?;
    let intensities = floats(&mut r)?;
    if r.at != bytes.len() {
        return Err(ProtoError::new(
            ErrorCode::Malformed,
            format!("{} bytes after the binary scan", bytes.len() - r.at),
        ));
    }
    Ok(LaserScan {
        robot,
        sensor,
        time,
        pose: Pose::new(v[0], v[1], v[2]),
        angle_min: v[3],
        angle_max: v[4],
        angle_increment: v[5],
        time_increment: v[6],
        scan_time: v[7],
        range_min: v[8],
        range_max: v[9],
        ranges,
        intensities: (!intensities.is_empty()).then_some(intensities),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::drive::*;

    fn frame() -> Frame {
        let states = [
            DriveState::Differential(DifferentialState {
                wheel_speeds: [0.1, 0.2],
                wheel_angles: [1.0, -2.0],
            }),
            DriveState::DiffDynamics(DiffDynamicsState {
                wheel_rates: [1.0, 2.0],
                wheel_angles: [3.0, 4.0],
                torques: [0.1, -0.1],
            }),
            DriveState::Synchronous(SynchronousState {
                speed: 0.3,
                steer_rate: 0.1,
                wheel_angle: 9.0,
            }),
            DriveState::Tricycle(TricycleState {
                speed: 0.3,
                steer: 0.2,
                wheel_angle: 1.5,
            }),
            DriveState::Ackermann(AckermannState {
                speed: 1.0,
                steer: 0.1,
                steer_target: 0.3,
                wheel_steer: [0.11, 0.09],
                wheel_angles: [5.0, 5.1],
            }),
            DriveState::Omni3(Omni3State {
                wheel_speeds: [0.1, 0.2, 0.3],
                wheel_angles: [1.0, 2.0, 3.0],
            }),
            DriveState::Mecanum(MecanumState {
                wheel_speeds: [0.1, 0.2, 0.3, 0.4],
                wheel_angles: [1.0, 2.0, 3.0, 4.0],
            }),
        ];
        Frame {
            scans: Vec::new(),
            server: "s0".into(),
            step: 42,
            time: 0.42,
            robots: states
                .iter()
                .enumerate()
                .map(|(i, d)| RobotState {
                    id: format!("r{i}"),
                    time: 0.42,
                    pose: Pose {
                        x: i as f64 / 3.0,
                        y: -1.0 / 7.0,
                        theta: 0.5,
                    },
                    twist: Twist::new(0.1, -0.2, 1.0 / 3.0),
                    saturated: i % 2 == 0,
                    stalled: i % 3 == 0,
                    contacts: Vec::new(),
                    drive: *d,
                })
                .collect(),
            odometry: Vec::new(),
        }
    }

    #[test]
    fn frames_round_trip_exactly_for_every_drive() {
        let f = frame();
        let bytes = encode_frame(&f);
        assert_eq!(decode_frame(&bytes), Ok(f.clone()));
        // smaller than JSON
        assert!(bytes.len() * 2 < crate::codec::encode(&f).len());
    }

    #[test]
    fn columnar_frames_round_trip_exactly_and_keep_their_columns_aligned() {
        use crate::columns;
        let f = frame();
        let bytes = columns::encode_frame(&f);
        assert_eq!(columns::decode_frame(&bytes), Ok(f.clone()));
        let via = crate::codec::decode_as::<Frame>(&bytes, columns::FRAME_COLUMNS_ENCODING);
        assert_eq!(via, Ok(f.clone()));
        // The x column starts at a multiple of 8 and holds every robot's x in order.
        let at = (4 + 16 + 1 + 2 + 4 + 4 + 21usize).next_multiple_of(8);
        let x: Vec<f64> = (0..f.robots.len())
            .map(|i| {
                f64::from_le_bytes(
                    bytes[at + 8 * i..at + 8 * i + 8]
                        .try_into()
                        .unwrap_or_default(),
                )
            })
            .collect();
        assert_eq!(x, f.robots.iter().map(|r| r.pose.x).collect::<Vec<_>>());
        let empty = Frame {
            robots: Vec::new(),
            ..f.clone()
        };
        assert_eq!(
            columns::decode_frame(&columns::encode_frame(&empty)),
            Ok(empty)
        );
        for n in 0..bytes.len() {
            assert!(columns::decode_frame(&bytes[..n]).is_err(), "{n} bytes");
        }
        let mut extra = bytes.clone();
        extra.push(0);
        assert!(columns::decode_frame(&extra).is_err());
        let mut nan = bytes.clone();
        nan[at..at + 8].copy_from_slice(&f64::NAN.to_le_bytes());
        assert_eq!(
            columns::decode_frame(&nan).map_err(|e| e.code),
            Err(ErrorCode::NonFinite)
        );
    }

    #[test]
    fn bad_binary_frames_are_errors() {
        let bytes = encode_frame(&frame());
        for cut in [0, 3, 10, 30, bytes.len() - 1] {
            assert_eq!(
                decode_frame(&bytes[..cut]).map_err(|e| e.code),
                Err(ErrorCode::Malformed),
                "cut at {cut}"
            );
        }
        let mut extra = bytes.clone();
        extra.push(0);
        assert!(decode_frame(&extra).is_err());
        let mut nan = bytes.clone();
        nan[12..20].copy_from_slice(&f64::NAN.to_le_bytes());
        assert_eq!(
            decode_frame(&nan).map_err(|e| e.code),
            Err(ErrorCode::NonFinite)
        );
        let mut huge = bytes;
        let at = 4 + 8 + 8 + 1 + 2;
        huge[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(decode_frame(&huge).is_err());
    }
}
