//! The fuzz harness at scale: 10⁶ generated hostile inputs (`--inputs N` for another
//! count) through the codec and a world in this process, and 10⁶ more against a real
//! server process (puts on command keys, a tenth as queries to every verb). Prints the
//! inputs, errors by code, crashes (must be 0), the server's RSS before and after and
//! the steps per second it kept during the run (must stay ≥ 90 % of its rate); writes
//! `target/bench/fuzz.json`.
//!
//! `cargo bench -p fleetsim-server --bench fuzz [-- --inputs N]`

mod common;

use common::fuzz;
use common::record::Record;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: u64 = args
        .iter()
        .position(|a| a == "--inputs")
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(1_000_000);
    let mut rec = Record::new();

    let t = std::time::Instant::now();
    let local = fuzz::codec_and_world(n, 1);
    let took = t.elapsed().as_secs_f64();
    println!(
        "\ncodec + world: {} inputs in {took:.1} s, {} crashes, {} non-finite states",
        local.inputs, local.crashes, local.non_finite
    );
    for (code, k) in &local.by_code {
        println!(
            "  {:<14} {k}",
            code.map_or("accepted".to_string(), |c| c.to_string())
        );
    }
    rec.single(
        "fuzz: codec + world inputs",
        None,
        local.inputs as f64,
        "inputs",
        None,
    );
    rec.single(
        "fuzz: codec + world crashes and non-finite states",
        Some("0"),
        (local.crashes + local.non_finite) as f64,
        "count",
        Some(local.crashes + local.non_finite == 0),
    );

    let (mut child, port) =
        fuzz::start_server(env!("CARGO_BIN_EXE_fleetsim-server"), "fuzz", 100.0);
    let rt = tokio::runtime::Runtime::new().expect("a runtime");
    let r = rt.block_on(fuzz::against_server(&mut child, "fuzz", port, n, 2));
    let _ = child.kill();
    let _ = child.wait();
    println!(
        "\nserver: {} inputs ({} puts, {} queries) in {:.1} s; crashed: {}; RSS {} → {} KiB; {:.1} steps/s of {} Hz",
        r.inputs, r.puts, r.queries, r.wall_s, r.crashed, r.rss_before_kib, r.rss_after_kib,
        r.steps_per_s, r.step_hz
    );
    if let Some(s) = &r.stats {
        println!("  errors by code (the server's count):");
        for (code, k) in &s.errors {
            println!("    {:<14} {k}", code.to_string());
        }
        println!("  inbound: {:?}", s.inbound);
    }
    rec.single(
        "fuzz: inputs against a server process",
        None,
        r.inputs as f64,
        "inputs",
        None,
    );
    rec.single(
        "fuzz: server crashes",
        Some("0"),
        f64::from(u8::from(r.crashed)),
        "count",
        Some(!r.crashed),
    );
    let share = r.steps_per_s / r.step_hz;
    rec.single(
        "fuzz: steps/s kept during the run, share of the rate",
        Some("≥ 0.9"),
        share,
        "ratio",
        Some(share >= 0.9),
    );
    rec.single(
        "fuzz: server RSS before",
        None,
        r.rss_before_kib as f64 / 1024.0,
        "MiB",
        None,
    );
    rec.single(
        "fuzz: server RSS after",
        None,
        r.rss_after_kib as f64 / 1024.0,
        "MiB",
        None,
    );
    if let Some(s) = &r.stats {
        rec.single(
            "fuzz: errors the server counted",
            None,
            s.errors_total as f64,
            "count",
            None,
        );
    }
    rec.write("fuzz");
}
