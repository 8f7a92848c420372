//! The mecanum drive against Taheri et al.'s table.
//!
//! Independent tests of the pure simulation core's drive models against the lecture's
//! equations (lecture 2, "Lokomocija mobilnih robota"; see `NOTES.md`). Every expected
//! value is computed from the lecture's formulas in the test itself (closed forms, or a
//! reference integration written here); the implementation is only ever the thing under
//! test. Shared parameters and helpers: `common/mod.rs`.

#![allow(clippy::unwrap_used)]

mod common;

use common::*;

#[test]
fn mecanum_table() {
    let me = Mecanum(mec_p());
    let l = me.half_length + me.half_width;
    assert_wheels(
        me.wheel_speeds(Twist::new(1.0, 0.0, 0.0)),
        [1.0, 1.0, 1.0, 1.0],
        1e-15,
        "pure vx",
    );
    assert_wheels(
        me.wheel_speeds(Twist::new(0.0, 1.0, 0.0)),
        [-1.0, 1.0, 1.0, -1.0],
        1e-15,
        "pure vy",
    );
    assert_wheels(
        me.wheel_speeds(Twist::new(0.0, 0.0, 1.0)),
        [-l, l, -l, l],
        1e-15,
        "pure ω",
    );
    // Forward of the doc comment: v_x = Σ/4, v_y = (−FL+FR+RL−RR)/4, ω = (−FL+FR−RL+RR)/(4(l_x+l_y)).
    let w = [0.4, -0.1, 0.25, 0.9];
    assert_twist(
        me.body_twist(&w),
        Twist::new(
            (w[0] + w[1] + w[2] + w[3]) / 4.0,
            (-w[0] + w[1] + w[2] - w[3]) / 4.0,
            (-w[0] + w[1] - w[2] + w[3]) / (4.0 * l),
        ),
        1e-15,
        "mecanum forward",
    );
}
