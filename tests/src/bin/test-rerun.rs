//! `fleetsim-rerun`, built inside this package so integration tests can run it.

fn main() -> anyhow::Result<()> {
    fleetsim_rerun::app::main()
}
