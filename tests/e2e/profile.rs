//! `harness profile`: a short profile writes well-formed JSON and CSV with every hop present
//! and plausible, beside the bare limit. Timings themselves are not asserted.

use std::time::Duration;

use gyreswarm_tests::{Sandbox, code, stderr, stdout};

const HOPS: [&str; 7] = ["bid", "command", "compute", "integrate", "round", "sample", "tick"];

#[test]
fn a_short_profile_writes_every_hop_to_json_and_csv_beside_the_bare_limit() {
    let sb = Sandbox::new();
    let out = sb.run(
        sb.harness().args(["profile", "--robots", "20", "--ticks", "120", "--out", "p", "--format", "json"]),
        Duration::from_secs(240),
    );
    assert_eq!(code(&out.status), Some(0), "stderr: {}", stderr(&out));
    // --format json prints what profile.json holds.
    let printed: serde_json::Value = serde_json::from_str(&stdout(&out)).expect("JSON on stdout");
    let profile = sb.json("p/profile.json");
    assert_eq!(printed, profile);
    assert!(profile["machine"]["cores"].as_u64().is_some_and(|c| c >= 1));
    let row = &profile["rows"][0];
    assert_eq!(row["robots"], 20);
    for hop in HOPS {
        let h = &row["hops"][hop];
        let f = |k: &str| h[k].as_f64().unwrap_or_else(|| panic!("{hop}.{k} missing: {h}"));
        assert!(h["count"].as_u64().is_some_and(|c| c > 0), "{hop}: {h}");
        assert!(0.0 < f("p50_us") && f("p50_us") <= f("p99_us") && f("p99_us") <= f("max_us"), "{hop}: {h}");
    }
    assert!(row["bare"]["count"].as_u64() == Some(120), "the bare limit answers every tick: {}", row["bare"]);
    assert!(row["ratio_p50"].as_f64().is_some_and(|r| r > 0.0));
    // The CSV: the machine in its header, one row per hop plus the bare limit.
    let csv = sb.read("p/profile.csv");
    assert!(csv.lines().any(|l| l.starts_with("# kernel: ")));
    let rows: Vec<&str> = csv.lines().filter(|l| !l.starts_with('#')).collect();
    assert_eq!(rows[0], "robots,hop,count,mean_us,p50_us,p90_us,p99_us,p999_us,max_us,ticks_per_s,ratio_p50");
    assert_eq!(rows.len(), 1 + HOPS.len() + 1);
    assert!(rows.iter().skip(1).all(|r| r.split(',').count() == 11));
    // Each size's run directory is an ordinary profiled run.
    assert_eq!(sb.json("p/n20/latency.json")["robots_reporting"], 20);
}

#[test]
fn bad_sizes_are_refused() {
    let sb = Sandbox::new();
    let out = sb.run(sb.harness().args(["profile", "--robots", "0,x"]), Duration::from_secs(60));
    assert_eq!(code(&out.status), Some(1));
    assert!(stderr(&out).contains("--robots `0,x`"), "{}", stderr(&out));
}
