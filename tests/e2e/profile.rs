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
        // The percentile curve rises to the max.
        let curve: Vec<(f64, f64)> = serde_json::from_value(h["curve"].clone()).unwrap_or_else(|e| panic!("{hop}.curve: {e}: {h}"));
        assert!(curve.len() > 5 && curve.windows(2).all(|w| w[0].0 < w[1].0 && w[0].1 <= w[1].1), "{hop}: {curve:?}");
        assert_eq!(curve.last().map(|c| c.1), Some(f("max_us")), "{hop}");
    }
    // What the processes cost: every robot and the world read themselves.
    let res = &row["resources"];
    assert_eq!(res["agents"], 20, "{res}");
    for k in ["agents_cpu_s", "cpu_per_tick_ms"] {
        assert!(res[k].as_f64().is_some_and(|v| v > 0.0), "{k}: {res}");
    }
    for k in ["agent_peak_rss_kib_p50", "agent_fds_p50", "agent_maps_p50"] {
        assert!(res[k].as_u64().is_some_and(|v| v > 0) && res[k].as_u64() <= res[k.replace("p50", "max").as_str()].as_u64(), "{k}: {res}");
    }
    for k in ["peak_rss_kib", "fds", "maps"] {
        assert!(res["world"][k].as_u64().is_some_and(|v| v > 0), "world {k}: {res}");
    }
    assert!(row["misses"].as_u64().is_some(), "{row}");
    assert!(row["bare"]["count"].as_u64() == Some(120), "the bare limit answers every tick: {}", row["bare"]);
    assert!(row["ratio_p50"].as_f64().is_some_and(|r| r > 0.0));
    // The CSV: the machine in its header, one row per hop plus the bare limit.
    let csv = sb.read("p/profile.csv");
    assert!(csv.lines().any(|l| l.starts_with("# kernel: ")));
    let rows: Vec<&str> = csv.lines().filter(|l| !l.starts_with('#')).collect();
    assert_eq!(rows[0], "robots,hop,count,mean_us,p50_us,p90_us,p99_us,p999_us,max_us,ticks_per_s,ratio_p50,misses,cpu_per_tick_ms");
    assert_eq!(rows.len(), 1 + HOPS.len() + 1);
    assert!(rows.iter().skip(1).all(|r| r.split(',').count() == 13));
    // Each size's run directory is an ordinary profiled run, with its per-tick timeline.
    assert_eq!(sb.json("p/n20/latency.json")["robots_reporting"], 20);
    let timeline = sb.read("p/n20/timeline.csv");
    let mut lines = timeline.lines();
    assert_eq!(lines.next(), Some("tick,t,answer_us,barrier_us,collect_us,integrate_us,tick_us,awaited,misses,auction"));
    let ticks: Vec<Vec<u64>> =
        lines.map(|l| l.split(',').enumerate().filter(|(i, _)| *i != 1).map(|(_, v)| v.parse().expect("a count")).collect()).collect();
    assert_eq!(ticks.len(), 120, "a row per tick");
    assert!(ticks.iter().enumerate().all(|(k, r)| r[0] == k as u64 && r[6] == 20), "every tick awaits all 20");
    // The phases fit in the exchange (integration comes after it).
    assert!(ticks.iter().all(|r| r[1] + r[2] + r[3] <= r[5] + 3), "phases within the tick");
    assert!(ticks.iter().any(|r| r[8] == 1) && ticks.iter().any(|r| r[8] == 0), "auction ticks are marked");
    // Every process's own reading: the world, then each robot.
    let resources = sb.read("p/n20/resources.csv");
    let rows: Vec<Vec<&str>> = resources.lines().skip(1).map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 21, "{resources}");
    assert_eq!(rows[0][0], "world");
    assert!(rows[1..].iter().enumerate().all(|(i, r)| r[0] == "agent" && r[1] == i.to_string()), "{resources}");
    assert!(rows.iter().all(|r| r[5].parse::<u64>().is_ok_and(|kib| kib > 1000)), "every peak RSS: {resources}");
    // The charts: percentile curves per hop, tick against N, the timeline.
    for chart in ["latency", "scaling", "timeline-n20"] {
        for ext in ["png", "svg"] {
            let path = sb.path().join(format!("p/plots/{chart}.{ext}"));
            assert!(std::fs::metadata(&path).is_ok_and(|m| m.len() > 1000), "{} drawn", path.display());
        }
    }
}

#[test]
fn bad_sizes_are_refused() {
    let sb = Sandbox::new();
    let out = sb.run(sb.harness().args(["profile", "--robots", "0,x"]), Duration::from_secs(60));
    assert_eq!(code(&out.status), Some(1));
    assert!(stderr(&out).contains("--robots `0,x`"), "{}", stderr(&out));
}
