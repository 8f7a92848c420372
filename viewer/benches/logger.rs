//! The logger at 10,000 robots (issue 19): `examples/fleet-10k.toml`'s fleet driven by
//! each model's demo motion, a frame logged every 0.1 s of sim time (`--hz 10`) to an
//! `.rrd` file with `--save`'s batching. Frames logged per second of wall time (the
//! logger alone: stepping is not timed) and bytes per robot and second of sim time in
//! the file. Writes `target/bench/logger.json`.
//!
//! `cargo bench -p fleetsim-rerun --bench logger [-- --frames N]`

#[path = "../../sim/benches/common/record.rs"]
mod record;

use fleetsim_proto::Frame;
use fleetsim_rerun::app::save_batching;
use fleetsim_rerun::logger::{Logger, Options};
use record::{stats, Record};
use std::time::Instant;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let frames: usize = args
        .iter()
        .position(|a| a == "--frames")
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(100);
    let config = fleetsim_server::Config::load(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/fleet-10k.toml"),
    )?;
    let specs = config.specs();
    let n = specs.len();
    let mut world = fleetsim_sim::World::new();
    world.spawn(specs.clone(), 0.0, 0.0)?;
    let models: Vec<(String, fleetsim_sim::Model)> = specs
        .iter()
        .map(|s| Ok((s.id.clone(), fleetsim_sim::Model::new(&s.drive)?)))
        .collect::<Result<_, fleetsim_proto::ProtoError>>()?;
    let path = std::env::temp_dir().join(format!("fleetsim-logger-{}.rrd", std::process::id()));
    let rec = rerun::RecordingStreamBuilder::new("fleetsim-bench")
        .batcher_config(save_batching())
        .save(&path)?;
    let mut logger = Logger::new(rec, Options::default());
    logger.log_layout()?;
    logger.add_specs(specs);
    let dt = 0.01;
    let mut each = Vec::with_capacity(frames);
    let began = Instant::now();
    for k in 0..frames {
        let t = world.time();
        for (id, m) in &models {
            world.command(id, &m.demo(t), t)?;
        }
        world.step_many(dt, 10);
        let frame = Frame {
            server: "s0".into(),
            step: world.steps(),
            time: world.time(),
            robots: world.states(),
            odometry: Vec::new(),
            scans: Vec::new(),
        };
        let t0 = Instant::now();
        logger.log_frame(&frame)?;
        each.push(t0.elapsed().as_secs_f64());
        if k == 0 {
            each.clear(); // the first frame declares every entity
        }
    }
    let t0 = Instant::now();
    logger.recording().flush_blocking()?;
    let flush = t0.elapsed().as_secs_f64();
    drop(logger);
    let bytes = std::fs::metadata(&path)?.len() as f64;
    let _ = std::fs::remove_file(&path);
    let sim_seconds = world.time();
    let logging: f64 = each.iter().sum::<f64>() + flush;
    println!(
        "{n} robots, {frames} frames at 10 Hz of sim time ({sim_seconds:.1} s), {:.1} s wall in all",
        began.elapsed().as_secs_f64()
    );
    let mut rec = Record::new();
    let per_frame = stats(each.iter().map(|s| 1.0 / s).collect());
    rec.figure(
        "logger, 10k robots: frames logged per second (log_frame alone)",
        Some("≥ 10"),
        per_frame,
        "frames/s",
        Some(per_frame.0 >= 10.0),
    );
    let rate = (frames - 1) as f64 / logging;
    rec.single(
        "the same, with the file's flush: frames per second of logger time",
        Some("≥ 10"),
        rate,
        "frames/s",
        Some(rate >= 10.0),
    );
    rec.single(
        "the same: .rrd bytes per robot per second of sim time (10 frames/s)",
        None,
        bytes / (n as f64 * sim_seconds),
        "B/robot·s",
        None,
    );
    rec.single("the same: .rrd size", None, bytes / 1e6, "MB", None);
    rec.write("logger");
    Ok(())
}
