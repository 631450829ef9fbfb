//! `harness run --in-process`: outputs, determinism, interruption.

use std::time::Duration;

use gyreswarm_tests::{Sandbox, code, stderr, stdout, wait_until};

const DEADLINE: Duration = Duration::from_secs(120);

fn short_run(sb: &Sandbox, out: &str, seed: &str) -> std::process::Output {
    sb.run(sb.harness().args(["run", "--in-process", "--robots", "60", "--set", "t_end=30", "--seed", seed, "--out", out]), DEADLINE)
}

#[test]
fn a_run_writes_the_resolved_scenario_the_population_record_and_the_summary() {
    let sb = Sandbox::new();
    let out = short_run(&sb, "r", "4");
    assert_eq!(code(&out.status), Some(0), "stderr: {}", stderr(&out));
    assert!(stdout(&out).contains("RMSE final"), "{}", stdout(&out));

    let summary = sb.json("r/summary.json");
    assert_eq!(summary["status"], "completed");
    assert_eq!(summary["seed"], 4);
    assert_eq!(summary["robots"], 60);
    for key in ["rmse_final", "rmse_mean", "effort_mean", "effort_p50", "effort_p90", "wall_s", "t_end"] {
        assert!(summary[key].is_number(), "summary.{key} = {}", summary[key]);
    }
    let pop: u64 = summary["population_final"].as_array().expect("array").iter().map(|v| v.as_u64().expect("count")).sum();
    assert_eq!(pop, 60);
    // Every move is counted once: for each cell, final - initial = moves in - moves out.
    let csv = sb.read("r/population.csv");
    let first: Vec<i64> = csv.lines().nth(1).expect("row at t = 0").split(',').skip(7).map(|v| v.parse().expect("count")).collect();
    let last = summary["population_final"].as_array().expect("array");
    let transitions = summary["transitions"].as_array().expect("array");
    assert!(!transitions.is_empty());
    for (cell, start) in first.iter().enumerate() {
        let flow = |key: &str| -> i64 {
            transitions.iter().filter(|t| t[key].as_u64() == Some(cell as u64)).map(|t| t["count"].as_i64().expect("count")).sum()
        };
        let end = last[cell].as_i64().expect("count");
        assert_eq!(end - start, flow("to") - flow("from"), "cell {cell}");
    }

    let csv = sb.read("r/population.csv");
    let lines: Vec<&str> = csv.lines().collect();
    assert!(lines[0].starts_with("t,tick,rmse,effort_mean,leaving,outside,quarantined,cell_0,"));
    assert_eq!(lines.len(), 1 + 31, "a row per time unit from t = 0 to 30");

    let scenario = sb.read("r/scenario.toml");
    assert!(scenario.contains("seed = 4") && scenario.contains("robots = 60") && scenario.contains("t_end = 30"), "{scenario}");
    // The resolved scenario runs again as a file and gives the same results.
    let again = sb.run(sb.harness().args(["run", "--in-process", "r/scenario.toml", "--out", "r2"]), DEADLINE);
    assert_eq!(code(&again.status), Some(0), "stderr: {}", stderr(&again));
    assert_eq!(sb.read("r/population.csv"), sb.read("r2/population.csv"));

    let positions = sb.read("r/positions_final.csv");
    assert_eq!(positions.lines().count(), 61);
}

#[test]
fn the_same_seed_gives_identical_outputs_and_another_seed_does_not() {
    let sb = Sandbox::new();
    for (dir, seed) in [("a", "11"), ("b", "11"), ("c", "12")] {
        let out = short_run(&sb, dir, seed);
        assert_eq!(code(&out.status), Some(0), "stderr: {}", stderr(&out));
    }
    let without_wall = |dir: &str| {
        let mut s = sb.json(format!("{dir}/summary.json"));
        s.as_object_mut().expect("object").remove("wall_s");
        s
    };
    assert_eq!(without_wall("a"), without_wall("b"));
    assert_eq!(sb.read("a/population.csv"), sb.read("b/population.csv"));
    assert_eq!(sb.read("a/positions_final.csv"), sb.read("b/positions_final.csv"));
    assert_ne!(sb.read("a/positions_final.csv"), sb.read("c/positions_final.csv"));
}

#[test]
fn sigint_stops_the_run_keeps_its_results_and_exits_130() {
    let sb = Sandbox::new();
    // Long enough that the signal lands mid-run.
    let child = sb.spawn(sb.harness().args(["run", "--in-process", "--robots", "2000", "--set", "t_end=2000", "--out", "r"]));
    let csv = sb.path().join("r/population.csv");
    let started = wait_until(DEADLINE, || std::fs::read_to_string(&csv).map(|s| s.lines().count() > 3).unwrap_or(false));
    assert!(started, "the run never wrote its first rows");
    child.signal("INT");
    let out = child.wait_output(DEADLINE);
    assert_eq!(code(&out.status), Some(130), "stderr: {}", stderr(&out));
    assert!(stderr(&out).contains("interrupted"), "{}", stderr(&out));
    let summary = sb.json("r/summary.json");
    assert_eq!(summary["status"], "interrupted");
    let t = summary["t_reached"].as_f64().expect("t_reached");
    assert!(t > 0.0 && t < 2000.0, "t_reached {t}");
    let rows = sb.read("r/population.csv").lines().count();
    assert!(rows >= 4);
    assert_eq!(sb.read("r/positions_final.csv").lines().count(), 2001);
}

#[test]
fn an_occupied_output_directory_is_refused_and_left_alone() {
    let sb = Sandbox::new();
    assert_eq!(code(&short_run(&sb, "r", "1").status), Some(0));
    let before = sb.read("r/summary.json");
    let out = short_run(&sb, "r", "2");
    assert_eq!(code(&out.status), Some(1));
    assert!(stderr(&out).contains("is not empty"), "{}", stderr(&out));
    assert_eq!(sb.read("r/summary.json"), before);
}

#[test]
fn show_prints_the_fully_resolved_scenario() {
    let sb = Sandbox::new();
    let out = sb.run(sb.harness().args(["show", "block", "--set", "controller.c=1.5"]), DEADLINE);
    assert_eq!(code(&out.status), Some(0), "stderr: {}", stderr(&out));
    let text = stdout(&out);
    for needle in ["name = \"block\"", "desired = \"block\"", "c = 1.5", "dt_s = 0.02", "scheme = \"velocity\"", "I = 35.0"] {
        assert!(text.contains(needle), "missing `{needle}` in:\n{text}");
    }
}

/// Every column of the matrix `a` (rows of numbers) sums to zero: robots are conserved.
fn assert_columns_sum_to_zero(a: &serde_json::Value, cells: usize) {
    let matrix = a.as_array().expect("A");
    assert_eq!(matrix.len(), cells);
    for j in 0..cells {
        let column: f64 = matrix.iter().map(|row| row[j].as_f64().expect("number")).sum();
        assert!(column.abs() < 1e-9, "column {j} of A sums to {column}");
    }
}

#[test]
fn analyse_fits_the_macroscopic_models_to_a_run_and_writes_their_json() {
    let sb = Sandbox::new();
    let run =
        sb.run(sb.harness().args(["run", "passive", "--in-process", "--robots", "200", "--set", "t_end=100", "--out", "p"]), DEADLINE);
    assert_eq!(code(&run.status), Some(0), "stderr: {}", stderr(&run));
    let out = sb.run(sb.harness().args(["analyse", "p"]), DEADLINE);
    assert_eq!(code(&out.status), Some(0), "stderr: {}", stderr(&out));
    assert!(stdout(&out).contains("constant-rate") && stdout(&out).contains("without auctions"), "{}", stdout(&out));
    let a = sb.json("p/analysis.json");
    let constant = &a["constant_rate"];
    assert_columns_sum_to_zero(&constant["a"], 16);
    for r in constant["rates"].as_array().expect("rates") {
        let (lo, rate, hi) = (r["lower"].as_f64().expect("lower"), r["rate"].as_f64().expect("rate"), r["upper"].as_f64().expect("upper"));
        assert!(lo <= rate && rate <= hi, "{r}");
    }
    let steady: f64 = constant["steady_state"].as_array().expect("steady state").iter().map(|v| v.as_f64().expect("n")).sum();
    assert!((steady - 200.0).abs() < 1e-6, "the steady state keeps the 200 robots: {steady}");
    assert!(constant["curve_rmse"].as_f64().expect("rmse").is_finite());
    assert_eq!(constant["predicted"].as_array().map(Vec::len), a["times"].as_array().map(Vec::len));
    assert!(a["switched"].is_null(), "a passive run has no regimes: {}", a["switched"]);

    // A controlled run also gets the switched model, reported beside the constant-rate one.
    let ring = sb.run(sb.harness().args(["run", "--in-process", "--robots", "100", "--set", "t_end=60", "--out", "r"]), DEADLINE);
    assert_eq!(code(&ring.status), Some(0), "stderr: {}", stderr(&ring));
    let out = sb.run(sb.harness().args(["analyse", "r"]), DEADLINE);
    assert_eq!(code(&out.status), Some(0), "stderr: {}", stderr(&out));
    assert!(stdout(&out).contains("constant-rate") && stdout(&out).contains("switched"), "{}", stdout(&out));
    let a = sb.json("r/analysis.json");
    let switched = &a["switched"];
    for regime in ["surplus", "no_surplus"] {
        assert_columns_sum_to_zero(&switched[regime]["a"], 16);
    }
    assert!(switched["curve_rmse"].as_f64().expect("switched curve RMSE").is_finite(), "{switched}");
    assert!(a["constant_rate"]["curve_rmse"].as_f64().expect("constant curve RMSE").is_finite());
    assert_eq!(switched["predicted"].as_array().map(Vec::len), Some(61));
    let steady: f64 = switched["steady_state"].as_array().expect("steady state").iter().map(|v| v.as_f64().expect("n")).sum();
    assert!((steady - 100.0).abs() < 1e-6, "the switched steady state keeps the 100 robots: {steady}");
    // And its plot: one chart per cell, as PNG and SVG.
    let png = std::fs::read(sb.path().join("r/plots/analysis.png")).expect("analysis.png");
    assert!(png.starts_with(b"\x89PNG") && png.len() > 5_000, "analysis.png is not drawn");
    let svg = sb.read("r/plots/analysis.svg");
    assert!(svg.contains("cell 15") && svg.contains("switched model"), "analysis.svg lacks its panels or legend");

    // Not a run directory: a clear error, no panic.
    let bad = sb.run(sb.harness().args(["analyse", "nowhere"]), DEADLINE);
    assert_eq!(code(&bad.status), Some(1));
    assert!(stderr(&bad).contains("is `nowhere` a run directory?"), "{}", stderr(&bad));
}
