//! `Model::twist_bounds`: the box of twists a `twist` command reaches, from each drive's
//! inverse kinematics, against the drives' closed-form limits.

#![allow(clippy::unwrap_used)]

use fleetsim_proto::DriveSpec;
use fleetsim_sim::Model;

fn bounds(json: &str) -> (f64, f64, f64) {
    let spec: DriveSpec = serde_json::from_str(json).unwrap();
    let b = Model::new(&spec).unwrap().twist_bounds();
    (b.vx, b.vy, b.omega)
}

fn close(a: (f64, f64, f64), b: (f64, f64, f64)) {
    let d = (a.0 - b.0)
        .abs()
        .max((a.1 - b.1).abs())
        .max((a.2 - b.2).abs());
    assert!(d < 1e-12, "{a:?} vs {b:?}");
}

#[test]
fn each_drive_reports_the_limits_of_its_own_kinematics() {
    // Differential: v = w, ω = 2w/D.
    close(
        bounds(
            r#"{"type":"differential","wheel_separation":0.4,"wheel_radius":0.05,"max_wheel_speed":1.5}"#,
        ),
        (1.5, 0.0, 7.5),
    );
    // Synchronous: its two limits.
    close(
        bounds(
            r#"{"type":"synchronous","wheel_radius":0.05,"max_speed":0.8,"max_steer_rate":2.0}"#,
        ),
        (0.8, 0.0, 2.0),
    );
    // Mecanum: v_x = v_y = w, ω = w/(a + b).
    close(
        bounds(
            r#"{"type":"mecanum","wheel_radius":0.05,"half_length":0.2,"half_width":0.15,"max_wheel_speed":1.0}"#,
        ),
        (1.0, 1.0, 1.0 / 0.35),
    );
    // Omni3: ω = w/R; the lateral axis reaches 2w/√3.
    close(
        bounds(r#"{"type":"omni3","wheel_radius":0.03,"base_radius":0.15,"max_wheel_speed":1.0}"#),
        (1.0, 2.0 / 3f64.sqrt(), 1.0 / 0.15),
    );
    // Ackermann: no turn in place; |ω| ≤ v_max / R_min with R_min = d / tan α_max.
    let (vx, vy, omega) = bounds(
        r#"{"type":"ackermann","wheelbase":0.6,"track":0.4,"wheel_radius":0.08,"max_speed":2.0,"max_steer_angle":0.6}"#,
    );
    assert_eq!((vx, vy), (2.0, 0.0));
    assert!((omega - 2.0 * 0.6f64.tan() / 0.6).abs() < 1e-9, "{omega}");
}
