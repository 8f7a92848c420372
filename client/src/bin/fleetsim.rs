//! `fleetsim`: see [`fleetsim_client::cli`].

fn main() -> anyhow::Result<()> {
    fleetsim_client::cli::main()
}
