//! The fuzz harness in the test suite: 10⁴ generated hostile inputs through the codec
//! and a world, and 10⁴ against a real server process (`server/benches/fuzz.rs` runs
//! 10⁶ and prints the figures).

#![allow(clippy::unwrap_used)]

#[path = "../benches/common/mod.rs"]
mod common;

use common::fuzz;

#[test]
fn ten_thousand_hostile_inputs_crash_nothing_and_poison_nothing() {
    let r = fuzz::codec_and_world(10_000, 7);
    assert_eq!(r.inputs, 10_000);
    assert_eq!(r.crashes, 0, "{r:?}");
    assert_eq!(r.non_finite, 0, "{r:?}");
    // Every class reached the codec and most inputs were refused, with codes.
    let refused: u64 = r
        .by_code
        .iter()
        .filter(|(c, _)| c.is_some())
        .map(|(_, k)| k)
        .sum();
    assert!(refused > 30_000, "{r:?}");
    for code in [
        "malformed",
        "schema",
        "unknown_field",
        "non_finite",
        "out_of_range",
        "invalid_id",
    ] {
        assert!(
            r.by_code.keys().flatten().any(|c| c.to_string() == code),
            "no input was refused as {code}: {r:?}"
        );
    }
}

#[test]
fn ten_thousand_hostile_inputs_leave_a_server_process_stepping() {
    let (mut child, port) =
        fuzz::start_server(env!("CARGO_BIN_EXE_fleetsim-server"), "fuzzt", 100.0);
    let rt = tokio::runtime::Runtime::new().unwrap();
    let r = rt.block_on(fuzz::against_server(&mut child, "fuzzt", port, 10_000, 3));
    let _ = child.kill();
    let _ = child.wait();
    assert!(!r.crashed, "{r:?}");
    let s = r.stats.as_ref().unwrap();
    assert!(s.errors_total > 1000, "{r:?}");
    // A loose floor for a debug build on a shared machine; the bench holds 90 %.
    assert!(r.steps_per_s >= 0.5 * r.step_hz, "{r:?}");
    assert!(r.rss_after_kib < r.rss_before_kib + 256 * 1024, "{r:?}");
}
