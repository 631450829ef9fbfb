//! The robot program of a swarm that runs `station-keeping`: the agent runtime with the
//! policy registered.

fn main() -> std::process::ExitCode {
    agent::cli::main_with(station_keeping::registry())
}
