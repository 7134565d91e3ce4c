//! `swarm`: see `swarm --help`.
fn main() -> std::process::ExitCode {
    swarm_supervisor::cli::main()
}
