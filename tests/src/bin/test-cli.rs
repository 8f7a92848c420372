//! The `fleetsim` CLI, built inside this package so integration tests can signal it.

fn main() -> anyhow::Result<()> {
    fleetsim_client::cli::main()
}
