//! Golden outputs: runs made before a change meant to keep behaviour must come out byte for
//! byte the same from this build. Each run's `population.csv`, `snapshots.csv` and
//! `positions_final.csv` are compared as bytes, its `summary.json` as text once the
//! wall-clock figures (`WALL_CLOCK`) are blanked. Made with `MADE_WITH`; a change meant to
//! change results remakes them (`GYRESWARM_BLESS=1 cargo test -p gyreswarm-tests --test e2e
//! golden` writes this build's outputs over them) and says so in its commit.
//!
//! The flow's sines and cosines are the project's own (`world::trig`), the same bits on every
//! x86-64 machine; the noise's normal draws (a ziggurat) still call libm's `exp` and `log` in
//! their rare wedge and tail cases, so a machine whose libm rounds those differently could show a tiny first
//! difference in a position or an RMSE, and the failure says so.

use std::path::{Path, PathBuf};
use std::time::Duration;

use gyreswarm_tests::{Namespace, Sandbox, code, stderr};

const DEADLINE: Duration = Duration::from_secs(240);

/// The build that made the goldens, named in failures.
const MADE_WITH: &str = "main after b1881d8 (issue 14: the flow's own sin and cos), on x86-64 with Debian glibc 2.36; summary.json made again at issue 16 for its new `agents` field alone";

/// Fields of `summary.json` measured on the wall clock, which no two runs share: blanked
/// before the comparison, wherever they stand (`wall_s` at the top, `detected_ms` in `lost`,
/// `detection_ms` in `faults`).
const WALL_CLOCK: &[&str] = &["wall_s", "detected_ms", "detection_ms"];

/// The files compared, and whether they are compared as bytes (else as JSON with the
/// wall-clock fields blanked).
const FILES: &[(&str, bool)] = &[("population.csv", true), ("snapshots.csv", true), ("positions_final.csv", true), ("summary.json", false)];

/// Two message and process faults played in both modes.
const FAULTS: &[&str] = &["--fault", "kill:at=20:fraction=0.2", "--fault", "drop-bids:at=10:fraction=0.3:p=0.5"];

/// One golden run: its directory under `tests/data/golden/`, whether it runs in-process, and
/// the arguments of `harness run` (besides `--out`, `--quiet`, `--no-plot`, `--namespace`).
struct Golden {
    name: &'static str,
    in_process: bool,
    args: &'static [&'static str],
}

const RUNS: &[Golden] = &[
    Golden { name: "ip-ring", in_process: true, args: &["ring", "--robots", "200", "--set", "t_end=100", "--seed", "3"] },
    Golden { name: "ip-block", in_process: true, args: &["block", "--robots", "200", "--set", "t_end=100"] },
    Golden {
        name: "ip-lshape-periodic",
        in_process: true,
        args: &["l-shape", "--robots", "200", "--set", "t_end=100", "--set", "flow.eps=5", "--set", "flow.omega=0.39269908169872414"],
    },
    Golden { name: "ip-baseline", in_process: true, args: &["baseline", "--robots", "200", "--set", "t_end=100"] },
    Golden { name: "ip-tank", in_process: true, args: &["tank", "--robots", "200", "--set", "t_end=20", "--set", "desired=[0,200]"] },
    Golden { name: "ip-faults", in_process: true, args: &["ring", "--robots", "60", "--set", "t_end=60"] },
    Golden { name: "mp-ring", in_process: false, args: &["ring", "--robots", "60", "--set", "t_end=40"] },
    Golden { name: "mp-faults", in_process: false, args: &["ring", "--robots", "60", "--set", "t_end=60"] },
];

fn golden_dir(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("data/golden").join(name)
}

/// `summary.json` as pretty text with every wall-clock figure replaced by `null` (arrays keep
/// their length, so a changed count of robots still shows).
fn without_wall_clock(text: &str) -> String {
    fn blank(v: &mut serde_json::Value) {
        match v {
            serde_json::Value::Object(map) => {
                for (key, value) in map.iter_mut() {
                    if WALL_CLOCK.contains(&key.as_str()) {
                        match value {
                            serde_json::Value::Array(items) => items.iter_mut().for_each(|x| *x = serde_json::Value::Null),
                            other => *other = serde_json::Value::Null,
                        }
                    } else {
                        blank(value);
                    }
                }
            }
            serde_json::Value::Array(items) => items.iter_mut().for_each(blank),
            _ => {}
        }
    }
    let mut v: serde_json::Value = serde_json::from_str(text).expect("summary.json is JSON");
    blank(&mut v);
    serde_json::to_string_pretty(&v).expect("JSON")
}

/// The first line where `got` and `want` differ, for the failure message.
fn first_difference(got: &str, want: &str) -> String {
    let (mut g, mut w) = (got.lines(), want.lines());
    for line in 1.. {
        match (g.next(), w.next()) {
            (Some(a), Some(b)) if a == b => {}
            (None, None) => return "no line differs (line endings?)".to_string(),
            (a, b) => return format!("line {line}: got {a:?}, golden {b:?}"),
        }
    }
    unreachable!()
}

fn check(golden: &Golden) {
    let sb = Sandbox::new();
    let ns = Namespace::new();
    let mut args = vec!["run"];
    args.extend_from_slice(golden.args);
    if golden.name.ends_with("faults") {
        args.extend_from_slice(FAULTS);
    }
    args.extend_from_slice(&["--out", "r", "--quiet", "--no-plot"]);
    if golden.in_process {
        args.push("--in-process");
    } else {
        args.extend_from_slice(&["--namespace", ns.id()]);
    }
    let out = sb.run(sb.harness().args(&args), DEADLINE);
    assert_eq!(code(&out.status), Some(0), "{}: stderr: {}", golden.name, stderr(&out));
    if std::env::var_os("GYRESWARM_BLESS").is_some() {
        let dir = golden_dir(golden.name);
        std::fs::create_dir_all(&dir).expect("golden directory");
        for &(file, _) in FILES {
            std::fs::write(dir.join(file), sb.read(Path::new("r").join(file))).expect("write a golden file");
        }
        return;
    }
    let mut wrong = Vec::new();
    for &(file, as_bytes) in FILES {
        let want_path = golden_dir(golden.name).join(file);
        let want = std::fs::read_to_string(&want_path).unwrap_or_else(|e| panic!("cannot read {}: {e}", want_path.display()));
        let got = sb.read(Path::new("r").join(file));
        let (got, want) = if as_bytes { (got, want) } else { (without_wall_clock(&got), without_wall_clock(&want)) };
        if got != want {
            wrong.push(format!("{file}: {}", first_difference(&got, &want)));
        }
    }
    assert!(
        wrong.is_empty(),
        "{} differs from its golden output (tests/data/golden/{}), made with {MADE_WITH}; a change in only the \
         last digits of positions or RMSE can also mean this machine's libm rounds exp or log (the noise's rare \
         wedge and tail cases) differently from the one that made the goldens:\n  {}",
        golden.name,
        golden.name,
        wrong.join("\n  ")
    );
}

fn run(name: &str) {
    check(RUNS.iter().find(|g| g.name == name).expect("a golden run of that name"));
}

#[test]
fn in_process_ring_matches_its_golden_output() {
    run("ip-ring");
}

#[test]
fn in_process_block_matches_its_golden_output() {
    run("ip-block");
}

#[test]
fn in_process_l_shape_in_the_periodic_flow_matches_its_golden_output() {
    run("ip-lshape-periodic");
}

#[test]
fn in_process_baseline_matches_its_golden_output() {
    run("ip-baseline");
}

#[test]
fn in_process_tank_matches_its_golden_output() {
    run("ip-tank");
}

#[test]
fn in_process_run_with_kill_and_drop_bids_faults_matches_its_golden_output() {
    run("ip-faults");
}

#[test]
fn multi_process_ring_matches_its_golden_output() {
    run("mp-ring");
}

#[test]
fn multi_process_run_with_kill_and_drop_bids_faults_matches_its_golden_output() {
    run("mp-faults");
}

#[test]
fn the_blanked_fields_are_only_the_wall_clock_ones() {
    // The comparison must still see every other field: a changed RMSE is a difference.
    let text = std::fs::read_to_string(golden_dir("mp-faults").join("summary.json")).expect("golden summary");
    let mut v: serde_json::Value = serde_json::from_str(&text).expect("JSON");
    v["rmse_final"] = serde_json::json!(v["rmse_final"].as_f64().expect("rmse") + 1e-12);
    assert_ne!(without_wall_clock(&text), without_wall_clock(&v.to_string()));
    v = serde_json::from_str(&text).expect("JSON");
    v["wall_s"] = serde_json::json!(99.0);
    v["lost"][0]["detected_ms"] = serde_json::json!(1.0);
    assert_eq!(without_wall_clock(&text), without_wall_clock(&v.to_string()));
}
