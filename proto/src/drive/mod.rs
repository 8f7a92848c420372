//! The drive registry: one line per drive type, and the wire tables it generates.
//!
//! [`drives!`](crate::drives) is the one list of drive types. Every per-drive table in
//! the workspace is generated from it: here [`DriveKind`], [`DriveSpec`], [`DriveState`]
//! with its binary layout, and the native commands of each drive; in `fleetsim-sim` the
//! model dispatch, the stores and the encoders. Each drive's wire types live in a file of
//! their own (`differential.rs`, …): its parameters, its state (declared with
//! `drive_state!`, which also derives the binary layout) and its [`Drive`] facts.
//!
//! Adding a drive type: its file here, its model file in `fleetsim-sim`, its native
//! command variants in [`crate::Command`], and one line in [`drives!`](crate::drives).
//! A forgotten place is a compile error: every generated `match` is exhaustive.

use crate::command::Command;
use serde::{Deserialize, Serialize};
use std::f64::consts::FRAC_PI_2;

/// The drive registry. Invokes the macro `$then` with `[args]` (whatever follows
/// `$then,`), then one line per drive type: `Variant module Params State [NativeCommand
/// …];` — the [`DriveKind`] variant, the module of its wire types and of its model (and
/// its `type` tag on the wire), its parameter and state structs, and the [`Command`]
/// variants native to it.
#[macro_export]
macro_rules! drives {
    ($then:ident $(, $($args:tt)*)?) => {
        $then! {
            [$($($args)*)?]
            Differential differential DifferentialParams DifferentialState [Wheels];
            DiffDynamics diff_dynamics DiffDynamicsParams DiffDynamicsState [Torques];
            Synchronous synchronous SynchronousParams SynchronousState [Synchronous];
            Tricycle tricycle TricycleParams TricycleState [Tricycle];
            Ackermann ackermann AckermannParams AckermannState [Ackermann AckermannRate];
            Omni3 omni3 Omni3Params Omni3State [Omni3];
            Mecanum mecanum MecanumParams MecanumState [Mecanum];
        }
    };
}

/// Facts about a drive type that belong to the wire, implemented by its parameter struct.
pub trait Drive: Copy + std::fmt::Debug + PartialEq {
    const KIND: DriveKind;
    /// The rolling wheels that carry an encoder, in the order of `radius_error` and of
    /// published counts.
    const ENCODERS: &'static [&'static str];
    /// Whether the drive has a steering encoder.
    const STEER_ENCODER: bool;
    /// Its part of a published state.
    type State: Values + Copy + std::fmt::Debug + PartialEq + Default;
}

/// A state's numbers in field order, for the binary frame encoding.
pub trait Values: Sized {
    /// How many numbers.
    const COUNT: usize;
    fn write(&self, out: &mut Vec<f64>);
    /// Reads [`Values::COUNT`] numbers (zero for any missing).
    fn read(v: &mut std::slice::Iter<'_, f64>) -> Self;
}

impl Values for f64 {
    const COUNT: usize = 1;
    fn write(&self, out: &mut Vec<f64>) {
        out.push(*self);
    }
    fn read(v: &mut std::slice::Iter<'_, f64>) -> Self {
        v.next().copied().unwrap_or(0.0)
    }
}

impl<const N: usize> Values for [f64; N] {
    const COUNT: usize = N;
    fn write(&self, out: &mut Vec<f64>) {
        out.extend_from_slice(self);
    }
    fn read(v: &mut std::slice::Iter<'_, f64>) -> Self {
        std::array::from_fn(|_| f64::read(v))
    }
}

/// Declare a drive's state struct: serde (unknown fields rejected) and its
/// [`Values`] layout, in field order.
macro_rules! drive_state {
    ($(#[$meta:meta])* $name:ident { $($(#[$fmeta:meta])* $field:ident : $ty:ty,)* }) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
        #[serde(deny_unknown_fields)]
        pub struct $name {
            $($(#[$fmeta])* pub $field: $ty,)*
        }

        impl $crate::drive::Values for $name {
            const COUNT: usize = 0 $(+ <$ty as $crate::drive::Values>::COUNT)*;
            fn write(&self, out: &mut Vec<f64>) {
                $($crate::drive::Values::write(&self.$field, out);)*
            }
            fn read(v: &mut std::slice::Iter<'_, f64>) -> Self {
                $name { $($field: <$ty as $crate::drive::Values>::read(v),)* }
            }
        }
    };
}
use drive_state;

fn one() -> f64 {
    1.0
}
fn two() -> f64 {
    2.0
}
fn half_pi() -> f64 {
    FRAC_PI_2
}
fn default_steer_angle() -> f64 {
    0.6
}

macro_rules! wire_tables {
    ([] $($variant:ident $module:ident $params:ident $state:ident [$($command:ident)+];)*) => {
        $(pub mod $module;)*
        $(pub use $module::{$params, $state};)*

        /// The drive types fleetsim simulates; on the wire, their snake_case names.
        #[derive(
            Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize,
            strum::EnumString, strum::IntoStaticStr, strum::Display, strum::VariantArray,
        )]
        #[serde(rename_all = "snake_case")]
        #[strum(serialize_all = "snake_case")]
        pub enum DriveKind {
            $($variant,)*
        }

        /// A drive type and its parameters, tagged by `type`.
        #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
        #[serde(tag = "type", rename_all = "snake_case")]
        pub enum DriveSpec {
            $($variant($params),)*
        }

        /// Drive-specific state, tagged by `type` (the drive type). Wheel speeds are rim
        /// speeds (m/s); wheel angles are accumulated rotations (rad); steering angles
        /// in rad.
        #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
        #[serde(tag = "type", rename_all = "snake_case")]
        pub enum DriveState {
            $($variant($state),)*
        }

        impl DriveSpec {
            pub fn kind(&self) -> DriveKind {
                match self {
                    $(DriveSpec::$variant(_) => DriveKind::$variant,)*
                }
            }
        }

        impl DriveState {
            pub fn kind(&self) -> DriveKind {
                match self {
                    $(DriveState::$variant(_) => DriveKind::$variant,)*
                }
            }

            /// How many numbers the binary encoding carries for a drive of this kind.
            pub fn value_count(kind: DriveKind) -> usize {
                match kind {
                    $(DriveKind::$variant => <$state as Values>::COUNT,)*
                }
            }

            /// The numbers of this state in field order (arrays flattened).
            pub fn values(&self) -> Vec<f64> {
                let mut out = Vec::with_capacity(Self::value_count(self.kind()));
                self.write_values(&mut out);
                out
            }

            /// [`DriveState::values`], appended to `out` (an encoder's scratch, reused).
            pub fn write_values(&self, out: &mut Vec<f64>) {
                match self {
                    $(DriveState::$variant(s) => s.write(out),)*
                }
            }

            /// [`DriveState::values`] as little-endian bytes appended to `out`, through
            /// `scratch` (cleared first).
            pub fn write_le(&self, scratch: &mut Vec<f64>, out: &mut Vec<u8>) {
                scratch.clear();
                self.write_values(scratch);
                for v in scratch.iter() {
                    out.extend_from_slice(&v.to_le_bytes());
                }
            }

            /// The inverse of [`DriveState::values`] (zero for numbers `v` lacks).
            pub fn from_values(kind: DriveKind, v: &[f64]) -> DriveState {
                let mut v = v.iter();
                match kind {
                    $(DriveKind::$variant => DriveState::$variant(<$state as Values>::read(&mut v)),)*
                }
            }
        }

        impl DriveKind {
            /// The rolling wheels that carry an encoder, in the order of `radius_error`
            /// and of published counts.
            pub fn encoder_wheels(self) -> &'static [&'static str] {
                match self {
                    $(DriveKind::$variant => <$params as Drive>::ENCODERS,)*
                }
            }

            /// Whether the drive has a steering encoder.
            pub fn has_steer_encoder(self) -> bool {
                match self {
                    $(DriveKind::$variant => <$params as Drive>::STEER_ENCODER,)*
                }
            }
        }

        impl Command {
            /// The drive type a native command is for; `None` for `stop` and `twist`.
            pub fn drive_kind(&self) -> Option<DriveKind> {
                match self {
                    Command::Stop {} | Command::Twist { .. } => None,
                    $($(Command::$command { .. })|+ => Some(DriveKind::$variant),)*
                }
            }
        }

        // Each parameter struct names its own kind and state.
        $(const _: () = assert!(matches!(<$params as Drive>::KIND, DriveKind::$variant));)*
        $(const _: fn(<$params as Drive>::State) -> $state = |s| s;)*
    };
}

crate::drives!(wire_tables);

impl DriveKind {
    /// Every drive type, in registry order (the binary frame's drive index).
    pub const ALL: &'static [DriveKind] = <DriveKind as strum::VariantArray>::VARIANTS;

    /// This type's place in [`DriveKind::ALL`]: the drive index binary and columnar frames
    /// carry.
    pub fn index(self) -> usize {
        DriveKind::ALL.iter().position(|k| *k == self).unwrap_or(0)
    }

    /// The wire name.
    pub fn as_str(self) -> &'static str {
        self.into()
    }

    pub fn parse(s: &str) -> Option<DriveKind> {
        s.parse().ok()
    }
}
