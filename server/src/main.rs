//! `fleetsim-server`: see [`fleetsim_server::cli`].

fn main() -> anyhow::Result<()> {
    fleetsim_server::cli::main()
}
