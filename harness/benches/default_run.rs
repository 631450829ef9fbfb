//! `cargo bench -p harness`: the default Case I Ring run (N=500, t=450) in-process on every
//! core, timed over a few runs, beside the arithmetic limit on the same cores (every
//! robot-substep's eq. (2) and noise, nothing else) and the velocity code's cost per call.
//! Target: the run within 1.5x of the limit.

fn main() {
    let resolved = match scenario::resolve(None, &scenario::Overrides::default()) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("bench: {e}");
            std::process::exit(1);
        }
    };
    let threads = harness::inproc::all_cores();
    let measured = harness::bench::measure(&resolved, 5, threads).and_then(|m| {
        let velocity = harness::bench::velocity_ns(&resolved, 3)?;
        Ok(harness::bench::report_with_limit(&resolved, &m, velocity, threads))
    });
    match measured {
        Ok(report) => print!("{report}"),
        Err(e) => {
            eprintln!("bench: {:#}", anyhow::Error::from(e));
            std::process::exit(1);
        }
    }
}
