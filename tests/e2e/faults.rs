//! Fault injection (`--fault`, `[[fault]]`): killed, stalled and exited robots; the run goes
//! on, every fault is reported with its detection and recovery, and nothing is left behind.

use std::process::Output;
use std::time::Duration;

use gyreswarm_tests::{Namespace, Sandbox, code, pids_of, stderr, wait_until};

const DEADLINE: Duration = Duration::from_secs(240);
/// How long a wait for processes to end may block before the test fails. A watchdog, not a
/// claim about speed.
const WATCHDOG: Duration = Duration::from_secs(30);

/// A multi-process run of `robots` to `t_end` with the given faults, into `r/`.
fn run_with(sb: &Sandbox, ns: &Namespace, robots: &str, t_end: &str, extra: &[&str]) -> Output {
    let args =
        [&["run", "--robots", robots, "--set", t_end, "--out", "r", "--quiet", "--no-plot", "--namespace", ns.id()][..], extra].concat();
    sb.run(sb.harness().args(args), DEADLINE)
}

/// No process of the run is alive and none of its files is in /dev/shm.
fn assert_clean(sb: &Sandbox, ns: &Namespace) {
    let pids = pids_of(&sb.json("r/processes.json"));
    assert!(wait_until(WATCHDOG, || ns.alive(&pids).is_empty()), "left running: {:?}", ns.alive(&pids));
    assert!(ns.files().is_empty(), "left in /dev/shm: {:?}", ns.files());
}

fn numbers(v: &serde_json::Value) -> Vec<f64> {
    v.as_array().expect("array").iter().map(|x| x.as_f64().unwrap_or(f64::NAN)).collect()
}

#[test]
fn killing_a_fifth_of_the_swarm_at_once_is_found_reported_and_the_live_swarm_rebalances() {
    let sb = Sandbox::new();
    let ns = Namespace::new();
    let out = run_with(&sb, &ns, "60", "t_end=120", &["--fault", "kill:at=30:fraction=0.2"]);
    assert_eq!(code(&out.status), Some(0), "stderr: {}", stderr(&out));
    let summary = sb.json("r/summary.json");
    assert_eq!(summary["status"], "completed");
    let fault = &summary["faults"][0];
    assert_eq!((fault["kind"].as_str(), fault["tick"].as_u64(), fault["injected"].as_bool()), (Some("kill"), Some(300), Some(true)));
    let robots = fault["robots"].as_array().expect("robots");
    assert_eq!(robots.len(), 12);
    // Every killed robot was found: a finite, non-negative detection time for each (null, not
    // found, reads as NaN). How fast is a speed, measured by `harness soak`
    // (`detection_ms_max` in soak.json), not asserted here.
    let found = numbers(&fault["detection_ms"]);
    assert!(found.iter().all(|ms| ms.is_finite() && *ms >= 0.0), "detection: {found:?}");
    assert_eq!(summary["lost"].as_array().map(Vec::len), Some(12));
    // The rest of the swarm re-balances: the live robots' RMSE comes back.
    let recovery = &fault["recovery"];
    assert!(recovery["live_rmse_peak"].as_f64().expect("peak").is_finite(), "{recovery}");
    assert!(recovery["live_recovered_after"].as_f64().is_some(), "the live swarm did not recover: {recovery}");
    // The killed processes show as such; every other robot ended cleanly.
    let processes = sb.json("r/processes.json");
    for p in processes["processes"].as_array().expect("processes").iter().filter(|p| p["role"] == "agent") {
        let expected = if robots.contains(&p["robot"]) { serde_json::json!({"signal": 9}) } else { serde_json::json!({"code": 0}) };
        assert_eq!(p["exit"], expected, "{p}");
    }
    assert_clean(&sb, &ns);
}

#[test]
fn a_stalled_robot_misses_its_deadlines_rejoins_and_the_run_completes() {
    let sb = Sandbox::new();
    let ns = Namespace::new();
    // 0.4 s stopped with a 20 ms deadline: many missed ticks.
    let out = run_with(&sb, &ns, "12", "t_end=300", &["--deadline-ms", "20", "--fault", "stall:at=20:robots=3:for=0.4"]);
    assert_eq!(code(&out.status), Some(0), "stderr: {}", stderr(&out));
    let summary = sb.json("r/summary.json");
    let fault = &summary["faults"][0];
    assert_eq!(fault["kind"], "stall");
    let misses = fault["misses"][0].as_u64().expect("misses");
    assert!(misses >= 5, "only {misses} missed ticks");
    assert!(summary["lost"].as_array().expect("lost").is_empty(), "a stalled robot is not lost: {}", summary["lost"]);
    // It came back: it ended like everyone else, when the world told it to.
    let processes = sb.json("r/processes.json");
    let robot = processes["processes"].as_array().expect("processes").iter().find(|p| p["robot"] == 3).expect("robot 3").clone();
    assert_eq!(robot["exit"]["code"], 0, "{robot}");
    assert_clean(&sb, &ns);
}

#[test]
fn a_robot_that_exits_without_a_word_is_found_gone_and_a_scenario_file_can_schedule_it() {
    let sb = Sandbox::new();
    let ns = Namespace::new();
    let file = "robots = 12\nt_end = 60.0\n[[fault]]\nkind = \"exit\"\nat = 10.0\nrobots = [2, 9]\n";
    std::fs::write(sb.path().join("exit.toml"), file).expect("write");
    let out = sb.run(sb.harness().args(["run", "exit.toml", "--out", "r", "--quiet", "--no-plot", "--namespace", ns.id()]), DEADLINE);
    assert_eq!(code(&out.status), Some(0), "stderr: {}", stderr(&out));
    let summary = sb.json("r/summary.json");
    let lost: Vec<u64> = summary["lost"].as_array().expect("lost").iter().map(|l| l["robot"].as_u64().expect("robot")).collect();
    let mut lost = lost;
    lost.sort_unstable();
    assert_eq!(lost, [2, 9]);
    // Both were found gone (a finite, non-negative detection time each; null reads as NaN).
    // How fast is a speed: `harness soak` measures it for kills, which are found the same way.
    let found = numbers(&summary["faults"][0]["detection_ms"]);
    assert!(found.len() == 2 && found.iter().all(|ms| ms.is_finite() && *ms >= 0.0), "detection: {found:?}");
    // The schedule is part of the resolved scenario, so the run can be repeated from it.
    assert!(sb.read("r/scenario.toml").contains("[[fault]]"));
    assert_clean(&sb, &ns);
}

#[test]
fn an_in_process_run_plays_the_same_kills_on_its_controllers() {
    let sb = Sandbox::new();
    let out = sb.run(
        sb.harness().args([
            "run",
            "--in-process",
            "--robots",
            "60",
            "--set",
            "t_end=60",
            "--fault",
            "kill:at=30:fraction=0.2",
            "--out",
            "r",
            "--quiet",
            "--no-plot",
        ]),
        DEADLINE,
    );
    assert_eq!(code(&out.status), Some(0), "stderr: {}", stderr(&out));
    let summary = sb.json("r/summary.json");
    assert_eq!(summary["lost"].as_array().map(Vec::len), Some(12));
    assert_eq!(summary["faults"][0]["robots"].as_array().map(Vec::len), Some(12));
    // The same seed picks the same robots in either mode.
    let (other, ns) = (Sandbox::new(), Namespace::new());
    let multi = run_with(&other, &ns, "60", "t_end=31", &["--fault", "kill:at=30:fraction=0.2"]);
    assert_eq!(code(&multi.status), Some(0), "stderr: {}", stderr(&multi));
    assert_eq!(other.json("r/summary.json")["faults"][0]["robots"], summary["faults"][0]["robots"]);
    assert_clean(&other, &ns);
}

#[test]
fn clean_removes_what_a_killed_harness_left_and_keeps_live_runs() {
    let sb = Sandbox::new();
    let ns = Namespace::new();
    let harness = sb.spawn(sb.harness().args(["run", "--robots", "8", "--set", "t_end=100000", "--out", "r", "--namespace", ns.id()]));
    assert!(wait_until(DEADLINE, || ns.recorded_pids().len() == 9), "the run never got going");
    let pids = ns.recorded_pids();
    // While the run lives, clean keeps it.
    let dry = sb.run(sb.harness().args(["clean", "--dry-run"]), DEADLINE);
    assert!(gyreswarm_tests::stdout(&dry).contains(&format!("kept {}", ns.id())), "{}", gyreswarm_tests::stdout(&dry));
    harness.signal("KILL");
    let _ = harness.wait_output(DEADLINE);
    // Its children end by the parent-death signal; its namespace stays behind.
    // Until each has fully ended (clean rightly keeps a run one of whose processes is still
    // on its way out).
    assert!(wait_until(WATCHDOG, || pids.iter().all(|&p| gyreswarm_tests::ended(p))), "left running");
    assert!(!ns.files().is_empty(), "nothing was left to clean");
    let out = sb.run(sb.harness().args(["clean"]), DEADLINE);
    assert_eq!(code(&out.status), Some(0), "stderr: {}", stderr(&out));
    assert!(gyreswarm_tests::stdout(&out).contains(&format!("removed {}", ns.id())), "{}", gyreswarm_tests::stdout(&out));
    assert!(ns.files().is_empty(), "left in /dev/shm: {:?}", ns.files());
}

#[test]
fn restarted_robots_rejoin_and_bid_and_the_run_completes() {
    let sb = Sandbox::new();
    let ns = Namespace::new();
    // Robot 12 comes back after 1 ms: its new process is up before the world has found the
    // old one dead, and waits for the link's next incarnation.
    let faults = ["--fault", "restart:at=20:robots=3,8:for=0.3", "--fault", "restart:at=40:robots=12:for=0.001"];
    let out = run_with(&sb, &ns, "30", "t_end=200", &faults);
    assert_eq!(code(&out.status), Some(0), "stderr: {}", stderr(&out));
    let summary = sb.json("r/summary.json");
    let lost = summary["lost"].as_array().expect("lost");
    assert_eq!(lost.len(), 3, "{lost:?}");
    for l in lost {
        let back = l["rejoined_tick"].as_u64().expect("rejoined");
        assert!(back > 200, "{l}");
    }
    // At the end they command like everyone else (the last snapshot has their mode).
    let snapshots = sb.read("r/snapshots.csv");
    for robot in ["3", "8", "12"] {
        let last = snapshots.lines().rev().find(|l| l.split(',').nth(1) == Some(robot)).expect("in the snapshots");
        assert!(!last.ends_with(",none"), "robot {robot} is not commanding at the end: {last}");
    }
    // Two processes for each restarted robot: the killed one and the new one, which ended
    // cleanly when the run did (so it followed the run, auctions included, to the end).
    let processes = sb.json("r/processes.json");
    for robot in [3, 8, 12] {
        let mut exits: Vec<String> = processes["processes"]
            .as_array()
            .expect("processes")
            .iter()
            .filter(|p| p["robot"] == robot)
            .map(|p| p["exit"].to_string())
            .collect();
        exits.sort();
        assert_eq!(exits, ["{\"code\":0}", "{\"signal\":9}"], "robot {robot}");
    }
    assert_clean(&sb, &ns);
}

#[test]
fn lost_delayed_and_spoiled_messages_degrade_the_swarm_gracefully_and_the_same_in_both_modes() {
    // 30% of all bids lost for the whole run, some delayed, duplicated and reordered, some
    // commands spoiled, one cell cut off for a while.
    let faults = [
        "drop-bids:at=0:fraction=1:p=0.3",
        "delay-bids:at=10:until=40:fraction=0.3:ticks=2",
        "duplicate-bids:at=0:robots=1,2,3",
        "reorder-bids:at=0:fraction=0.2",
        "drop-commands:at=5:until=30:fraction=0.2:p=0.1",
        "partition:at=20:until=35:cell=5",
    ];
    let args: Vec<&str> = faults.iter().flat_map(|f| ["--fault", *f]).collect();
    let sb = Sandbox::new();
    let ns = Namespace::new();
    let multi = run_with(&sb, &ns, "40", "t_end=60", &args);
    assert_eq!(code(&multi.status), Some(0), "stderr: {}", stderr(&multi));
    let single = sb.run(
        sb.harness().args(
            [&["run", "--in-process", "--robots", "40", "--set", "t_end=60", "--out", "s", "--quiet", "--no-plot"][..], &args].concat(),
        ),
        DEADLINE,
    );
    assert_eq!(code(&single.status), Some(0), "stderr: {}", stderr(&single));
    // The swarm still works (no deadlock, an RMSE to report) ...
    let summary = sb.json("r/summary.json");
    assert_eq!(summary["status"], "completed");
    assert!(summary["rmse_final"].as_f64().is_some_and(f64::is_finite));
    assert_eq!(summary["faults"].as_array().map(Vec::len), Some(6));
    // ... spoiled commands count as misses ...
    assert!(sb.json("r/processes.json")["misses"].as_u64().expect("misses") > 0);
    // ... and the transports lose the same messages: the runs are identical.
    assert!(sb.read("r/population.csv") == sb.read("s/population.csv"), "the modes differ");
    assert_clean(&sb, &ns);
}

#[test]
fn a_short_soak_leaks_no_process_no_shared_memory_and_no_row() {
    let sb = Sandbox::new();
    let out = sb.run(sb.harness().args(["soak", "--robots", "20", "--t-end", "60", "--every", "10", "--out", "s"]), DEADLINE);
    assert_eq!(code(&out.status), Some(0), "stderr: {}", stderr(&out));
    let soak = sb.json("s/soak.json");
    assert_eq!(soak["faults_scheduled"], 5);
    assert_eq!(soak["faults_injected"], 5);
    assert_eq!(soak["killed_found"], soak["robots_killed"]);
    for zero in ["processes_leaked", "shm_entries_leaked", "rows_lost"] {
        assert_eq!(soak[zero], 0, "{zero}: {soak}");
    }
    assert_eq!(soak["rows_written"], 61);
}

#[test]
fn a_kill_world_fault_breaks_the_run_off_and_a_sigint_fault_stops_it_and_both_keep_the_results() {
    let sb = Sandbox::new();
    let ns = Namespace::new();
    let out = run_with(&sb, &ns, "12", "t_end=100", &["--fault", "kill-world:at=20"]);
    assert_eq!(code(&out.status), Some(1), "stderr: {}", stderr(&out));
    assert!(stderr(&out).contains("world process"), "{}", stderr(&out));
    let summary = sb.json("r/summary.json");
    assert_eq!(summary["status"], "failed");
    assert!(sb.read("r/population.csv").lines().count() > 20, "the rows up to the fault are kept");
    assert_clean(&sb, &ns);

    let (sb, ns) = (Sandbox::new(), Namespace::new());
    let out = run_with(&sb, &ns, "12", "t_end=100", &["--fault", "sigint:at=20"]);
    assert_eq!(code(&out.status), Some(130), "stderr: {}", stderr(&out));
    let summary = sb.json("r/summary.json");
    assert_eq!(summary["status"], "interrupted");
    let reached = summary["t_reached"].as_f64().expect("t_reached");
    assert!((20.0..100.0).contains(&reached), "stopped at t = {reached}");
    assert_clean(&sb, &ns);
}
