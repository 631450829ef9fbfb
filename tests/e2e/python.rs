//! Robots in Python (`agent/gyreswarm-agent`, installed into the tests' own virtual
//! environment): the package's own tests (its wire layouts, message fates and auction
//! decisions against the vectors the Rust side computes), and swarms in which half the robots
//! run the Python auction giving the files of the all-Rust run, byte for byte, at N = 40 and
//! N = 200, with message faults of every kind.

use std::time::Duration;

use gyreswarm_tests::{MESSAGE_FAULTS as FAULTS, Namespace, Sandbox, code, stderr};

const DEADLINE: Duration = Duration::from_secs(300);

#[test]
fn the_python_agents_own_tests_pass() {
    let python = gyreswarm_tests::python_agent();
    let tests = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../agent/gyreswarm-agent/tests");
    let sb = Sandbox::new();
    let mut cmd = std::process::Command::new(&python);
    cmd.args(["-m", "unittest", "discover", "-v", "-s"]).arg(&tests).current_dir(sb.path());
    let done = sb.run(&mut cmd, DEADLINE);
    let report = stderr(&done);
    assert_eq!(code(&done.status), Some(0), "{report}");
    assert!(report.contains("OK") && report.contains("test_every_decision_is_the_rust_ones_bit_for_bit"), "{report}");
}

fn half_in_python(robots: &str, t_end: &str, faults: bool) {
    let python = gyreswarm_tests::python_agent();
    let sb = Sandbox::new();
    let table = format!("agent=[{{ program = '{}', args = ['-m', 'gyreswarm_agent'], fraction = 0.5 }}]", python.display());
    let mut common = vec!["run", "ring", "--robots", robots, "--seed", "5", "--set", t_end, "--quiet", "--no-plot"];
    if faults {
        common.extend(FAULTS.iter().flat_map(|f| ["--fault", f]));
    }
    let ns = Namespace::new();
    let mut mixed = sb.harness();
    mixed.args(&common).args(["--set", &table, "--out", "mixed", "--namespace", ns.id()]);
    let done = sb.run(&mut mixed, DEADLINE);
    assert_eq!(code(&done.status), Some(0), "{}", stderr(&done));
    assert!(ns.files().is_empty(), "the run left shared memory: {:?}", ns.files());
    let mut rust = sb.harness();
    rust.args(&common).args(["--in-process", "--out", "rust"]);
    let done = sb.run(&mut rust, DEADLINE);
    assert_eq!(code(&done.status), Some(0), "{}", stderr(&done));
    for ((file, got), (_, want)) in gyreswarm_tests::result_files_any_program(&sb.path().join("mixed"))
        .iter()
        .zip(gyreswarm_tests::result_files_any_program(&sb.path().join("rust")).iter())
    {
        assert!(got == want, "{file} of the half-Python swarm differs from the all-Rust run's (N = {robots}, faults: {faults})");
    }
    // Half the robots did run Python, and the auction did move robots.
    let summary = sb.json("mixed/summary.json");
    let python_group = &summary["agents"][1];
    assert_eq!(python_group["count"].as_u64(), Some(robots.parse::<u64>().expect("N") / 2), "{summary}");
    assert!(python_group["program"].as_str().is_some_and(|p| p.contains("gyreswarm_agent")), "{python_group}");
    let processes = sb.json("mixed/processes.json");
    let ran_python = processes["processes"]
        .as_array()
        .expect("processes")
        .iter()
        .filter(|p| p["role"] == "agent" && p["program"].as_str().is_some_and(|c| c.contains("gyreswarm_agent")))
        .count();
    assert_eq!(ran_python as u64, robots.parse::<u64>().expect("N") / 2);
    assert!(summary["effort_mean"].as_f64().is_some_and(|e| e > 0.0), "the auction actuated: {summary}");
}

#[test]
fn half_a_swarm_of_40_in_python_gives_the_all_rust_files_also_with_message_faults() {
    half_in_python("40", "t_end=40", false);
    half_in_python("40", "t_end=40", true);
}

#[test]
fn half_a_swarm_of_200_in_python_gives_the_all_rust_files_with_message_faults() {
    half_in_python("200", "t_end=30", true);
}

#[test]
fn a_profile_of_a_half_python_swarm_gives_each_programs_cost_per_robot() {
    let python = gyreswarm_tests::python_agent();
    let sb = Sandbox::new();
    let table = format!("agent=[{{ program = '{}', args = ['-m', 'gyreswarm_agent'], fraction = 0.5 }}]", python.display());
    let out =
        sb.run(sb.harness().args(["profile", "--robots", "10", "--ticks", "60", "--set", &table, "--out", "p", "--no-plot"]), DEADLINE);
    assert_eq!(code(&out.status), Some(0), "stderr: {}", stderr(&out));
    let row = &sb.json("p/profile.json")["rows"][0];
    let programs = row["programs"].as_array().expect("programs");
    assert_eq!(programs.len(), 2, "{row}");
    for p in programs {
        assert_eq!(p["robots"], 5, "every robot of both programs reported: {p}");
        for k in ["cpu_per_tick_ms_p50", "peak_rss_mib_p50"] {
            assert!(p[k].as_f64().is_some_and(|v| v > 0.0), "{k}: {p}");
        }
    }
    assert!(programs.iter().any(|p| p["program"].as_str().is_some_and(|c| c.contains("gyreswarm_agent"))), "{row}");
    // The Python robots' hops are in the merged histograms too: all ten robots reported.
    assert_eq!(sb.json("p/n10/latency.json")["robots_reporting"], 10);
    assert!(gyreswarm_tests::stdout(&out).contains("per program"), "{}", gyreswarm_tests::stdout(&out));
}

/// A robot program that breaks on purpose, in the way its first argument says: `crash` (exits
/// with code 7 at its fifth sample, saying so on stderr), `hang` (stops answering at its
/// third), `version` (says hello in protocol version 2), `garbage` (answers with a message
/// of no kind the protocol has), `nan` (commands u = (NaN, inf)).
const BAD_ROBOT: &str = r#"
import json, math, os, sys, time
from gyreswarm_agent import wire
from gyreswarm_agent.link import RobotLink

mode, args = sys.argv[1], sys.argv[2:]
spec = json.load(open(args[args.index("--spec") + 1]))
robot = int(args[args.index("--robot") + 1])
link = RobotLink(spec, robot)
link.send(wire.to_world(wire.TO_WORLD_HELLO, robot, 0, version=2 if mode == "version" else wire.PROTOCOL_VERSION))
n = 0
while True:
    w = link.recv(0.5, lambda: False, lambda: True)
    if w.kind == wire.TO_ROBOT_STOP:
        sys.exit(0)
    n, tick = n + 1, w.sample.tick
    if mode == "crash" and n == 5:
        print(f"bad robot {robot}: crashing on purpose at tick {tick}", file=sys.stderr, flush=True)
        os._exit(7)
    if mode == "hang" and n == 3:
        print(f"bad robot {robot}: hanging on purpose", file=sys.stderr, flush=True)
        time.sleep(3600)
    m = wire.to_world(wire.TO_WORLD_COMMAND, robot, tick, mode=1, u=(math.nan, math.inf) if mode == "nan" else (0.0, 0.0))
    if mode == "garbage":
        m.kind = 99
    link.send(m)
"#;

#[test]
fn bad_programs_are_faulty_robots_named_with_their_program_and_the_run_goes_on() {
    let python = gyreswarm_tests::python_agent();
    let sb = Sandbox::new();
    std::fs::write(sb.path().join("bad_robot.py"), BAD_ROBOT).expect("script");
    let bad =
        |mode: &str, robot: u32| format!("{{ program = '{}', args = ['bad_robot.py', '{mode}'], ids = [{robot}] }}", python.display());
    let tables = format!(
        "agent=[{}, {}, {}, {}, {}, {{ program = 'no-such-program-anywhere', ids = [6] }}, {{ program = 'false', ids = [7] }}]",
        bad("crash", 1),
        bad("hang", 2),
        bad("version", 3),
        bad("garbage", 4),
        bad("nan", 5)
    );
    let ns = Namespace::new();
    let mut cmd = sb.harness();
    cmd.args(["run", "ring", "--robots", "10", "--set", "t_end=4", "--set", "controller.policy=\"passive\"", "--set", &tables]).args([
        "--deadline-ms",
        "1000",
        "--hung-after",
        "3",
        "--out",
        "bad",
        "--quiet",
        "--no-plot",
        "--namespace",
        ns.id(),
    ]);
    let done = sb.run(&mut cmd, DEADLINE);
    let err = stderr(&done);
    assert_eq!(code(&done.status), Some(0), "the run goes on without the bad robots: {err}");
    assert!(ns.files().is_empty(), "the run left shared memory: {:?}", ns.files());
    let summary = sb.json("bad/summary.json");
    assert_eq!(summary["status"], "completed");
    let reason = |robot: u64| {
        summary["lost"]
            .as_array()
            .expect("lost")
            .iter()
            .find(|l| l["robot"] == robot)
            .map(|l| (l["tick"].as_u64().unwrap_or(u64::MAX), l["reason"].as_str().unwrap_or("").to_string()))
    };
    // Crashed at its fifth sample (tick 4): found dead, as any robot (a tick later on a
    // machine so loaded that it missed tick 4's deadline first).
    let (crashed, why) = reason(1).unwrap_or_else(|| panic!("robot 1 is lost: {summary}"));
    assert!((4..=6).contains(&crashed) && why.is_empty(), "robot 1 at {crashed}: {why}");
    for hung in [2, 4] {
        let (_, why) = reason(hung).unwrap_or_else(|| panic!("robot {hung} is lost: {summary}"));
        assert!(why.contains("hung") && why.contains("3 command deadlines in a row"), "robot {hung}: {why}");
    }
    let (tick, why) = reason(3).expect("robot 3 is lost");
    assert!(tick == 0 && why.contains("protocol version 2") && why.contains("speaks 3"), "{why}");
    for (robot, needle) in [(6, "could not be started"), (7, "ended before it said hello")] {
        let (tick, why) = reason(robot).unwrap_or_else(|| panic!("robot {robot} is lost: {summary}"));
        assert!(tick == 0 && why.contains(needle), "robot {robot}: {why}");
    }
    assert_eq!(summary["quarantined"][0]["robot"], 5, "the non-finite command quarantines its robot: {summary}");
    assert_eq!(summary["quarantined"][0]["reason"], "non-finite-command");
    assert!(reason(0).is_none() && reason(8).is_none() && reason(9).is_none(), "the good robots ran to the end: {summary}");
    // The messages name the program and the robot, and each robot's stderr is kept.
    assert!(err.contains("robot 1 (`") && err.contains("bad_robot.py crash`) was lost at tick"), "{err}");
    assert!(err.contains("robot 6 (`no-such-program-anywhere`) could not be started"), "{err}");
    assert!(sb.read("bad/agents/1.stderr").contains("bad robot 1: crashing on purpose at tick 4"));
    assert!(sb.read("bad/agents/2.stderr").contains("hanging on purpose"));
    let processes = sb.json("bad/processes.json");
    let note = |robot: u64| {
        processes["processes"]
            .as_array()
            .expect("processes")
            .iter()
            .find(|p| p["robot"] == robot)
            .and_then(|p| p["note"].as_str().map(String::from))
    };
    for robot in [1, 2, 3, 4, 6, 7] {
        let n = note(robot).unwrap_or_else(|| panic!("robot {robot} has a note: {processes}"));
        assert!(n.contains(&format!("robot {robot} (`")) && n.contains("stderr"), "{n}");
    }
    assert!(note(6).is_some_and(|n| n.contains("it wrote no stderr")), "a program that never ran has no stderr file");
    assert!(!sb.path().join("bad/agents/6.stderr").exists());
}
