//! `fleetsim-test-flood ENDPOINT SECONDS PAYLOAD KEY...`: put PAYLOAD on every KEY in
//! turn, as fast as Zenoh takes them (congestion control DROP), for SECONDS; print how
//! many puts were made. A hostile client in a process of its own, so that its flood
//! does not share a Zenoh runtime with the tests that watch the server.

use anyhow::Context;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [endpoint, seconds, payload, keys @ ..] = args.as_slice() else {
        anyhow::bail!("usage: fleetsim-test-flood ENDPOINT SECONDS PAYLOAD KEY...");
    };
    let seconds: f64 = seconds.parse().context("SECONDS")?;
    let settings = fleetsim_zenoh_args::ZenohSettings {
        connect: vec![endpoint.clone()],
        ..fleetsim_zenoh_args::ZenohSettings::default()
    };
    let rt = tokio::runtime::Runtime::new()?;
    rt.block_on(async {
        let session = zenoh::open(settings.to_config()?)
            .await
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let began = std::time::Instant::now();
        let mut sent = 0u64;
        while began.elapsed().as_secs_f64() < seconds {
            for k in keys {
                session
                    .put(k, payload.as_bytes().to_vec())
                    .congestion_control(zenoh::qos::CongestionControl::Drop)
                    .await
                    .map_err(|e| anyhow::anyhow!("{e}"))?;
                sent += 1;
            }
        }
        println!("{sent}");
        session.close().await.map_err(|e| anyhow::anyhow!("{e}"))?;
        Ok(())
    })
}
