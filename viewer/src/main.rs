//! `fleetsim-rerun`: see [`fleetsim_rerun::app`].

fn main() -> anyhow::Result<()> {
    fleetsim_rerun::app::main()
}
