//! `host-sim`: the plant simulator, design tools and loop runners. See `host-sim --help`.

fn main() -> std::process::ExitCode {
    fip_host_sim::cli::main()
}
