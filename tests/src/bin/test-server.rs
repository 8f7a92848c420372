//! `fleetsim-server`, built inside this package so integration tests can run it.

fn main() -> anyhow::Result<()> {
    fleetsim_server::cli::main()
}
