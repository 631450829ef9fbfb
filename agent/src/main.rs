//! The `agent` binary: one robot, one process. The harness starts it; `agent::cli` is its
//! command line and exit codes, `agent::process` the robot.

fn main() -> std::process::ExitCode {
    agent::cli::main()
}
