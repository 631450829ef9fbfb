//! A policy of a user's own (the example crate `agent/station-keeping`): its robot program,
//! given to `harness run --agent`, runs a multi-process swarm that writes the very files of
//! the crate's own harness running it in-process; the built-in agent given the same way
//! (one process started per robot, no forking) gives the files of a plain run; and a mixed
//! swarm (`[[agent]]` tables: the user's program for half the robots, the built-in agent with
//! another policy for a few, the built-in auction for the rest) gives the files of the same
//! mix in-process, and says which program each robot ran.

use std::path::Path;
use std::time::Duration;

use gyreswarm_tests::{Namespace, Sandbox, code, stderr};

const DEADLINE: Duration = Duration::from_secs(240);
const RUN: [&str; 8] = ["run", "ring", "--robots", "24", "--seed", "4", "--set", "t_end=12"];

/// The run's files that must agree (`summary.json` without its wall-clock figure).
fn files(dir: &Path) -> Vec<(String, String)> {
    gyreswarm_tests::result_files_any_program(dir)
}

fn multi_process(sandbox: &Sandbox, out: &str, extra: &[&str]) {
    let ns = Namespace::new();
    let mut cmd = sandbox.harness();
    cmd.args(RUN).args(extra).args(["--out", out, "--quiet", "--no-plot", "--namespace", ns.id()]);
    let done = sandbox.run(&mut cmd, DEADLINE);
    assert_eq!(code(&done.status), Some(0), "{out}: {}", stderr(&done));
    assert!(ns.files().is_empty(), "{out}: the run left shared memory: {:?}", ns.files());
}

#[test]
fn a_users_policy_runs_as_robot_processes_of_its_own_program_with_the_files_of_its_in_process_run() {
    let sandbox = Sandbox::new();
    let policy = "controller.policy=\"station-keeping\"";
    let program = gyreswarm_tests::bin("station-keeping-agent");
    // A word with a space in it reaches the program whole: the command is split as a shell would.
    let agent = format!("'{}'", program.display());
    multi_process(&sandbox, "mp", &["--set", policy, "--set", "controller.settings.gain=0.8", "--agent", &agent]);
    let mut cmd = std::process::Command::new(gyreswarm_tests::bin("station-keeping-harness"));
    cmd.current_dir(sandbox.path()).args(RUN).args([
        "--set",
        policy,
        "--set",
        "controller.settings.gain=0.8",
        "--in-process",
        "--out",
        "ip",
    ]);
    let done = sandbox.run(cmd.args(["--quiet", "--no-plot"]), DEADLINE);
    assert_eq!(code(&done.status), Some(0), "{}", stderr(&done));
    for ((file, got), (_, want)) in files(&sandbox.path().join("mp")).iter().zip(files(&sandbox.path().join("ip")).iter()) {
        assert!(got == want, "{file} of the multi-process run differs from the in-process run's");
    }
    // The policy did run: it actuates, which a passive swarm never does.
    let population = sandbox.read("mp/population.csv");
    let last = population.lines().last().expect("rows");
    let effort: f64 = last.split(',').nth(3).and_then(|e| e.parse().ok()).expect("effort_mean");
    assert!(effort > 0.0, "{last}");
}

#[test]
fn the_built_in_agent_given_as_the_program_runs_one_process_per_robot_with_the_files_of_a_plain_run() {
    let sandbox = Sandbox::new();
    multi_process(&sandbox, "forked", &[]);
    let agent = gyreswarm_tests::bin("agent").display().to_string();
    multi_process(&sandbox, "spawned", &["--agent", &agent]);
    for ((file, got), (_, want)) in files(&sandbox.path().join("spawned")).iter().zip(files(&sandbox.path().join("forked")).iter()) {
        assert!(got == want, "{file} differs between the forked robots and those started one by one");
    }
}

#[test]
fn a_mixed_swarm_of_a_users_program_and_built_in_policies_gives_the_files_of_the_same_mix_in_process() {
    let sandbox = Sandbox::new();
    let program = gyreswarm_tests::bin("station-keeping-agent");
    let tables = |program: Option<&Path>| {
        let program = program.map_or_else(String::new, |p| format!("program = '{}', ", p.display()));
        format!(
            "agent=[{{ {program}fraction = 0.5, policy = \"station-keeping\", settings = {{ gain = 0.8 }} }}, {{ ids = [0, 2, 4], policy = \"passive\" }}]"
        )
    };
    multi_process(&sandbox, "mp", &["--set", &tables(Some(&program))]);
    let mut cmd = std::process::Command::new(gyreswarm_tests::bin("station-keeping-harness"));
    cmd.current_dir(sandbox.path()).args(RUN).args(["--set", &tables(None), "--in-process", "--out", "ip", "--quiet", "--no-plot"]);
    let done = sandbox.run(&mut cmd, DEADLINE);
    assert_eq!(code(&done.status), Some(0), "{}", stderr(&done));
    for ((file, got), (_, want)) in files(&sandbox.path().join("mp")).iter().zip(files(&sandbox.path().join("ip")).iter()) {
        assert!(got == want, "{file} of the mixed multi-process run differs from the in-process run's");
    }
    // Which program each robot ran: the summary's groups, and each robot's process.
    let summary = sandbox.json("mp/summary.json");
    let groups: Vec<(serde_json::Value, String, u64)> = summary["agents"]
        .as_array()
        .expect("agents")
        .iter()
        .map(|g| (g["table"].clone(), g["policy"].as_str().unwrap_or_default().to_string(), g["count"].as_u64().unwrap_or(0)))
        .collect();
    assert_eq!(
        groups,
        [(serde_json::Value::Null, "auction".into(), 9), (0.into(), "station-keeping".into(), 12), (1.into(), "passive".into(), 3)]
    );
    assert_eq!(summary["agents"][1]["program"].as_str(), Some(program.display().to_string().as_str()));
    let processes = sandbox.json("mp/processes.json");
    for p in processes["processes"].as_array().expect("processes").iter().filter(|p| p["role"] == "agent") {
        let robot = p["robot"].as_u64().expect("robot");
        let ran = p["program"].as_str().expect("a program");
        let want = if robot % 2 == 1 { "station-keeping-agent" } else { "/agent" };
        assert!(ran.ends_with(want), "robot {robot} ran `{ran}`");
    }
}
