//! `cargo bench -p harness`: the default Case I Ring run (N=500, t=450) in-process,
//! single-threaded, timed over a few runs. Target: under 1 s per run on a 2-core machine.

fn main() {
    let resolved = match scenario::resolve(None, &scenario::Overrides::default()) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("bench: {e}");
            std::process::exit(1);
        }
    };
    match harness::bench::time_runs(&resolved, 5) {
        Ok(t) => print!("{}", harness::bench::report(&resolved, &t)),
        Err(e) => {
            eprintln!("bench: {:#}", anyhow::Error::from(e));
            std::process::exit(1);
        }
    }
}
