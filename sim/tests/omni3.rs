//! The three-wheel omnidirectional drive against Holland's table (lecture 2.2.5).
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
fn omni3_holland_table() {
    let o = Omni3(omni_p());
    let r = o.base_radius;
    let s3 = 3f64.sqrt();
    assert_wheels(
        o.wheel_speeds(Twist::new(1.0, 0.0, 0.0)),
        [1.0, -0.5, -0.5],
        1e-15,
        "(1,0,0)",
    );
    assert_wheels(
        o.wheel_speeds(Twist::new(0.0, 1.0, 0.0)),
        [0.0, s3 / 2.0, -s3 / 2.0],
        1e-15,
        "(0,1,0)",
    );
    assert_wheels(
        o.wheel_speeds(Twist::new(0.0, 0.0, 1.0)),
        [r, r, r],
        1e-15,
        "(0,0,1)",
    );
    // Lecture's inverse: v_x = (2v₁ − v₂ − v₃)/3, v_y = (v₂ − v₃)/√3, ω = (v₁+v₂+v₃)/(3R).
    let w = [0.3, -0.2, 0.7];
    let tw = o.body_twist(&w);
    assert_twist(
        tw,
        Twist::new(
            (2.0 * w[0] - w[1] - w[2]) / 3.0,
            (w[1] - w[2]) / s3,
            (w[0] + w[1] + w[2]) / (3.0 * r),
        ),
        1e-15,
        "Holland inverse",
    );
    for t in twist_grid() {
        assert_wheels(o.wheel_speeds(t), holland(t, r), 1e-15, "Holland");
    }
}
