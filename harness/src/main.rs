//! `harness`: launch a swarm, inspect scenarios, benchmark. See `harness --help`.

fn main() -> std::process::ExitCode {
    harness::main()
}
