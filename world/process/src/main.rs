//! The `world` binary: the world process of a multi-process swarm. The harness starts it;
//! `world_process::cli` is its command line and exit codes, `world_process::driver` the run.

fn main() -> std::process::ExitCode {
    world_process::cli::main()
}
