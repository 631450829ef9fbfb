//! A harness that knows `station-keeping`: in-process runs and sweeps of it
//! (`station-keeping-harness run ring --in-process --set 'controller.policy="station-keeping"'`).

fn main() -> std::process::ExitCode {
    harness::main_with(station_keeping::registry())
}
