//! `harness run` as a real multi-process swarm: equivalence with the in-process run, and a
//! clean end (no process, no shared-memory file of the run left) however the run ends.
//! Every test names its run's namespace, so its guard cleans up even when the test fails.

use std::process::Output;
use std::time::Duration;

use gyreswarm_tests::{Namespace, Sandbox, Spawned, code, pids_of, stderr, wait_until};

const DEADLINE: Duration = Duration::from_secs(240);
/// How long a wait for processes to end may block before the test fails. A watchdog, not a
/// claim about speed.
const WATCHDOG: Duration = Duration::from_secs(30);

fn run(sb: &Sandbox, ns: Option<&Namespace>, args: &[&str]) -> Output {
    let mut cmd = sb.harness();
    cmd.arg("run").args(args);
    if let Some(ns) = ns {
        cmd.args(["--namespace", ns.id()]);
    }
    sb.run(&mut cmd, DEADLINE)
}

/// No process of the run is alive and none of its files is in /dev/shm.
fn assert_clean(sb: &Sandbox, ns: &Namespace, out: &str) {
    let processes = sb.json(format!("{out}/processes.json"));
    let pids = pids_of(&processes);
    assert!(!pids.is_empty(), "processes.json lists the run's processes");
    assert!(wait_until(WATCHDOG, || ns.alive(&pids).is_empty()), "left running: {:?}", ns.alive(&pids));
    assert!(ns.files().is_empty(), "left in /dev/shm: {:?}", ns.files());
}

/// Lines of a run's `population.csv` so far (0 if it does not exist yet).
fn rows(sb: &Sandbox, dir: &str) -> usize {
    std::fs::read_to_string(sb.path().join(dir).join("population.csv")).map_or(0, |t| t.lines().count())
}

fn without_wall(sb: &Sandbox, dir: &str) -> serde_json::Value {
    let mut s = sb.json(format!("{dir}/summary.json"));
    s.as_object_mut().expect("object").remove("wall_s");
    s
}

/// Run `args` both ways and check the files are identical.
fn assert_equivalent(robots: &str, t_end: &str, min_moves: u64) {
    assert_equivalent_with(robots, t_end, &[], min_moves);
}

fn assert_equivalent_with(robots: &str, t_end: &str, extra: &[&str], min_moves: u64) {
    let sb = Sandbox::new();
    let ns = Namespace::new();
    let common = [&["--robots", robots, "--set", t_end, "--seed", "7", "--quiet"][..], extra].concat();
    let multi = run(&sb, Some(&ns), &[&common[..], &["--out", "multi", "--profile"]].concat());
    assert_eq!(code(&multi.status), Some(0), "stderr: {}", stderr(&multi));
    let single = run(&sb, None, &[&common[..], &["--out", "single", "--in-process"]].concat());
    assert_eq!(code(&single.status), Some(0), "stderr: {}", stderr(&single));

    for file in ["population.csv", "positions_final.csv", "snapshots.csv", "scenario.toml"] {
        assert!(sb.read(format!("multi/{file}")) == sb.read(format!("single/{file}")), "{file} differs between the modes");
    }
    assert_eq!(without_wall(&sb, "multi"), without_wall(&sb, "single"));
    // The run must have exercised the auction: robots changed cells many times.
    let summary = sb.json("multi/summary.json");
    let moves: u64 = summary["transitions"].as_array().expect("array").iter().map(|t| t["count"].as_u64().expect("count")).sum();
    assert!(moves >= min_moves, "only {moves} cell changes");

    // The world's latency histograms: every hop recorded, every figure positive and ordered.
    let latency = sb.json("multi/latency.json");
    let ticks = summary["ticks"].as_u64().expect("ticks");
    let n = robots.parse::<u64>().expect("N");
    assert_eq!(latency["robots_reporting"].as_u64(), Some(n), "every robot left its hops");
    for (hop, count) in [("tick", ticks), ("integrate", ticks), ("command", ticks * n), ("sample", ticks * n), ("compute", ticks * n)] {
        let h = &latency["hops"][hop];
        assert_eq!(h["count"].as_u64(), Some(count), "{hop}: {h}");
        let f = |k: &str| h[k].as_f64().expect("figure");
        assert!(0.0 < f("p50_us") && f("p50_us") <= f("p99_us") && f("p99_us") <= f("max_us"), "{hop}: {h}");
    }
    for hop in ["bid", "round"] {
        let h = &latency["hops"][hop];
        assert!(h["count"].as_u64().is_some(), "{hop} missing: {latency}");
    }
    let processes = sb.json("multi/processes.json");
    assert_eq!(processes["ended"], "completed");
    assert_eq!(processes["misses"], 0);
    let list = processes["processes"].as_array().expect("array");
    assert_eq!(list.len(), robots.parse::<usize>().expect("N") + 1);
    for p in list {
        assert_eq!(p["exit"]["code"], 0, "{p}");
    }
    assert_clean(&sb, &ns, "multi");
}

#[test]
fn multi_process_and_in_process_give_identical_results_at_40_robots() {
    // 60 time units: six auctions, dozens of cell changes.
    assert_equivalent("40", "t_end=60", 30);
}

#[test]
fn multi_process_and_in_process_give_identical_results_at_200_robots() {
    // Three auctions (t = 0, 10, 20).
    assert_equivalent("200", "t_end=21", 30);
}

#[test]
fn a_swarm_that_starts_in_one_cell_gives_identical_results_too() {
    // The paper's Case III concentration: every robot in one cell's auction, one auctioneer
    // for all of them.
    assert_equivalent_with("150", "t_end=21", &["--set", "initial={cells=[5]}"], 100);
}

#[test]
fn the_tank_on_gridded_data_gives_identical_results_too() {
    // Case III's set-up on a small synthetic tank record: the gridded flow, bilinear and
    // looped in time, read by the world process and by the in-process run alike.
    let extra = ["tank", "--set", "desired=[0,60]", "--set", "flow.data.tank.nodes=13", "--set", "flow.data.tank.duration_s=6"];
    assert_equivalent_with("60", "t_end=21", &extra, 3);
}

#[test]
fn the_baseline_gives_identical_results_in_both_modes() {
    // Its plan is made from the initial state in the harness for the robots and in-process
    // for the reference: both must agree, and so must the runs.
    assert_equivalent_with("40", "t_end=30", &["--set", "controller.policy=\"baseline\""], 10);
}

#[test]
fn sigint_ends_every_process_keeps_the_results_and_removes_the_shared_memory() {
    let sb = Sandbox::new();
    let ns = Namespace::new();
    let harness = sb.spawn(sb.harness().args(["run", "--robots", "30", "--set", "t_end=100000", "--out", "r", "--namespace", ns.id()]));
    let started = wait_until(DEADLINE, || sb.path().join("r/population.csv").exists() && sb.read("r/population.csv").lines().count() > 5);
    assert!(started, "the run never got going");
    harness.signal("INT");
    let out = harness.wait_output(Duration::from_secs(60));
    assert_eq!(code(&out.status), Some(130), "stderr: {}", stderr(&out));
    assert_eq!(sb.json("r/summary.json")["status"], "interrupted");
    assert_eq!(sb.json("r/processes.json")["ended"], "interrupted by a signal");
    assert_clean(&sb, &ns, "r");
}

/// Start a run of `robots` into `r/` and return once it is under way: every process started
/// (the pids file lists the world, then the robots) and rows after t = 0 written. Robots the
/// tests stop by hand are never taken for hung (`--hung-after 0`): what becomes of a hung
/// robot is `python.rs`'s to test.
fn start_run(sb: &Sandbox, ns: &Namespace, robots: u32, t_end: &str, deadline_ms: &str) -> Spawned {
    let n = robots.to_string();
    let args =
        ["run", "--robots", &n, "--set", t_end, "--out", "r", "--deadline-ms", deadline_ms, "--hung-after", "0", "--namespace", ns.id()];
    let harness = sb.spawn(sb.harness().args(args));
    let under_way = wait_until(DEADLINE, || ns.recorded_pids().len() == robots as usize + 1 && rows(sb, "r") > 3);
    assert!(under_way, "the run never got going");
    harness
}

/// Send `signal` (`-KILL`, `-STOP`, ...) to process `pid`, one the test's run started.
fn signal(pid: u32, signal: &str) {
    assert!(std::process::Command::new("kill").arg(signal).arg(pid.to_string()).status().expect("kill").success());
}

/// The run must end with exit 1, an error containing every one of `needles`, and nothing left.
fn assert_fails_cleanly(sb: &Sandbox, ns: &Namespace, harness: Spawned, needles: &[&str]) {
    let out = harness.wait_output(Duration::from_secs(60));
    assert_eq!(code(&out.status), Some(1), "stderr: {}", stderr(&out));
    for n in needles {
        assert!(stderr(&out).contains(n), "`{n}` missing from stderr: {}", stderr(&out));
    }
    assert_clean(sb, ns, "r");
}

#[test]
fn a_robot_that_dies_is_found_and_the_run_goes_on_without_it() {
    let sb = Sandbox::new();
    let ns = Namespace::new();
    // A 5 s deadline: finding the death must not wait for it (checked below by the world's
    // log, which says when robots miss the command deadline).
    let harness = start_run(&sb, &ns, 12, "t_end=2000", "5000");
    signal(ns.recorded_pids()[5], "-KILL");
    let out = harness.wait_output(DEADLINE);
    assert_eq!(code(&out.status), Some(0), "stderr: {}", stderr(&out));
    let summary = sb.json("r/summary.json");
    assert_eq!(summary["status"], "completed");
    let lost = summary["lost"].as_array().expect("lost");
    assert_eq!(lost.len(), 1, "{lost:?}");
    assert_eq!(lost[0]["robot"], 4);
    // Found, with a finite, non-negative detection time. How fast is a speed, measured by
    // `harness soak` (`detection_ms_max` in soak.json), not asserted here.
    let ms = lost[0]["detected_ms"].as_f64().expect("detected_ms");
    assert!(ms.is_finite() && ms >= 0.0, "detected_ms: {ms}");
    // Its vehicle drifted on: every robot is still counted.
    let counted: u64 = summary["population_final"].as_array().expect("population").iter().map(|n| n.as_u64().expect("n")).sum();
    assert_eq!(counted + summary["outside_final"].as_u64().expect("outside"), 12);
    let processes = sb.json("r/processes.json");
    let killed = processes["processes"].as_array().expect("array").iter().find(|p| p["robot"] == 4).expect("robot 4").clone();
    assert_eq!(killed["exit"]["signal"], 9, "{killed}");
    // Only ticks before it was found count as misses, not every tick after.
    assert!(processes["misses"].as_u64().expect("misses") <= 2, "{processes}");
    assert!(stderr(&out).contains("robot process gone") || stderr(&out).contains("run goes on without it"), "{}", stderr(&out));
    assert!(!stderr(&out).contains("they get u = 0 this tick"), "the world waited out a deadline: {}", stderr(&out));
    assert_clean(&sb, &ns, "r");
}

#[test]
fn a_world_that_dies_ends_the_run_with_an_error_and_nothing_is_left() {
    let sb = Sandbox::new();
    let ns = Namespace::new();
    let harness = start_run(&sb, &ns, 12, "t_end=100000", "5000");
    let pids = ns.recorded_pids();
    signal(pids[0], "-KILL");
    // Every robot ends. (How soon is a speed, not asserted here.)
    let gone = wait_until(WATCHDOG, || ns.alive(&pids[1..]).is_empty());
    assert!(gone, "robots still running {WATCHDOG:?} after the world died: {:?}", ns.alive(&pids[1..]));
    assert_fails_cleanly(&sb, &ns, harness, &["world process", "ended early"]);
    // The results so far are on disk, and the summary says why the run ended.
    let summary = sb.json("r/summary.json");
    assert_eq!(summary["status"], "failed");
    assert!(summary["ended"].as_str().is_some_and(|e| e.contains("world process")), "{}", summary["ended"]);
    assert!(rows(&sb, "r") > 3);
}

#[test]
fn a_stopped_world_is_declared_stuck_and_the_run_fails_naming_it_with_nothing_left() {
    let sb = Sandbox::new();
    let ns = Namespace::new();
    // The default deadline: a connected world that says nothing (not even its heartbeat) is
    // stuck, however long the protocol's waits may be. How soon is a speed, not asserted here.
    let harness = start_run(&sb, &ns, 8, "t_end=100000", "5000");
    let world = ns.recorded_pids()[0];
    signal(world, "-STOP");
    let named = format!("the world process (pid {world})");
    assert_fails_cleanly(&sb, &ns, harness, &[&named, "it is stuck", "every process was ended"]);
    // The results so far are on disk, and the files say why the run ended.
    let summary = sb.json("r/summary.json");
    assert_eq!(summary["status"], "failed");
    assert!(summary["ended"].as_str().is_some_and(|e| e.contains(&named) && e.contains("stuck")), "{}", summary["ended"]);
    let processes = sb.json("r/processes.json");
    assert!(processes["ended"].as_str().is_some_and(|e| e.contains("stuck")), "{processes}");
    for p in processes["processes"].as_array().expect("array") {
        assert!(p["exit"].is_object(), "a process was not reaped: {p}");
    }
}

#[test]
fn a_robot_stalled_past_its_deadlines_rejoins_and_the_run_completes() {
    let sb = Sandbox::new();
    let ns = Namespace::new();
    // 30,000 ticks: a few seconds of run around a stall of 0.3 s.
    let harness = start_run(&sb, &ns, 10, "t_end=3000", "50");
    let robot = ns.recorded_pids()[3];
    signal(robot, "-STOP");
    std::thread::sleep(Duration::from_millis(300));
    signal(robot, "-CONT");
    let out = harness.wait_output(DEADLINE);
    assert_eq!(code(&out.status), Some(0), "stderr: {}", stderr(&out));
    let processes = sb.json("r/processes.json");
    let misses = processes["misses"].as_u64().expect("misses");
    // It missed the ticks of its stall (the world goes on without it: u = 0), not every tick
    // after it: once it answers again it is served again.
    assert!((1..15_000).contains(&misses), "{misses} missed robot-ticks of 30000");
    for p in processes["processes"].as_array().expect("array") {
        assert_eq!(p["exit"]["code"], 0, "{p}; stderr: {}", stderr(&out));
    }
    assert_eq!(sb.json("r/summary.json")["status"], "completed");
    assert_clean(&sb, &ns, "r");
}

#[test]
fn quarantined_robots_keep_in_step_and_end_cleanly() {
    // A flow this strong makes every position non-finite at once: the world quarantines the
    // whole swarm, answers `Idle` from then on, and every robot must still end with 0.
    let sb = Sandbox::new();
    let ns = Namespace::new();
    let out = run(&sb, Some(&ns), &["--robots", "6", "--set", "t_end=21", "--set", "flow.A=1e308", "--out", "r", "--quiet"]);
    assert_eq!(code(&out.status), Some(0), "stderr: {}", stderr(&out));
    let processes = sb.json("r/processes.json");
    assert_eq!(processes["misses"], 0);
    for p in processes["processes"].as_array().expect("array") {
        assert_eq!(p["exit"]["code"], 0, "{p}");
    }
    assert_eq!(sb.json("r/summary.json")["quarantined"].as_array().map(Vec::len), Some(6));
    assert_clean(&sb, &ns, "r");
}

#[test]
fn missing_binaries_are_named_with_the_command_that_builds_them() {
    let sb = Sandbox::new();
    let out = sb.run(sb.harness().args(["run", "--robots", "5", "--out", "r"]).env("GYRESWARM_BIN_DIR", sb.path()), DEADLINE);
    assert_eq!(code(&out.status), Some(1));
    let err = stderr(&out);
    assert!(err.contains("cannot find the `world` binary") && err.contains("cargo build --release --workspace --bins"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn a_swarm_the_open_files_limit_cannot_hold_is_refused_before_anything_starts() {
    let sb = Sandbox::new();
    let harness = gyreswarm_tests::bin("harness");
    let script = format!("ulimit -n 256 && exec '{}' run --robots 2000 --set t_end=1 --out r", harness.display());
    let out = sb.run(std::process::Command::new("sh").arg("-c").arg(script).current_dir(sb.path()), DEADLINE);
    assert_eq!(code(&out.status), Some(1), "stderr: {}", stderr(&out));
    let err = stderr(&out);
    assert!(err.contains("open files") && err.contains("ulimit"), "{err}");
    assert!(!sb.path().join("r").exists(), "nothing was started or written");
}

#[test]
fn robots_leave_on_their_own_when_the_world_dies_even_with_the_harness_frozen() {
    let sb = Sandbox::new();
    let ns = Namespace::new();
    let harness = start_run(&sb, &ns, 12, "t_end=100000", "5000");
    let pids = ns.recorded_pids();
    // The harness cannot end them: only their own check of the world can.
    harness.signal("STOP");
    signal(pids[0], "-KILL");
    // How soon they leave is a speed, not asserted here.
    let gone = wait_until(WATCHDOG, || ns.alive(&pids[1..]).is_empty());
    harness.signal("CONT");
    assert!(gone, "robots still running {WATCHDOG:?} after the world died: {:?}", ns.alive(&pids[1..]));
    let out = harness.wait_output(Duration::from_secs(60));
    assert_eq!(code(&out.status), Some(1), "stderr: {}", stderr(&out));
    assert!(stderr(&out).contains("its process is gone"), "no robot said why it left: {}", stderr(&out));
    assert_clean(&sb, &ns, "r");
}
